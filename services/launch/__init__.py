"""The torc launcher: manifests, a process supervisor, status, and the `torc up` logic."""
