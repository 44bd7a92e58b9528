"""A test double of a torc service for the launcher tests (not a real service).

Run as ``python -m tests.launch.echo_service --connect ... --ns ... --instance ...``;
``--crash-after S`` makes the process exit with code 3 after S seconds; ``--spawn-child``
starts a grandchild that ignores SIGTERM (its pid is in the ping reply) so a test can check
that stopping the launcher leaves no orphans.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading

from protocol.messages import HealthReply, HealthRequest
from services.common.runtime import service_main
from services.common.service import Endpoint, Service

CRASH_CODE = 3


class EchoService(Service):
    """Answers `ping` with its pid, so a test can tell a restarted process from the old one."""

    name = "echo"

    def __init__(self, instance: str, name: str = "echo", spawn_child: bool = False) -> None:
        super().__init__(instance)
        self.name = name  # shadows the class name so one double can stand in for several
        self.child = None
        if spawn_child:
            self.child = subprocess.Popen(["sh", "-c", "trap '' TERM; sleep 600"])

    def endpoints(self) -> list[Endpoint]:
        """The one `ping` endpoint."""
        return [Endpoint("ping", HealthRequest, self.ping)]

    def ping(self, request: HealthRequest) -> HealthReply:
        """The health reply with this process's pid in `detail['pid']` and its
        OpenBLAS thread setting in `detail['openblas_threads']`."""
        reply = self.health(request)
        return HealthReply(
            service=reply.service,
            instance=reply.instance,
            version=reply.version,
            uptime_s=reply.uptime_s,
            detail={
                "pid": str(os.getpid()),
                "child_pid": str(self.child.pid) if self.child is not None else "",
                "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS", ""),
            },
        )


def _add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--service-name", default="echo", help="service name in the keys")
    parser.add_argument("--crash-after", type=float, default=None, help="exit after [s]")
    parser.add_argument("--spawn-child", action="store_true", help="start a grandchild")


def _build(args: argparse.Namespace) -> EchoService:
    if args.crash_after is not None:
        timer = threading.Timer(args.crash_after, os._exit, args=(CRASH_CODE,))
        timer.daemon = True
        timer.start()
    return EchoService(args.instance, args.service_name, args.spawn_child)


if __name__ == "__main__":
    sys.exit(service_main("echo test double", _build, _add_args))
