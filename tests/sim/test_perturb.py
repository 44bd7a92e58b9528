"""Per-trial perturbation of the initial state: seeded, settled, stacks kept, 0 = exact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol import messages as m
from protocol.errors import ConfigError
from services.robot import load_robot
from services.sim.perturb import PerturbConfig, perturbed_reset, state_hash, supports
from services.sim.scene import load_scene
from services.sim.service import SCENE_DIR, SimConfig, SimService
from services.sim.simulator import OBSERVE_Q, Simulator

STACKED = SCENE_DIR / "clutter_0005.json"  # 16 objects, two of them resting on boxes
BENCH = PerturbConfig(shift_m=0.003, yaw_deg=3.0)


@pytest.fixture(scope="module")
def sim():
    return Simulator(load_scene(STACKED), load_robot(), 320, 240)


def _object_qpos(sim: Simulator) -> dict[int, np.ndarray]:
    return {oid: sim.data.qpos[adr : adr + 7].copy() for oid, adr in sim._object_qpos.items()}


def _yaw(quat_wxyz) -> float:
    w, x, y, z = quat_wxyz
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def test_magnitude_zero_is_the_scene_file_state_bit_for_bit(sim):
    """With shift and yaw 0 the state equals a plain reset's, and the file's poses exactly."""
    sim.reset(OBSERVE_Q)
    plain = sim.data.qpos.copy()
    state = perturbed_reset(sim, OBSERVE_Q, 123, PerturbConfig())
    assert np.array_equal(sim.data.qpos, plain) and sim.data.time == 0.0
    assert not state.perturbed and state.attempts == 0 and state.note == ""
    for obj in sim.scene.objects:
        q = _object_qpos(sim)[obj.id]
        assert tuple(q[:3]) == obj.pose.position_m and tuple(q[3:]) == obj.pose.quat_wxyz


def test_two_seeds_start_from_different_states_within_the_magnitude(sim):
    """Seeds 0 and 1 give different hashes and poses; each object moves by at most the
    drawn few mm and degrees (plus settling), none of them rises or falls."""
    poses, hashes = [], []
    for seed in (0, 1):
        state = perturbed_reset(sim, OBSERVE_Q, seed, BENCH)
        assert state.perturbed and state.note == ""
        hashes.append(state.state_hash)
        poses.append(_object_qpos(sim))
    assert hashes[0] != hashes[1] and len(hashes[0]) == 16
    moved = 0
    for obj in sim.scene.objects:
        a, b = poses[0][obj.id], poses[1][obj.id]
        moved += np.linalg.norm(a[:2] - b[:2]) > 1e-4
        for q in (a, b):
            shift = np.linalg.norm(q[:2] - np.asarray(obj.pose.position_m[:2]))
            turn = abs(math.remainder(_yaw(q[3:]) - _yaw(obj.pose.quat_wxyz), 2 * math.pi))
            # a stacked object adds its support's shift and turn (about the support's origin)
            assert shift < 2 * (math.sqrt(2) * 0.003 + 0.004)
            assert math.degrees(turn) < 2 * 3.0 + 1.0
            assert abs(q[2] - obj.pose.position_m[2]) < 0.003
    assert moved == len(sim.scene.objects)


def test_same_seed_reproduces_the_hash_and_poses_exactly(sim):
    """The same seed gives bit-identical object poses and the same hash, also on a freshly
    built simulator."""
    first = perturbed_reset(sim, OBSERVE_Q, 7, BENCH)
    qpos = sim.data.qpos.copy()
    perturbed_reset(sim, OBSERVE_Q, 99, BENCH)
    again = perturbed_reset(sim, OBSERVE_Q, 7, BENCH)
    assert again.state_hash == first.state_hash and np.array_equal(sim.data.qpos, qpos)
    fresh = Simulator(load_scene(STACKED), load_robot(), 320, 240)
    assert perturbed_reset(fresh, OBSERVE_Q, 7, BENCH).state_hash == first.state_hash
    assert np.array_equal(fresh.data.qpos, qpos)


def test_stacked_objects_stay_on_their_support(sim):
    """Every object that rests on another in the file still rests on it after perturbation,
    at the same height, and moved relative to it."""
    sim.reset(OBSERVE_Q)
    below = supports(sim)
    exact = _object_qpos(sim)
    assert len(below) == 2
    for seed in range(3):
        perturbed_reset(sim, OBSERVE_Q, seed, BENCH)
        assert supports(sim) == below
        now = _object_qpos(sim)
        for top, (base,) in below.items():
            assert abs(now[top][2] - exact[top][2]) < 1e-3
            offset_then = exact[top][:2] - exact[base][:2]
            offset_now = now[top][:2] - now[base][:2]
            assert np.linalg.norm(offset_now - offset_then) > 1e-4


def test_rejected_draws_fall_back_to_the_exact_scene(sim):
    """When every settled draw is rejected, the reset is the exact scene and the note says
    why, naming each attempt."""
    sim.reset(OBSERVE_Q)
    exact = sim.data.qpos.copy()
    strict = PerturbConfig(shift_m=0.003, yaw_deg=3.0, max_drift_m=1e-9, max_attempts=2)
    state = perturbed_reset(sim, OBSERVE_Q, 0, strict)
    assert not state.perturbed and state.attempts == 2
    assert "attempt 1" in state.note and "attempt 2" in state.note and "moved" in state.note
    assert np.array_equal(sim.data.qpos, exact) and state.state_hash == state_hash(sim)


def test_config_refuses_negative_magnitudes():
    """A negative shift or yaw is a ConfigError naming the field."""
    with pytest.raises(ConfigError, match="shift_m"):
        PerturbConfig(shift_m=-0.001)
    with pytest.raises(ConfigError, match="yaw_deg"):
        PerturbConfig(yaw_deg=-1.0)


def test_service_reset_reports_the_initial_state_hash():
    """The sim service's EpisodeInfo carries the start state's hash: equal for equal seeds,
    different for different seeds, and the privileged state shows the same poses."""
    svc = SimService(SimConfig(scene=STACKED.stem, perturb=BENCH))
    try:
        a = svc.reset(m.ResetRequest(scene="", seed=11))
        poses_a = svc.state(m.SimStateRequest()).object_positions_m
        b = svc.reset(m.ResetRequest(scene="", seed=12))
        c = svc.reset(m.ResetRequest(scene=STACKED.stem, seed=11))
        poses_c = svc.state(m.SimStateRequest()).object_positions_m
        assert a.initial_state_hash == c.initial_state_hash != b.initial_state_hash
        assert svc.episode_info(m.EpisodeInfoRequest()).initial_state_hash == c.initial_state_hash
        assert poses_a == poses_c
    finally:
        svc.close()
