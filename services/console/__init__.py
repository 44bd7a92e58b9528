"""The web console: a page on localhost that follows one cell live and drives it."""
