"""torc wire protocol: messages, keys, codec, errors and the thin Zenoh bus."""

__all__: list[str] = []
