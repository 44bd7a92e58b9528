"""Start each service of a manifest as its own OS process, restart crashed ones, stop them all.

Every process runs in its own process group (a new session), so a signal to the group
also reaches anything the service spawned, and Ctrl-C in the launcher's terminal reaches
only the launcher, which then stops the services in order.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from protocol.bus import Bus
from protocol.errors import ConfigError, RequestTimeout
from protocol.keys import Keys
from services.launch.manifest import Manifest, ServiceSpec

REPO_ROOT = Path(__file__).resolve().parents[2]
BACKOFF_FIRST_S = 0.5  # first restart delay [s]
BACKOFF_MAX_S = 10.0  # restart delay cap [s]
BACKOFF_RESET_S = 30.0  # uptime after which the delay starts again from the first [s]
POLL_S = 0.1  # monitor and readiness poll period [s]
LOG_TAIL_LINES = 20
# Every service does its linear algebra in one thread unless the launcher's environment
# says otherwise: the services and cells already keep every core busy, and OpenBLAS's idle
# workers spin. In the grasp service they burned 0.23 s of CPU per demo step beside 0.24 s
# of work, and a 2-cell `torc bench` ran 1.05-1.18x faster without them, its episodes the
# same (`benchmarks.service_cpu`, `results/blas_threads.txt`).
SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1"}


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


@dataclass
class _Slot:
    """One process of one service: its current Popen and its restart state."""

    spec: ServiceSpec
    instance: str
    log_path: Path | None
    proc: subprocess.Popen | None = None
    started_at: float = 0.0
    restart_at: float | None = None  # monotonic time of a scheduled restart
    delay_s: float = BACKOFF_FIRST_S
    restarts: int = 0
    exits: list[int] = field(default_factory=list)

    @property
    def label(self) -> str:
        return self.spec.name if self.spec.replicas == 1 else self.instance


class Supervisor:
    """Runs the processes of one manifest in one namespace.

    Args:
        manifest: the services to start, in start order.
        connect: router endpoint the services connect to (``tcp/HOST:PORT``).
        ns: the cell namespace.
        log_dir: per-instance log files ``<instance>.log`` go here (appended across
            restarts); None: the services inherit the launcher's stdout/stderr.
        env: environment variables set for the services on top of the launcher's; the
            launcher's own, and then `env`, override `SINGLE_THREAD_ENV`.
        on_event: called with each launcher message (restarts); default prints to stderr.
        secure: a host folder of ``torc secure init``, passed to every service as
            ``--secure`` (each logs in as its own role); None: plain TCP.
    """

    def __init__(
        self,
        manifest: Manifest,
        connect: str,
        ns: str,
        log_dir: Path | None = None,
        env: dict[str, str] | None = None,
        on_event: Callable[[str], None] | None = None,
        secure: str | None = None,
    ) -> None:
        self.manifest = manifest
        self.secure = str(Path(secure).resolve()) if secure is not None else None  # cwd differs
        self.connect = connect
        self.keys = Keys(ns)
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.on_event = on_event or _say
        self._env = self._child_env(env or {})
        self._slots = [
            _Slot(spec, inst, self.log_dir / f"{inst}.log" if self.log_dir else None)
            for spec in manifest.services
            for inst in spec.instances()
        ]
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._monitor: threading.Thread | None = None

    @staticmethod
    def _child_env(extra: dict[str, str]) -> dict[str, str]:
        env = {**SINGLE_THREAD_ENV, **os.environ, **extra}
        path = env.get("PYTHONPATH", "")
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), path) if p)
        env["PYTHONUNBUFFERED"] = "1"  # log lines reach the file as they are written
        return env

    # ------------------------------------------------------------ processes

    def command(self, spec: ServiceSpec, instance: str) -> list[str]:
        """The command line of one service instance."""
        return [
            sys.executable,
            "-m",
            spec.module,
            "--connect",
            self.connect,
            "--ns",
            self.keys.ns,
            "--instance",
            instance,
            *(["--secure", self.secure] if self.secure is not None else []),
            *spec.args,
        ]

    def _spawn(self, slot: _Slot) -> None:
        cmd = self.command(slot.spec, slot.instance)
        out = None
        if slot.log_path is not None:
            slot.log_path.parent.mkdir(parents=True, exist_ok=True)
            out = slot.log_path.open("ab")
            stamp = time.strftime("%Y-%m-%d %H:%M:%S")
            out.write(f"[launcher] {stamp} start: {' '.join(cmd)}\n".encode())
            out.flush()
        try:
            slot.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT if out is not None else None,
                env=self._env,
                cwd=REPO_ROOT,
                start_new_session=True,
            )
        finally:
            if out is not None:
                out.close()  # the child holds its own descriptor
        slot.started_at = time.monotonic()
        slot.restart_at = None

    def start(self) -> None:
        """Start every process in manifest order and the monitor thread that restarts them."""
        if self._monitor is not None:
            raise ConfigError("supervisor already started")
        with self._lock:
            for slot in self._slots:
                self._spawn(slot)
        self._monitor = threading.Thread(target=self._watch, name="launcher-monitor", daemon=True)
        self._monitor.start()

    def _watch(self) -> None:
        while not self._stopping.wait(POLL_S):
            with self._lock:
                if self._stopping.is_set():
                    return
                now = time.monotonic()
                for slot in self._slots:
                    self._check(slot, now)

    def _check(self, slot: _Slot, now: float) -> None:
        if slot.restart_at is not None:
            if now >= slot.restart_at:
                try:
                    self._spawn(slot)
                except OSError as exc:  # e.g. out of pids or the log disk full: try again
                    slot.restart_at = now + BACKOFF_MAX_S
                    self.on_event(f"[launcher] cannot start {slot.label}: {exc}; retrying")
            return
        if slot.proc is None or slot.proc.poll() is None:
            return
        code = slot.proc.returncode
        _killpg(slot.proc.pid, signal.SIGKILL)  # whatever the service left behind
        slot.exits.append(code)
        if now - slot.started_at >= BACKOFF_RESET_S:
            slot.delay_s = BACKOFF_FIRST_S
        slot.restarts += 1
        slot.restart_at = now + slot.delay_s
        line = (
            f"[launcher] {slot.label} exited with code {code}; "
            f"restarting in {slot.delay_s:g} s (restart {slot.restarts})"
        )
        if slot.log_path is not None:
            with slot.log_path.open("a") as f:
                f.write(line + "\n")
        self.on_event(line)
        slot.delay_s = min(2.0 * slot.delay_s, BACKOFF_MAX_S)

    # ------------------------------------------------------------ readiness

    def wait_ready(self, timeout_s: float, cancel: threading.Event | None = None) -> None:
        """Block until every instance holds its liveliness token.

        Args:
            timeout_s: how long to wait in total [s].
            cancel: return early (without raising) once this is set, e.g. by a signal.

        Raises:
            RequestTimeout: naming the instances that did not come up, with their log tails.
        """
        expected = {self.keys.alive(s.spec.name, s.instance): s for s in self._slots}
        deadline = time.monotonic() + timeout_s
        with Bus.connect(self.connect, "launcher", secure=self.secure) as bus:
            while True:
                live = set(bus.alive(self.keys.alive_all(), timeout_s=1.0))
                missing = [slot for key, slot in expected.items() if key not in live]
                if not missing or (cancel is not None and cancel.is_set()):
                    return
                if time.monotonic() >= deadline:
                    break
                time.sleep(POLL_S)
        raise RequestTimeout(
            self._not_ready_message(missing, timeout_s, live), missing=[s.instance for s in missing]
        )

    def _not_ready_message(self, missing: list[_Slot], timeout_s: float, live: set[str]) -> str:
        alive_as = {}  # instance -> the service name it is alive under
        for key in live:
            service, instance = self.keys.parse_alive(key)
            alive_as[instance] = service
        lines = [
            f"{len(missing)} service instance(s) did not come up within {timeout_s:.1f} s: "
            + ", ".join(f"{s.spec.name} ({s.instance})" for s in missing)
        ]
        with self._lock:
            for slot in missing:
                state = "running" if slot.proc and slot.proc.poll() is None else "not running"
                exits = f", exit codes {slot.exits}" if slot.exits else ""
                lines.append(f"--- {slot.instance}: {slot.spec.module}, {state}{exits}")
                if slot.instance in alive_as:
                    lines.append(
                        f"(alive as service {alive_as[slot.instance]!r}: the manifest name "
                        f"{slot.spec.name!r} must match the service's own name)"
                    )
                lines.append(self.log_tail(slot.instance) or "(no log captured)")
        return "\n".join(lines)

    def log_tail(self, instance: str, lines: int = LOG_TAIL_LINES) -> str:
        """The last `lines` lines of an instance's log file ('' when there is none)."""
        path = self._slot(instance).log_path
        if path is None or not path.exists():
            return ""
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 16384))
            text = f.read().decode("utf-8", "replace")
        return "\n".join(text.rstrip("\n").splitlines()[-lines:])

    # ------------------------------------------------------------ inspection, tests

    def _slot(self, instance: str) -> _Slot:
        for slot in self._slots:
            if slot.instance == instance:
                return slot
        raise ConfigError(
            f"no service instance {instance!r}", valid=[s.instance for s in self._slots]
        )

    def instances(self) -> list[str]:
        """Instance ids of every process, in start order."""
        return [s.instance for s in self._slots]

    def pids(self) -> dict[str, int]:
        """Pid of each instance whose process is running now."""
        with self._lock:
            return {
                s.instance: s.proc.pid
                for s in self._slots
                if s.proc is not None and s.proc.poll() is None
            }

    def restarts(self) -> dict[str, int]:
        """How often each instance has been restarted."""
        with self._lock:
            return {s.instance: s.restarts for s in self._slots}

    def kill(self, name: str) -> None:
        """SIGKILL an instance (``echo-0``) or every instance of a service (``echo``).

        The whole process group is killed; the monitor then restarts it. For tests.
        """
        with self._lock:
            slots = [s for s in self._slots if name in (s.instance, s.spec.name)]
            if not slots:
                raise ConfigError(
                    f"no service or instance {name!r}", valid=[s.instance for s in self._slots]
                )
            for slot in slots:
                if slot.proc is not None and slot.proc.poll() is None:
                    _killpg(slot.proc.pid, signal.SIGKILL)

    # ------------------------------------------------------------ shutdown

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM every process group, wait up to `timeout_s` [s], then SIGKILL what is left."""
        self._stopping.set()
        if self._monitor is not None:
            self._monitor.join()
        with self._lock:
            procs = [s.proc for s in reversed(self._slots) if s.proc is not None]
            for proc in procs:
                if proc.poll() is None:
                    _killpg(proc.pid, signal.SIGTERM)
            deadline = time.monotonic() + timeout_s
            for proc in procs:
                try:
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    self.on_event(f"[launcher] pid {proc.pid} ignored SIGTERM; killing it")
            for proc in procs:
                _killpg(proc.pid, signal.SIGKILL)  # leftovers, and children of the services
                proc.wait()

    def __enter__(self) -> Supervisor:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _killpg(pgid: int, sig: int) -> None:
    """Signal a process group, ignoring one that is already gone."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


def sigterm_exits() -> None:
    """Make SIGTERM raise SystemExit in the main thread, so that a script's
    ``with Supervisor(...)`` block stops its services on the way out. Python's default
    SIGTERM ends the process at once, and the services, each in a session of its own, would
    run on without it."""
    signal.signal(signal.SIGTERM, lambda signum, _frame: sys.exit(128 + signum))
