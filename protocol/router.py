"""An in-process Zenoh router for one machine (demo, benchmark, integration tests)."""

from __future__ import annotations

import zenoh

from protocol.bus import open_session, router_config


class Router:
    """A Zenoh router listening on TCP loopback.

    Args:
        port: TCP port to listen on.
        host: interface address; loopback by default.
    """

    def __init__(self, port: int = 7447, host: str = "127.0.0.1") -> None:
        self.endpoint = f"tcp/{host}:{port}"
        self.session: zenoh.Session = open_session(router_config(self.endpoint), "router")

    def close(self) -> None:
        """Stop routing; connected clients lose their router."""
        self.session.close()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
