"""``--grasp-processes`` of `torc demo` / `torc up` reaches the grasp service's command line."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from protocol import keys as K
from protocol.errors import ConfigError
from services.grasp.launch_flags import add_grasp_processes_arg, with_grasp_processes
from services.launch.manifest import DEFAULT_MANIFEST


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_grasp_processes_arg(parser)
    return parser.parse_args(list(argv))


def test_n_processes_reach_the_grasp_service_and_one_changes_nothing() -> None:
    manifest = with_grasp_processes(DEFAULT_MANIFEST, _args("--grasp-processes", "3"))
    assert manifest.spec(K.GRASP).args[-2:] == ("--processes", "3")
    assert with_grasp_processes(DEFAULT_MANIFEST, _args()) == DEFAULT_MANIFEST


def test_zero_processes_and_a_manifest_without_grasp_are_refused() -> None:
    with pytest.raises(SystemExit):
        _args("--grasp-processes", "0")
    no_grasp = dataclasses.replace(
        DEFAULT_MANIFEST, services=tuple(s for s in DEFAULT_MANIFEST.services if s.name != K.GRASP)
    )
    with pytest.raises(ConfigError, match="starts no 'grasp' service"):
        with_grasp_processes(no_grasp, _args("--grasp-processes", "2"))
