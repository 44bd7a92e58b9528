"""Shared pytest fixtures: an in-process Zenoh router on a free loopback port."""

from __future__ import annotations

import os
import socket

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def router():
    """An in-process Zenoh router on a free port; yields it and closes it after the test."""
    from protocol.router import Router

    r = Router(port=free_port())
    yield r
    r.close()
