"""`torc bench`: run selection policies on a dataset of scenes and report the paper's figures.

`records` is the per-episode JSONL format, `runner` runs cells side by side, `report` turns
the JSONL into tables, plots and one HTML page.
"""
