"""The console as a torc service: a liveliness token and health like every service, and a
web server (aiohttp, in a thread with its own event loop) over a `Bridge` to the bus."""

from __future__ import annotations

import asyncio
import ipaddress
import secrets
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aiohttp import web

from protocol import keys as K
from protocol.errors import ConfigError
from services.common.service import Service
from services.console.bridge import Bridge
from services.console.web import broadcaster, make_app

SCENE_DIR = Path(__file__).resolve().parents[2] / "data" / "scenes"  # the simulator's default
DEFAULT_PORT = 8765
DEFAULT_BIND = "127.0.0.1"
START_TIMEOUT_S = 10.0  # the web server must listen within this [s]


def is_loopback(host: str) -> bool:
    """Whether `host` is a loopback address (or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class ConsoleConfig:
    """Console settings.

    Attributes:
        ns: the cell's namespace.
        port: TCP port of the web page.
        bind: address the web server listens on; anything but loopback needs a token.
        scene_dir: scene files offered for a new episode (the simulator's scene folder).
    """

    ns: str = "cell0"
    port: int = DEFAULT_PORT
    bind: str = DEFAULT_BIND
    scene_dir: Path = SCENE_DIR

    def __post_init__(self) -> None:
        K.check_name(self.ns, "namespace")
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"--port must lie in 0..65535, got {self.port}")
        if not self.scene_dir.is_dir():
            raise ConfigError(f"--scene-dir {self.scene_dir} is not a folder")


class WebServer:
    """An aiohttp site running in its own thread and event loop.

    Args:
        app: the application to serve.
        host: address to bind.
        port: TCP port (0: any free one; see `port` after `start`).
    """

    def __init__(self, app: web.Application, host: str, port: int) -> None:
        self.app, self.host, self.port = app, host, port
        self.loop = asyncio.new_event_loop()
        self._runner = web.AppRunner(app, access_log=None)
        self._thread = threading.Thread(target=self.loop.run_forever, name="console-web")

    def start(self) -> None:
        """Listen, or raise `ConfigError` when the address cannot be bound (port in use)."""
        self._thread.start()
        future = asyncio.run_coroutine_threadsafe(self._listen(), self.loop)
        try:
            self.port = future.result(START_TIMEOUT_S)
        except OSError as exc:
            self.stop()
            raise ConfigError(
                f"the console cannot listen on {self.host}:{self.port}: {exc.strerror or exc}; "
                "give another --port (torc up/demo: --console-port) or --no-console"
            ) from None

    async def _listen(self) -> int:
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        server = site._server  # the bound socket tells the real port when port was 0
        sockets = getattr(server, "sockets", None) or []
        return int(sockets[0].getsockname()[1]) if sockets else self.port

    def stop(self) -> None:
        """Close the site and stop the loop's thread."""
        if self.loop.is_running():
            asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self.loop).result(5.0)
            self.loop.call_soon_threadsafe(self.loop.stop)
        if self._thread.is_alive():
            self._thread.join(5.0)


class ConsoleService(Service):
    """Serves the web console of one cell; its bus endpoints are only `health`.

    Attributes:
        token: what every request but the page must carry when `config.bind` is not
            loopback ("" on loopback).
    """

    name = K.CONSOLE

    def __init__(self, config: ConsoleConfig, instance: str = "0") -> None:
        super().__init__(instance)
        self.config = config
        self.token = "" if is_loopback(config.bind) else secrets.token_urlsafe(18)
        self.bridge: Bridge | None = None
        self.server: WebServer | None = None

    @property
    def url(self) -> str:
        """The page's address (with the token when one is needed)."""
        host = self.config.bind if self.config.bind not in ("0.0.0.0", "::") else "HOST"
        port = self.server.port if self.server is not None else self.config.port
        query = f"?token={self.token}" if self.token else ""
        return f"http://{host}:{port}/{query}"

    def on_connect(self, client: Any) -> None:
        self.bridge = Bridge(client, self.config.ns, self.config.scene_dir)
        app = make_app(self.bridge, self.token)
        self.server = WebServer(app, self.config.bind, self.config.port)
        self.server.start()
        self.bridge.add_listener(broadcaster(app, self.server.loop))
        self.bridge.start()
        print(f"[console] page at {self.url}", flush=True)

    def health_detail(self) -> dict[str, str]:
        port = self.server.port if self.server is not None else self.config.port
        return {"bind": self.config.bind, "port": str(port), "token": "yes" if self.token else "no"}

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
        if self.bridge is not None:
            self.bridge.close()
