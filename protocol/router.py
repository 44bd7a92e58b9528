"""An in-process Zenoh router for one machine (demo, benchmark, integration tests)."""

from __future__ import annotations

import zenoh

from protocol.bus import open_session, router_config
from protocol.secure import secure_router_config


class Router:
    """A Zenoh router listening on TCP loopback (or on TLS, secured).

    Args:
        port: TCP port to listen on.
        host: interface address; loopback by default.
        secure: a host folder of ``torc secure init``: listen on ``tls/HOST:PORT`` with
            mutual TLS, user/password login and the folder's access control.
    """

    def __init__(
        self, port: int = 7447, host: str = "127.0.0.1", secure: str | None = None
    ) -> None:
        self.endpoint = f"{'tls' if secure else 'tcp'}/{host}:{port}"
        cfg = router_config(self.endpoint) if secure is None else secure_router_config(
            self.endpoint, secure
        )  # fmt: skip
        self.session: zenoh.Session = open_session(cfg, "router")

    def close(self) -> None:
        """Stop routing; connected clients lose their router."""
        self.session.close()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
