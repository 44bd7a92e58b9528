"""The perturbation and depth-noise flags: defaults per command, and how they reach the sim."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from protocol.errors import ConfigError
from services.bench.cells import bench_manifest
from services.bench.runner import BenchPlan, add_bench_args
from services.launch.demo import add_demo_args
from services.launch.manifest import DEFAULT_MANIFEST, Manifest, ServiceSpec
from services.sim.__main__ import add_args as add_sim_args
from services.sim.depth_noise import DepthNoiseConfig
from services.sim.perturb import PerturbConfig
from services.sim.variation import sim_flags, variation_configs, with_sim_flags


def _parse(add, argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add(parser)
    return parser.parse_args(argv)


def test_bench_perturbs_by_default_demo_and_sim_do_not():
    """`torc bench` perturbs by 3 mm and 3 deg unless told otherwise; `torc demo` and the
    sim service keep the exact scene; noise is off everywhere."""
    bench = variation_configs(_parse(add_bench_args, []))
    assert bench == (PerturbConfig(shift_m=0.003, yaw_deg=3.0), DepthNoiseConfig())
    for add in (add_demo_args, add_sim_args):
        perturb, noise = variation_configs(_parse(add, []))
        assert not perturb.enabled and not noise.enabled


def test_flags_reach_the_sim_service_unchanged():
    """The sim flags a command hands on parse, in the sim service, to the same settings."""
    args = _parse(add_demo_args, ["--perturb-mm", "2.5", "--perturb-deg", "4", "--depth-noise",
                                  "kinect"])  # fmt: skip
    forwarded = _parse(add_sim_args, list(sim_flags(args)))
    assert variation_configs(forwarded) == variation_configs(args)
    assert variation_configs(forwarded)[0] == PerturbConfig(shift_m=0.0025, yaw_deg=4.0)


def test_bench_cells_give_the_plan_flags_to_the_simulator_only():
    """Each cell's manifest carries the plan's flags on `sim` and nowhere else."""
    plan = BenchPlan(("random",), 1, (), Path("."), 1, depth_noise="kinect")
    manifest = bench_manifest(DEFAULT_MANIFEST, plan.sim_flags)
    sim = manifest.spec("sim")
    assert sim.args[-6:] == ("--perturb-mm", "3.0", "--perturb-deg", "3.0", "--depth-noise",
                             "kinect")  # fmt: skip
    others = [s for s in manifest.services if s.name != "sim"]
    assert not any("--perturb-mm" in s.args for s in others)


def test_flags_without_a_simulator_or_negative_are_refused():
    """A manifest without `sim` cannot take sim flags; a negative magnitude is refused."""
    no_sim = Manifest(services=(ServiceSpec("grasp", "services.grasp"),), name="gpu")
    assert with_sim_flags(no_sim, ()) is no_sim
    with pytest.raises(ConfigError, match="starts no 'sim' service"):
        with_sim_flags(no_sim, ("--depth-noise", "kinect"))
    with pytest.raises(ConfigError, match="--perturb-mm"):
        variation_configs(_parse(add_bench_args, ["--perturb-mm", "-1"]))
