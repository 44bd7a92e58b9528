"""Two network namespaces joined by a veth pair: the robot PC and the GPU server of a test.

Needs root and ``ip netns``; `netns_reason` says why not. Only the namespaces, the veth
pair and the private addresses inside those namespaces are created, and `Link.delete`
removes them all (deleting a namespace deletes its end of the pair, and so the pair).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from services.launch.supervisor import REPO_ROOT

IP_TIMEOUT_S = 10.0  # one `ip` command [s]
POLL_S = 0.2  # poll period of a log written in another namespace [s]
STOP_S = 10.0  # wait for a process group after SIGTERM before SIGKILL [s]


def ip(*argv: str) -> subprocess.CompletedProcess:
    """Run ``ip argv`` and return what it did."""
    return subprocess.run(["ip", *argv], capture_output=True, text=True, timeout=IP_TIMEOUT_S)


def netns_reason() -> str:
    """Why namespaces cannot be made here ('' when they can)."""
    if shutil.which("ip") is None:
        return "the `ip` command is not installed"
    if os.geteuid() != 0:
        return "creating network namespaces needs root"
    probe = f"torc-p{os.getpid() % 100000}"
    done = ip("netns", "add", probe)
    if done.returncode != 0:
        return f"`ip netns add` failed: {done.stderr.strip()}"
    ip("netns", "del", probe)
    return ""


@dataclass(frozen=True)
class Link:
    """Two namespaces (robot PC, GPU server), a veth pair between them, an address on each end.

    Attributes:
        robot: the robot PC's namespace.
        gpu: the GPU server's namespace.
        robot_ip: the robot PC's address.
        gpu_ip: the GPU server's address.
        robot_veth: the robot PC's end of the pair.
        gpu_veth: the GPU server's end of the pair.
    """

    robot: str
    gpu: str
    robot_ip: str
    gpu_ip: str
    robot_veth: str
    gpu_veth: str

    @classmethod
    def of(cls, prefix: str, subnet: int) -> Link:
        """Names unique to this process: ``torc-<prefix>r<pid>``, addresses ``10.<subnet>.x``.

        Args:
            prefix: a letter or two that tells the test modules' links apart.
            subnet: second octet of the private /24 (one per test module).
        """
        tag = f"{os.getpid() % 100000}"
        net = f"10.{subnet}.{os.getpid() % 200}"
        return cls(
            f"torc-{prefix}r{tag}", f"torc-{prefix}g{tag}", f"{net}.1", f"{net}.2",
            f"t{prefix}r{tag}", f"t{prefix}g{tag}",
        )  # fmt: skip

    def make(self) -> None:
        """Create both namespaces and the link, up. Raises RuntimeError naming the failed step."""
        steps = [
            ("netns", "add", self.robot),
            ("netns", "add", self.gpu),
            ("link", "add", self.robot_veth, "type", "veth", "peer", "name", self.gpu_veth),
            ("link", "set", self.robot_veth, "netns", self.robot),
            ("link", "set", self.gpu_veth, "netns", self.gpu),
            ("-n", self.robot, "addr", "add", f"{self.robot_ip}/24", "dev", self.robot_veth),
            ("-n", self.gpu, "addr", "add", f"{self.gpu_ip}/24", "dev", self.gpu_veth),
            ("-n", self.robot, "link", "set", self.robot_veth, "up"),
            ("-n", self.gpu, "link", "set", self.gpu_veth, "up"),
            ("-n", self.robot, "link", "set", "lo", "up"),
            ("-n", self.gpu, "link", "set", "lo", "up"),
        ]
        for step in steps:
            done = ip(*step)
            if done.returncode != 0:
                raise RuntimeError(f"ip {' '.join(step)}: {done.stderr.strip()}")

    def set_robot_end(self, up: bool) -> None:
        """Take the robot PC's end of the link down or bring it up again."""
        state = "up" if up else "down"
        done = ip("-n", self.robot, "link", "set", self.robot_veth, state)
        if done.returncode != 0:
            raise RuntimeError(f"link {state}: {done.stderr.strip()}")

    def delete(self) -> None:
        """SIGKILL what still runs in either namespace, then delete both (and with them the
        link); quiet about ones already gone."""
        for netns in (self.robot, self.gpu):
            for pid in ip("netns", "pids", netns).stdout.split():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(int(pid), signal.SIGKILL)
            ip("netns", "del", netns)


def start_in(
    netns: str, argv: list[str], log: Path, env: dict[str, str] | None = None
) -> subprocess.Popen:
    """Start ``python -m argv`` in `netns`, in its own process group, output to `log`.

    Args:
        netns: the namespace to run in.
        argv: a Python module and its flags.
        log: file for stdout and stderr.
        env: environment variables on top of this process's.

    Returns:
        The `subprocess.Popen` of ``ip netns exec`` (its group holds the module's process).
    """
    with log.open("wb") as out:
        return subprocess.Popen(
            ["ip", "netns", "exec", netns, sys.executable, "-m", *argv],
            stdout=out, stderr=subprocess.STDOUT, cwd=REPO_ROOT, start_new_session=True,
            env=dict(os.environ, PYTHONPATH=str(REPO_ROOT), PYTHONUNBUFFERED="1", **(env or {})),
        )  # fmt: skip


def run_in(netns: str, argv: list[str], timeout_s: float) -> subprocess.CompletedProcess:
    """Run ``python -m argv`` in `netns` to its end; its output is captured as text."""
    return subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-m", *argv],
        capture_output=True, text=True, timeout=timeout_s, cwd=REPO_ROOT,
    )  # fmt: skip


def wait_for(proc: subprocess.Popen, log: Path, text: str, timeout_s: float) -> None:
    """Poll `log` until it holds `text`; raise with the log if `proc` exits or time runs out."""
    deadline = time.monotonic() + timeout_s
    while text not in log.read_text():
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError(f"no {text!r} in {log.name}:\n{log.read_text()}")
        time.sleep(POLL_S)


def stop(procs: list[subprocess.Popen]) -> None:
    """SIGTERM each process group (the last started first); SIGKILL a group still up after
    `STOP_S`."""
    for proc in reversed(procs):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
