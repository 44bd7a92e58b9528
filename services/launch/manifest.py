"""Launch manifests: which service processes to start, in which order, how many of each.

A manifest file is TOML::

    name = "one_machine"
    description = "every service on one machine"

    [[service]]
    name = "sim"              # the service's name in its keys (``policy/random`` for a policy)
    module = "services.sim"   # run as ``python -m <module>``
    args = ["--scene", "x"]   # optional extra flags
    replicas = 1              # optional, default 1
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from dataclasses import dataclass
from importlib.machinery import PathFinder
from pathlib import Path
from typing import Any

from protocol.errors import ConfigError
from protocol.keys import check_name

_MODULE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_TOP_KEYS = {"name", "description", "service"}
_SERVICE_KEYS = {"name", "module", "args", "replicas"}
_MAX_REPLICAS = 64


@dataclass(frozen=True)
class ServiceSpec:
    """One service of a manifest.

    Attributes:
        name: the service's name as it appears in its keys and liveliness token
            (``torc/<ns>/alive/<name>/<instance>``); must match the service's own name.
        module: Python module run as ``python -m <module>``.
        args: extra command-line flags passed after the common ones.
        replicas: number of processes to start (instances ``<name>-0`` ... ``<name>-<n-1>``).
    """

    name: str
    module: str
    args: tuple[str, ...] = ()
    replicas: int = 1

    def __post_init__(self) -> None:
        where = f"service {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"{where}: 'name' must be a non-empty string")
        for segment in self.name.split("/"):
            check_name(segment, f"{where}: name segment")
        if not isinstance(self.module, str) or not _MODULE.match(self.module):
            raise ConfigError(
                f"{where}: 'module' must be a dotted Python module name, got {self.module!r}"
            )
        if not isinstance(self.args, tuple) or not all(isinstance(a, str) for a in self.args):
            raise ConfigError(f"{where}: 'args' must be a list of strings, got {self.args!r}")
        if (
            isinstance(self.replicas, bool)
            or not isinstance(self.replicas, int)
            or not 1 <= self.replicas <= _MAX_REPLICAS
        ):
            raise ConfigError(
                f"{where}: 'replicas' must be an integer in 1..{_MAX_REPLICAS}, "
                f"got {self.replicas!r}"
            )

    def instances(self) -> list[str]:
        """Instance ids of this service's processes (``/`` in the name becomes ``-``)."""
        base = self.name.replace("/", "-")
        return [f"{base}-{i}" for i in range(self.replicas)]


@dataclass(frozen=True)
class Manifest:
    """The services to start, in start order.

    Attributes:
        services: the service specs; names are unique.
        name: manifest name (for messages).
        description: one line on what the manifest deploys.
    """

    services: tuple[ServiceSpec, ...]
    name: str = "manifest"
    description: str = ""

    def __post_init__(self) -> None:
        if not self.services:
            raise ConfigError(f"manifest {self.name!r} lists no services")
        seen: set[str] = set()
        for spec in self.services:
            if spec.name in seen:
                raise ConfigError(f"manifest {self.name!r}: service {spec.name!r} listed twice")
            seen.add(spec.name)

    def spec(self, name: str) -> ServiceSpec:
        """The spec of service `name`."""
        for spec in self.services:
            if spec.name == name:
                return spec
        raise ConfigError(
            f"manifest {self.name!r} has no service {name!r}",
            valid=[s.name for s in self.services],
        )

    def with_args(self, service: str, args: tuple[str, ...], why: str = "") -> Manifest:
        """This manifest with `args` appended to `service`'s arguments (later ones win).

        Raises:
            ConfigError: `args` is not empty and the manifest starts no `service`; `why`
                ends the message (what the user can do instead).
        """
        if not args:
            return self
        if not any(s.name == service for s in self.services):
            raise ConfigError(
                f"manifest {self.name!r} starts no {service!r} service, so {' '.join(args)} "
                f"cannot reach it{'; ' + why if why else ''}",
                services=[s.name for s in self.services],
            )
        services = tuple(
            dataclasses.replace(s, args=(*s.args, *args)) if s.name == service else s
            for s in self.services
        )
        return dataclasses.replace(self, services=services)


DEFAULT_MANIFEST = Manifest(
    name="one_machine",
    description="every service on one machine; RANDOM, DG-SELECT, the VLM policies, HUMAN, "
    "the ORACLE reference bound and the web console",
    services=(
        ServiceSpec("sim", "services.sim"),
        ServiceSpec("perception", "services.perception"),
        ServiceSpec("grasp", "services.grasp"),
        ServiceSpec("motion", "services.motion"),
        ServiceSpec("policy/random", "services.planner.policies.random"),
        ServiceSpec("policy/dg_select", "services.planner.policies.dg_select"),
        ServiceSpec("policy/oracle", "services.planner.policies.oracle"),
        ServiceSpec("vlm_gateway", "services.vlm_gateway"),
        # The VLM policies ask the gateway; without a backend they report "not ready".
        ServiceSpec("policy/vlm_select", "services.planner.policies.vlm_select"),
        ServiceSpec("policy/vlm_grasps", "services.planner.policies.vlm_grasps"),
        ServiceSpec("policy/vlm_fixes_dg", "services.planner.policies.vlm_fixes_dg"),
        # HUMAN: a person chooses in the web console (the paper's human-expert baseline).
        ServiceSpec("policy/human", "services.planner.policies.human"),
        ServiceSpec("planner", "services.planner"),
        ServiceSpec("console", "services.console"),
    ),
)


def lean_cell(name: str, *extra: ServiceSpec, planner_args: tuple[str, ...] = ()) -> Manifest:
    """A small cell for benchmarks and tests: sim, perception, grasp, motion, RANDOM, then
    `extra` (more policies, a console) and the planner with `planner_args`, in start order."""
    core = [DEFAULT_MANIFEST.spec(n) for n in ("sim", "perception", "grasp", "motion")]
    return Manifest(
        name=name,
        services=(
            *core,
            DEFAULT_MANIFEST.spec("policy/random"),
            *extra,
            ServiceSpec("planner", "services.planner", args=planner_args),
        ),
    )


def parse_manifest(data: dict[str, Any], source: str = "<manifest>") -> Manifest:
    """Build a manifest from parsed TOML, naming the bad entry on any error.

    Args:
        data: the TOML document as a dict.
        source: where it came from (a path), for error messages.

    Raises:
        ConfigError: unknown or missing keys, wrong types, duplicate names.
    """
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ConfigError(
            f"{source}: unknown top-level key(s) {sorted(unknown)}", valid=sorted(_TOP_KEYS)
        )
    name = data.get("name", Path(source).stem)
    description = data.get("description", "")
    if not isinstance(name, str) or not isinstance(description, str):
        raise ConfigError(f"{source}: 'name' and 'description' must be strings")
    entries = data.get("service")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{source}: needs at least one [[service]] table")
    specs = [_parse_service(entry, i, source) for i, entry in enumerate(entries)]
    try:
        return Manifest(services=tuple(specs), name=name, description=description)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc.message}", **exc.evidence) from None


def _parse_service(entry: Any, index: int, source: str) -> ServiceSpec:
    label = f"{source}: [[service]] #{index + 1}"
    if not isinstance(entry, dict):
        raise ConfigError(f"{label} must be a table")
    if "name" in entry:
        label += f" ({entry['name']!r})"
    unknown = set(entry) - _SERVICE_KEYS
    if unknown:
        raise ConfigError(f"{label}: unknown key(s) {sorted(unknown)}", valid=sorted(_SERVICE_KEYS))
    for required in ("name", "module"):
        if required not in entry:
            raise ConfigError(f"{label}: missing required key {required!r}")
    args = entry.get("args", [])
    if not isinstance(args, list):
        raise ConfigError(f"{label}: 'args' must be a list of strings, got {args!r}")
    try:
        return ServiceSpec(
            name=entry["name"],
            module=entry["module"],
            args=tuple(args),
            replicas=entry.get("replicas", 1),
        )
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc.message}", **exc.evidence) from None


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate a TOML manifest file.

    Raises:
        ConfigError: the file is missing, not TOML, or not a valid manifest.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"manifest {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"manifest {str(path)!r} is not valid TOML: {exc}") from None
    return parse_manifest(data, str(path))


def missing_modules(manifest: Manifest, search_path: list[str] | None = None) -> list[ServiceSpec]:
    """The specs that ``python -m <module>`` could not run, found without importing anything.

    Args:
        manifest: the manifest to check.
        search_path: where top-level packages are looked up (default `sys.path`).
    """
    return [s for s in manifest.services if not _runnable(s.module, search_path)]


def _runnable(module: str, search_path: list[str] | None) -> bool:
    parts = module.split(".")
    path = search_path
    spec = None
    for i in range(len(parts)):
        spec = PathFinder.find_spec(".".join(parts[: i + 1]), path)
        if spec is None:
            return False
        path = spec.submodule_search_locations
        if path is None and i < len(parts) - 1:
            return False  # a plain module cannot have submodules
    if spec is not None and spec.submodule_search_locations is not None:
        return PathFinder.find_spec(f"{module}.__main__", path) is not None
    return True


def check_modules(manifest: Manifest, search_path: list[str] | None = None) -> None:
    """Raise `ConfigError` naming every service whose module does not exist."""
    missing = missing_modules(manifest, search_path)
    if missing:
        names = ", ".join(f"{s.name} ({s.module})" for s in missing)
        raise ConfigError(
            f"manifest {manifest.name!r}: no module for service(s) {names}",
            missing=[s.name for s in missing],
        )
