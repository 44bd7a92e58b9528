"""Task planning: the executive loop and the object-selection policies."""
