"""Secured Zenoh sessions: mutual TLS, user/password login and the router's access control.

``torc secure init`` (`services.launch.secure`) writes one folder per host; every torc
process on that host is given it as ``--secure DIR`` and logs in with its role's
credentials. A host folder holds:

- ``ca.pem``: the cell's CA certificate; ``cert.pem``, ``key.pem``: this host's certificate
  and key (key 0600);
- ``clients/<role>.json5``: the Zenoh client config of each role (0600: it holds the
  role's password);
- ``router.json5``, ``users.txt``: the router config (TLS listener, user dictionary,
  access control) and its user dictionary (0600); written into the router host's folder.

Paths inside the config files are relative to the folder; `SecureDir` resolves them, so
the folder can sit anywhere (``zenohd -c router.json5`` must run inside it). With
``--secure`` an endpoint ``tcp/HOST:PORT`` means ``tls/HOST:PORT``: the secured router
listens on TLS only.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from protocol.errors import ConfigError

CA_FILE, CERT_FILE, KEY_FILE = "ca.pem", "cert.pem", "key.pem"
ROUTER_FILE, USERS_FILE, CLIENTS_DIR = "router.json5", "users.txt", "clients"

OPERATOR = "operator"  # the torc commands: status, episode, policy, up's launcher
BENCH = "bench"  # `torc bench`: the operator's rights plus sim/state and sim/scene
VIEWER = "viewer"  # a display: step events and liveliness only
REPLAY = "replay"  # `torc replay`: the operator's rights plus republishing recorded step events

# The bus names the torc commands connect with (`Bus.connect(..., service=...)`) -> role.
COMMAND_ROLES = {
    "launcher": OPERATOR,
    "status": OPERATOR,
    "policy": OPERATOR,
    "episode": OPERATOR,
    "replay": REPLAY,
    "demo": OPERATOR,
    "bench": BENCH,
}

# Config fields that name a file, resolved against the folder.
_PATH_FIELDS = (
    ("transport", "link", "tls", "root_ca_certificate"),
    ("transport", "link", "tls", "listen_certificate"),
    ("transport", "link", "tls", "listen_private_key"),
    ("transport", "link", "tls", "connect_certificate"),
    ("transport", "link", "tls", "connect_private_key"),
    ("transport", "auth", "usrpwd", "dictionary_file"),
)


def role_of(name: str) -> str:
    """The role (Zenoh user name) a process named `name` logs in with.

    A service logs in as itself (``policy/random`` as ``policy-random``); a torc command
    as the role in `COMMAND_ROLES`; any other name is taken as a role.
    """
    return COMMAND_ROLES.get(name, name.replace("/", "-"))


def tls_endpoint(endpoint: str) -> str:
    """`endpoint` on TLS: ``tcp/H:P`` becomes ``tls/H:P``; ``tls/H:P`` stays.

    Raises:
        ConfigError: another protocol, which the secured router does not listen on.
    """
    proto, sep, rest = endpoint.partition("/")
    if not sep or proto not in ("tcp", "tls"):
        raise ConfigError(
            f"with --secure the endpoint must be tls/HOST:PORT (or tcp/HOST:PORT, taken as "
            f"tls), got {endpoint!r}"
        )
    return f"tls/{rest}"


@dataclass(frozen=True)
class SecureDir:
    """One host's folder written by ``torc secure init``.

    Args:
        path: the folder (e.g. ``secure/robot-pc``).
    """

    path: Path

    def __post_init__(self) -> None:
        missing = [f for f in (CA_FILE, CERT_FILE, KEY_FILE) if not (self.path / f).is_file()]
        if missing:
            raise ConfigError(
                f"{self.path} is not a host folder of `torc secure init` (missing "
                f"{', '.join(missing)}); give --secure DIR/<host>, e.g. secure/robot-pc"
            )

    def roles(self) -> list[str]:
        """The roles this folder holds client configs for."""
        return sorted(
            p.name.removesuffix(".json5") for p in (self.path / CLIENTS_DIR).glob("*.json5")
        )

    def client_config(self, connect: str, role: str) -> zenoh.Config:
        """Zenoh config of a client logging in as `role` to the router at `connect`."""
        doc = self._load(Path(CLIENTS_DIR) / f"{role}.json5", f"role {role!r}", self.roles())
        doc["connect"] = {"endpoints": [tls_endpoint(connect)]}
        return self._config(doc)

    def router_config(self, listen: str) -> zenoh.Config:
        """Zenoh config of the secured router listening on `listen`."""
        doc = self._load(Path(ROUTER_FILE), "the router", [])
        doc["listen"] = {"endpoints": [tls_endpoint(listen)]}
        return self._config(doc)

    def _load(self, rel: Path, what: str, valid: list[str]) -> dict[str, Any]:
        path = self.path / rel
        if not path.is_file():
            hint = f" (roles here: {', '.join(valid)})" if valid else ""
            raise ConfigError(
                f"{self.path} holds no config for {what}{hint}; rerun `torc secure init` "
                "(with --service NAME for a service it does not know) or give the router "
                "host's folder",
                path=str(path),
            )
        try:
            doc: dict[str, Any] = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read {path}: {exc}") from exc
        for field in _PATH_FIELDS:
            section = doc
            for name in field[:-1]:
                section = section.get(name) or {}
            value = section.get(field[-1])
            if isinstance(value, str):
                section[field[-1]] = str((self.path / value).resolve())
        return doc

    @staticmethod
    def _config(doc: dict[str, Any]) -> zenoh.Config:
        try:
            return zenoh.Config.from_json5(json.dumps(doc))
        except zenoh.ZError as exc:
            raise ConfigError(f"Zenoh refused the secured config: {exc}") from exc


def secure_client_config(connect: str, secure: str | Path, name: str) -> zenoh.Config:
    """The client config of the process called `name` (its role: `role_of`) in folder `secure`."""
    return SecureDir(Path(secure)).client_config(connect, role_of(name))


def secure_router_config(listen: str, secure: str | Path) -> zenoh.Config:
    """The secured router's config from folder `secure`."""
    return SecureDir(Path(secure)).router_config(listen)
