"""`torc secure init DIR`: CA, host certificates, logins and Zenoh configs of a secured cell.

`torc secure reference OUT` writes the reference configs kept in ``deploy/secure``. Also
`add_secure_arg`, the ``--secure DIR`` flag of every command that connects. What the
files are and how a process uses them: `protocol.secure`; who may do what: `acl`.
"""

from __future__ import annotations

import argparse
import json
import re
import secrets
import sys
from pathlib import Path
from typing import Any

from protocol import secure as S
from protocol.errors import TorcError

CA_DIR = "ca"  # DIR/ca: the CA key; it stays on the machine that ran init
DEFAULT_DAYS = 365
SECURE_HELP = (
    "host folder written by `torc secure init` (DIR/<host>): connect over mutual TLS and "
    "log in with this process's role; default: plain TCP (loopback demo and tests)"
)

EPILOG = """\
examples:
  torc secure init secure --hosts robot-pc=10.0.0.1,gpu-server=10.0.0.2 \\
      --manifest robot-pc=deploy/robot_pc.toml --manifest gpu-server=deploy/gpu_server.toml
      then copy secure/gpu-server to the GPU server; secure/ca (the CA key) stays here
  robot PC:   torc up --secure secure/robot-pc --host 0.0.0.0 --manifest deploy/robot_pc.toml
  GPU server: torc up --secure secure/gpu-server --connect tls/10.0.0.1:7447 \\
                  --manifest deploy/gpu_server.toml
  robot PC:   torc status --secure secure/robot-pc
"""


def add_secure_arg(parser: argparse.ArgumentParser) -> None:
    """The ``--secure DIR`` flag (default None: plain TCP)."""
    parser.add_argument("--secure", metavar="DIR", default=None, help=SECURE_HELP)


def add_secure_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc secure`: the ``init`` and ``reference`` actions."""
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    init = actions.add_parser(
        "init",
        help="create a CA, one certificate per host, one login per role and the Zenoh configs",
        description="create DIR/ca (the CA; keep it here) and DIR/<host> per host (copy each "
        "to its host and give it as --secure DIR/<host>)",
    )
    init.add_argument("dir", metavar="DIR", type=Path, help="output folder")
    init.add_argument(
        "--hosts",
        required=True,
        help="hosts with the names/addresses they are reached by, "
        "e.g. robot-pc=10.0.0.1,gpu-server=10.0.0.2 ('+' joins several addresses)",
    )
    init.add_argument(
        "--router-host",
        default=None,
        help="host that runs the router (gets router.json5 and users.txt; default the first)",
    )
    init.add_argument(
        "--service",
        action="append",
        default=[],
        metavar="NAME",
        help="a further service to give a role (e.g. policy/mine); repeatable",
    )
    init.add_argument(
        "--manifest",
        action="append",
        default=[],
        metavar="HOST=FILE",
        help="the services HOST runs (a launch manifest): its folder gets only their logins, "
        "and the router accepts those logins only with HOST's certificate; repeatable "
        "(default: every host gets every login)",
    )
    init.add_argument(
        "--days", type=int, default=DEFAULT_DAYS, help=f"validity [days] (default {DEFAULT_DAYS})"
    )
    init.add_argument("--force", action="store_true", help="overwrite an existing DIR")
    ref = actions.add_parser(
        "reference",
        help="write the reference router and client configs (no secrets) to OUT",
        description="write router.json5 and client.json5 as `init` writes them, with a "
        "placeholder password, for reading and review (deploy/secure holds them)",
    )
    ref.add_argument("out", metavar="OUT", type=Path, help="output folder")


def _dump(doc: dict[str, Any]) -> str:
    """`doc` as indented JSON (valid JSON5), each list of plain values on one line."""
    text = json.dumps(doc, indent=2)
    return (
        re.sub(
            r"\[\n\s*([^\[\]{}]*?)\n\s*\]",
            lambda m: "[" + ", ".join(v.strip() for v in m[1].split(",\n")) + "]",
            text,
        )
        + "\n"
    )


def _client_doc(role: str, password: str) -> dict[str, Any]:
    return {
        "mode": "client",
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": S.CA_FILE,
                    "connect_certificate": S.CERT_FILE,
                    "connect_private_key": S.KEY_FILE,
                    "enable_mtls": True,
                }
            },
            "auth": {"usrpwd": {"user": role, "password": password}},
        },
    }


def _router_doc(access_control: dict[str, Any], listen: str) -> dict[str, Any]:
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": S.CA_FILE,
                    "listen_certificate": S.CERT_FILE,
                    "listen_private_key": S.KEY_FILE,
                    "enable_mtls": True,
                }
            },
            "auth": {"usrpwd": {"dictionary_file": S.USERS_FILE}},
        },
        "access_control": access_control,
    }


def _default_services(extra: list[str] | None = None) -> list[str]:
    """The default manifest's services, the segmenter (`--segmentation remote` adds it to
    any manifest), then `extra`."""
    from protocol import keys as K
    from services.launch.manifest import DEFAULT_MANIFEST

    names = [s.name for s in DEFAULT_MANIFEST.services]
    return list(dict.fromkeys([*names, K.SEGMENTER, *(extra or [])]))


def reference(out: Path) -> list[Path]:
    """Write the reference configs of the default manifest (router; the planner as a client)."""
    from services.launch import acl

    names = _default_services()
    hosts_of = {role: ["robot-pc", "gpu-server"] for role in acl.roles(names)}
    docs = {
        S.ROUTER_FILE: _router_doc(acl.access_control(names, hosts_of), "tls/0.0.0.0:7447"),
        "client.json5": {
            **_client_doc("planner", "<written by torc secure init>"),
            "connect": {"endpoints": ["tls/10.0.0.1:7447"]},
        },
    }
    out.mkdir(parents=True, exist_ok=True)
    for name, doc in docs.items():
        (out / name).write_text(_dump(doc))
    return [out / name for name in docs]


def init(
    out: Path,
    hosts_text: str,
    router_host: str | None = None,
    services: list[str] | None = None,
    days: int = DEFAULT_DAYS,
    force: bool = False,
    placement: dict[str, list[str]] | None = None,
) -> dict[str, list[str]]:
    """Write a secured cell's files under `out`; return each host folder's roles.

    Args:
        out: the output folder.
        hosts_text: ``--hosts``, e.g. ``robot-pc=10.0.0.1,gpu-server``.
        router_host: the host that runs the router (default the first).
        services: services to give a login beyond those of the default manifest.
        days: validity of the certificates [days].
        force: replace an initialised `out`.
        placement: host -> the services it runs; such a host's folder holds only their
            logins (and the client roles'). Hosts not named get every login.

    Raises:
        ConfigError: bad hosts, an unknown router host, or `out` already initialised.
    """
    from protocol.errors import ConfigError
    from services.launch import acl, pki

    hosts = pki.parse_hosts(hosts_text)
    router = router_host or hosts[0].name
    if router not in {h.name for h in hosts}:
        raise ConfigError(
            f"--router-host {router!r} is not in --hosts", valid=[h.name for h in hosts]
        )
    if (out / CA_DIR).exists() and not force:
        raise ConfigError(f"{out} already holds a CA; give --force to replace everything in it")
    if days < 1:
        raise ConfigError(f"--days must be >= 1, got {days}")
    placement = placement or {}
    strangers = sorted(set(placement) - {h.name for h in hosts})
    if strangers:
        raise ConfigError(f"--manifest names hosts not in --hosts: {strangers}")
    every = _default_services(services)
    held = {h.name: acl.roles(placement.get(h.name, every)) for h in hosts}
    names = list(dict.fromkeys(s for h in hosts for s in placement.get(h.name, every)))
    roles = acl.roles(names)
    hosts_of = {role: [h for h, rs in held.items() if role in rs] for role in roles}
    passwords = {role: secrets.token_urlsafe(24) for role in roles}
    ca_key, ca_cert = pki.make_ca("torc cell CA", days)
    pki.write_key(out / CA_DIR / "ca.key", ca_key)
    pki.write_cert(out / CA_DIR / S.CA_FILE, ca_cert)
    router_doc = _router_doc(acl.access_control(names, hosts_of), "tls/0.0.0.0:7447")
    for host in hosts:
        folder = out / host.name
        key, cert = pki.make_host_cert(host, ca_key, ca_cert, days)
        pki.write_cert(folder / S.CA_FILE, ca_cert)
        pki.write_cert(folder / S.CERT_FILE, cert)
        pki.write_key(folder / S.KEY_FILE, key)
        for role in held[host.name]:
            doc = _dump(_client_doc(role, passwords[role]))
            pki.write_private(folder / S.CLIENTS_DIR / f"{role}.json5", doc.encode())
        if host.name == router:
            users = "".join(f"{role}:{pw}\n" for role, pw in passwords.items())
            pki.write_private(folder / S.USERS_FILE, users.encode())
            (folder / S.ROUTER_FILE).write_text(_dump(router_doc))
    return held


def _placement(items: list[str]) -> dict[str, list[str]]:
    """host -> service names, from ``--manifest HOST=FILE`` flags."""
    from protocol.errors import ConfigError
    from services.launch.manifest import load_manifest
    from services.launch.supervisor import REPO_ROOT

    placement = {}
    for item in items:
        host, sep, file = item.partition("=")
        if not sep or not host or not file:
            raise ConfigError(f"--manifest wants HOST=FILE, got {item!r}")
        path = Path(file)
        if not path.exists() and (REPO_ROOT / path).exists():
            path = REPO_ROOT / path
        placement[host] = [s.name for s in load_manifest(path).services]
    return placement


def cmd_secure(args: argparse.Namespace) -> int:
    """Run `torc secure init` or `reference`. Returns 0, or 2 on bad flags or an initialised DIR."""
    if args.action == "reference":
        for path in reference(args.out):
            print(f"[secure] wrote {path}")
        return 0
    try:
        placement = _placement(args.manifest)
        made = init(
            args.dir, args.hosts, args.router_host, args.service, args.days, args.force, placement
        )
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    router = args.router_host or next(iter(made))
    print(f"[secure] CA in {args.dir / CA_DIR} (its key never leaves this machine)")
    for host, roles in made.items():
        extra = " + router.json5, users.txt" if host == router else ""
        print(f"[secure] {args.dir / host}: cert.pem, key.pem, {len(roles)} role logins{extra}")
    print(f"[secure] give each host its folder: --secure {args.dir}/<host>")
    return 0
