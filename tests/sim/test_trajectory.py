"""The simulator refuses trajectories a real controller would refuse, before moving
(`Simulator.execute` with services/robot/trajectory.py), and follows the ones it accepts."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest

from protocol.errors import TrajectoryRejected
from services.motion.timing import TimingConfig, time_parameterize
from services.robot.model import load_robot
from services.robot.trajectory import (
    MAX_REQUEST_S,
    MAX_SAMPLES,
    MAX_SEGMENT_S,
    MAX_SEGMENTS,
    check_trajectory,
)
from services.sim.scene import BinSpec, BoxShape, ObjectSpec, Pose, Scene, TableSpec, TargetSpec
from services.sim.simulator import (
    START_TOLERANCE_RAD,
    TRACKING_LIMIT_RAD,
    Simulator,
    TrajectorySegment,
)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def _one_box_sim(robot) -> Simulator:
    box = ObjectSpec(
        1, "box", BoxShape((0.05, 0.05, 0.10)), Pose((0.6, 0.3, 0.0)), 0.25, 0.8, (1, 0, 0, 1)
    )
    scene = Scene("one box", 0, "", TableSpec(), BinSpec(), TargetSpec(1, "a box"), (box,))
    sim = Simulator(scene, robot)
    sim.settle(0.2)
    return sim


@pytest.fixture
def sim(robot) -> Simulator:
    return _one_box_sim(robot)


def _timed(robot, q_from, q_to, **scales) -> TrajectorySegment:
    timed = time_parameterize(
        np.stack([q_from, q_to]), robot.velocity_limit_rad_s, TimingConfig(**scales)
    )
    return TrajectorySegment(timed.times_s, timed.q_rad)


def _refused(sim: Simulator, segments: list[TrajectorySegment]) -> str:
    """Execute, expect a refusal; the arm, its servo targets and the clock are unchanged."""
    qpos, ctrl, time_s = sim.data.qpos.copy(), sim.data.ctrl.copy(), sim.data.time
    with pytest.raises(TrajectoryRejected) as excinfo:
        sim.execute(segments)
    assert np.array_equal(sim.data.qpos, qpos) and np.array_equal(sim.data.ctrl, ctrl)
    assert sim.data.time == time_s
    return excinfo.value.evidence["rule"]


def test_over_velocity_is_refused_and_nothing_moves(robot, sim):
    """A move timed at the full URDF velocity, then played 1.2x faster, is refused by the
    velocity rule (its acceleration and jerk stay within the limits)."""
    q0 = sim.arm_q()
    seg = _timed(robot, q0, q0 + np.array([2.0, 0, 0, 0, 0, 0, 0]), velocity_scale=1.0)
    fast = TrajectorySegment(seg.times_s / 1.2, seg.q_rad)
    assert _refused(sim, [fast]) == "velocity"


def test_off_start_is_refused_and_nothing_moves(robot, sim):
    """A trajectory starting 2 x START_TOLERANCE_RAD away from the arm is refused."""
    q0 = sim.arm_q() + 2 * START_TOLERANCE_RAD
    assert _refused(sim, [_timed(robot, q0, q0 + 0.1)]) == "start"


def test_nan_is_refused_and_nothing_moves(robot, sim):
    """A NaN sample anywhere in any segment is refused before the first segment runs."""
    q0 = sim.arm_q()
    good = _timed(robot, q0, q0 + 0.1)
    q = good.q_rad.copy()
    q[len(q) // 2, 4] = np.nan
    later = TrajectorySegment(good.times_s, q)
    assert _refused(sim, [_timed(robot, q0, q0), later]) == "finite"


def test_a_valid_trajectory_runs_and_tracks(robot, sim):
    """A planned 0.6 rad move runs to its end, tracked within 10 mrad, in its own duration."""
    q0 = sim.arm_q()
    goal = q0 + np.array([0.6, -0.2, 0.3, 0.3, -0.4, 0.2, 0.5])
    seg = _timed(robot, q0, goal)
    t0 = sim.data.time
    out = sim.execute([seg])
    assert out.ok and out.segments_done == 1, out.reason
    assert out.tracking_error_max_rad < 0.01
    assert np.max(np.abs(out.final_q_rad - goal)) < 0.005
    assert sim.data.time - t0 == pytest.approx(seg.times_s[-1] + 0.3, abs=0.01)


def test_a_segment_shorter_than_a_physics_step_runs_one_step(sim):
    """Two samples 1e-13 s apart pass every check: the servo then runs one step to the end
    sample, not none (it used to fail on an empty list of step targets)."""
    q0 = sim.arm_q()
    t0 = sim.data.time
    out = sim.execute([TrajectorySegment(np.array([0.0, 1e-13]), np.stack([q0, q0]))])
    assert out.ok and out.segments_done == 1, out.reason
    assert sim.data.time - t0 == pytest.approx(sim.model.opt.timestep + 0.3, abs=1e-6)


def test_a_later_segment_off_the_arm_stops_with_a_reason(robot, sim, monkeypatch):
    """When contact has pushed the arm off a later segment's start, execution stops before
    that segment with the offset in the reason; it is not blended in."""
    q0 = sim.arm_q()
    timed = _timed(robot, q0, q0 + 0.2)
    first = TrajectorySegment(timed.times_s, timed.q_rad, "close")
    second = _timed(robot, first.q_rad[-1], q0)

    def pushed_by_contact(_close: bool) -> None:  # as a hand closing on an object can
        sim.data.qpos[sim._arm_qpos] += 3 * START_TOLERANCE_RAD

    monkeypatch.setattr(sim, "_run_gripper", pushed_by_contact)
    out = sim.execute([first, second])
    assert not out.ok and out.segments_done == 1
    assert out.reason.startswith("segment 1:") and "not blended" in out.reason


def test_a_too_long_or_too_big_request_is_refused_and_nothing_moves(sim):
    """A segment of more than MAX_SEGMENT_S or MAX_SAMPLES, or a request of more than
    MAX_SEGMENTS segments or MAX_REQUEST_S in all, is refused before anything moves."""
    q0 = sim.arm_q()

    def hold(duration_s: float, n: int = 50) -> TrajectorySegment:
        return TrajectorySegment(np.linspace(0.0, duration_s, n), np.tile(q0, (n, 1)))

    assert _refused(sim, [hold(MAX_SEGMENT_S + 1.0)]) == "duration"
    assert _refused(sim, [hold(1.0, MAX_SAMPLES + 1)]) == "size"
    assert _refused(sim, [hold(1.0)] * (MAX_SEGMENTS + 1)) == "size"
    assert _refused(sim, [hold(MAX_REQUEST_S / 3 + 1.0)] * 3) == "duration"


def test_execution_stops_where_it_is_once_the_callers_deadline_passes(robot, sim):
    """A 0.6 rad move with a deadline already past stops within the first 10 physics steps,
    holding the arm there, and says why."""
    q0 = sim.arm_q()
    seg = _timed(robot, q0, q0 + np.array([0.6, -0.2, 0.3, 0.3, -0.4, 0.2, 0.5]))
    t0 = sim.data.time
    out = sim.execute([seg], deadline=time.monotonic() - 1.0)
    assert not out.ok and out.segments_done == 0
    assert out.reason == "segment 0: stopped: the caller's deadline passed"
    assert sim.data.time - t0 <= 10 * sim.model.opt.timestep + 1e-9
    assert np.max(np.abs(out.final_q_rad - q0)) < 0.01


def _track_checked_every_step(sim: Simulator, seg: TrajectorySegment) -> tuple[int | None, float]:
    """Test double of `Simulator._track` without its batches: the tracking error checked
    after every single physics step. Returns (index of the step over the limit or None,
    largest error up to there)."""
    spline = check_trajectory(seg.times_s, seg.q_rad, sim.arm_q(), sim._limits, START_TOLERANCE_RAD)
    dt = sim.model.opt.timestep
    duration = float(spline.x[-1])
    t = np.minimum(np.arange(1, int(np.ceil(duration / dt - 1e-9)) + 1) * dt, duration)
    targets = spline(t)
    commands = targets + spline(t, 1) * sim._lead_s
    err_max = 0.0
    for i in range(len(t)):
        sim.data.ctrl[:7] = commands[i]
        mujoco.mj_step(sim.model, sim.data)
        err = float(np.max(np.abs(targets[i] - sim.arm_q())))
        err_max = max(err_max, err)
        if err > TRACKING_LIMIT_RAD:
            return i, err_max
    return None, err_max


def _weak_base_joint(sim: Simulator) -> Simulator:
    """The base joint's servo 1000x softer (the same lead): the arm lags far behind a move."""
    sim.model.actuator_gainprm[0, 0] *= 0.001
    sim.model.actuator_biasprm[0, 1:3] *= 0.001
    return sim


@pytest.mark.parametrize("weak", [False, True], ids=["tracked", "lagging"])
def test_the_batched_tracking_check_stops_where_a_check_after_every_step_stops(robot, weak):
    """`_track` checks the tracking error over chunks of steps and, when one went over the
    limit, runs the chunk again up to that step: the arm ends in the very state (bit for
    bit), at the same time and with the same error as when every step is checked."""
    batched, stepwise = _one_box_sim(robot), _one_box_sim(robot)
    if weak:
        _weak_base_joint(batched), _weak_base_joint(stepwise)
    q0 = batched.arm_q()
    seg = _timed(robot, q0, q0 + np.array([0.8, -0.2, 0.3, 0.3, -0.4, 0.2, 0.5]))
    spline = check_trajectory(seg.times_s, seg.q_rad, q0, batched._limits, START_TOLERANCE_RAD)
    reason, err = batched._track(spline, batched.model.opt.timestep, float("inf"))
    stop, err_stepwise = _track_checked_every_step(stepwise, seg)
    assert (stop is not None) == weak and bool(reason) == weak, reason
    if weak:
        assert reason.startswith(f"could not track: joint error {err_stepwise:.3f} rad")
        assert stop % 10 != 9  # the limit is passed inside a chunk, not at its end
    assert np.array_equal(batched.data.qpos, stepwise.data.qpos)
    assert np.array_equal(batched.data.qvel, stepwise.data.qvel)
    assert batched.data.time == stepwise.data.time and err == err_stepwise
