"""Selection policies; each runs as its own service on ``torc/<ns>/policy/<name>/select``."""
