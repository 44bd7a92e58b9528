"""Recording and replay of episodes: every bus message of an episode in an MCAP file.

`services.planner.recorder` publishes an episode's calls and publications; `sink` writes
them to files; `mcap_file` is the file format; `replay` is `torc replay`.
"""
