"""An episode with perception's own segmentation: nothing of the simulator's truth reaches
perception, the executive acts on perception's ids, and the simulator alone decides
success (the demo scene's target, the small red mug, in the bin)."""

from __future__ import annotations

import pytest

from protocol import messages as m
from services.grasp.service import GraspService
from services.motion.service import MotionService
from services.perception.segmentation import Segmenter
from services.perception.service import PerceptionService
from services.planner.config import ExecutiveConfig
from services.planner.local_cell import LocalCell
from services.planner.policies.random import RandomPolicy
from services.sim.service import SimConfig, SimService

pytestmark = pytest.mark.slow


def test_a_classical_perception_episode_is_decided_by_the_simulator():
    sim = SimService(SimConfig())
    cell = LocalCell("local", [sim, PerceptionService(segmenter=Segmenter("classical")),
                               GraspService(), MotionService(), RandomPolicy()])  # fmt: skip
    executive = cell.executive(ExecutiveConfig(ns="local", snapshots=False))
    result = executive.run(m.EpisodeRequest(
        scene="demo", policy="random", seed=0, max_picks=3, episode_id="classical",
    ))  # fmt: skip
    assert result.steps, result
    info = sim.episode_info(m.EpisodeInfoRequest())
    in_bin = set(sim.sim.classify_objects()[0])  # the simulator's own view, at the end
    for step in result.steps:
        # every step names what perception believed, in its own ids
        assert step.believed_target_id >= 0
        assert step.outcome in ("picked", "picked_target", "grasp_missed", "dropped", "failed")
    # success exactly when the true target lies in the bin, whatever perception believed
    assert result.success == (info.target_id in in_bin), (result.reason, in_bin)
    assert result.success == (result.steps[-1].outcome == "picked_target")
    assert result.reason in ("target_picked", "pick_budget_spent", "no_graspable_object",
                             "step_failed")  # fmt: skip
