"""Independent trials: the scene's initial state perturbed from the episode seed, then settled.

Every object's planar position (x, y) and yaw are drawn uniformly within +-`shift_m` and
+-`yaw_deg` from a generator seeded by the reset seed, so a seed always gives the same start
and different seeds give different ones. Objects resting on others (found from the contacts
of the scene file's state) move with their support: the whole stack turns and shifts with
the draw of the object at its bottom, and each object in it adds its own draw relative to
what it rests on. A stack whose draw pushes it into a neighbour deeper than
`max_new_penetration_m` is drawn again (`stack_tries`, then it keeps its exact pose). Physics
then settles the scene for `settle_s` with every body awake, as `services.sim.generator`
settles scenes; the settled state is rejected when an object slid, tilted, fell, lost its
support, interpenetrates or still moves. After `max_attempts` rejected draws the reset falls
back to the exact scene, and the returned note (also logged) says why.

With `shift_m = yaw_deg = 0` nothing is drawn or simulated: the state is the scene file's,
bit for bit, as before perturbation existed. `state_hash` fingerprints whatever start
state the reset produced, for episode records.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from protocol.errors import ConfigError
from services.sim.scene import Pose
from services.sim.simulator import Simulator
from services.sim.world import object_body_name

_log = logging.getLogger(__name__)

# `torc bench`'s defaults: a few mm and degrees, below the generator's smallest gap between
# neighbours (5 mm, GeneratorConfig.gap_range_m), so packed objects rarely collide.
BENCH_SHIFT_M = 0.003
BENCH_YAW_DEG = 3.0
PERTURB_STREAM = 0x9E3779B9  # seed-sequence key: these draws are independent of other users
_VERTICAL_NORMAL = math.cos(math.radians(45.0))  # a contact this upright is a support
HASH_DECIMALS = 5  # positions [m] and quaternions are hashed rounded to 1e-5 (10 um)


@dataclass(frozen=True)
class PerturbConfig:
    """How each trial's initial state departs from the scene file's.

    Attributes:
        shift_m: half-range of each object's uniform x and y shift [m]; 0 with `yaw_deg` 0
            keeps the exact scene.
        yaw_deg: half-range of each object's uniform yaw rotation about world z [deg].
        settle_s: physics time that settles the perturbed scene [s].
        stack_tries: draws per stack before it keeps its exact pose.
        max_attempts: whole-scene draws whose settled state may be rejected before the exact
            scene is used.
        max_new_penetration_m: a draw may push two objects this much deeper into each other
            than the scene file has them [m].
        max_penetration_m: settled object-object contact depth limit [m] (as the generator's).
        max_drift_m: settled position vs the drawn one, above this an object slid or fell [m].
        max_tilt_change_deg: settled up axis vs the drawn one [deg].
        max_speed_m_s: an object still moving faster after settling is rejected [m/s]
            (as the generator's).
    """

    shift_m: float = 0.0
    yaw_deg: float = 0.0
    settle_s: float = 1.0
    stack_tries: int = 5
    max_attempts: int = 4
    max_new_penetration_m: float = 0.001
    max_penetration_m: float = 0.003
    max_drift_m: float = 0.01
    max_tilt_change_deg: float = 5.0
    max_speed_m_s: float = 0.02

    def __post_init__(self) -> None:
        for name in ("shift_m", "yaw_deg", "max_new_penetration_m"):
            if not getattr(self, name) >= 0.0:
                raise ConfigError(f"PerturbConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("settle_s", "max_penetration_m", "max_drift_m", "max_tilt_change_deg"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"PerturbConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.max_speed_m_s <= 0.0 or self.stack_tries < 1 or self.max_attempts < 1:
            raise ConfigError(
                "PerturbConfig: max_speed_m_s must be > 0, stack_tries and max_attempts >= 1",
                got=(self.max_speed_m_s, self.stack_tries, self.max_attempts),
            )

    @property
    def enabled(self) -> bool:
        """False: the reset keeps the scene file's exact state."""
        return self.shift_m > 0.0 or self.yaw_deg > 0.0


@dataclass(frozen=True)
class InitialState:
    """What a reset started from.

    Attributes:
        state_hash: `state_hash` of the start state (16 hex characters).
        perturbed: False for the exact scene (perturbation off, or every draw rejected).
        attempts: whole-scene draws made (0 when perturbation is off).
        note: why draws were rejected or stacks kept exact; "" when none was.
    """

    state_hash: str
    perturbed: bool
    attempts: int
    note: str = ""


class _Objects:
    """Object id -> MuJoCo body and free-joint qpos address of one simulator's model."""

    def __init__(self, sim: Simulator) -> None:
        m = sim.model
        self.ids = sorted(o.id for o in sim.scene.objects)
        self.body = {
            oid: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, object_body_name(oid))
            for oid in self.ids
        }
        self.of_body = {b: oid for oid, b in self.body.items()}
        self.qpos = {oid: int(m.jnt_qposadr[m.body_jntadr[b]]) for oid, b in self.body.items()}
        self.dof = {oid: int(m.jnt_dofadr[m.body_jntadr[b]]) for oid, b in self.body.items()}

    def pairs(self, sim: Simulator) -> list[tuple[int, int, float, float]]:
        """(id a, id b, contact distance [m], |normal z|) of each object-object contact."""
        m, d = sim.model, sim.data
        out = []
        for c in d.contact[: d.ncon]:
            a = self.of_body.get(int(m.geom_bodyid[c.geom1]))
            b = self.of_body.get(int(m.geom_bodyid[c.geom2]))
            if a is not None and b is not None and a != b:
                out.append((min(a, b), max(a, b), float(c.dist), abs(float(c.frame[2]))))
        return out

    def pose(self, sim: Simulator, oid: int) -> Pose:
        q = sim.data.qpos[self.qpos[oid] : self.qpos[oid] + 7]
        w, x, y, z = (float(v) for v in q[3:] / np.linalg.norm(q[3:]))
        return Pose((float(q[0]), float(q[1]), float(q[2])), (w, x, y, z))

    def write(self, sim: Simulator, poses: dict[int, Pose]) -> None:
        for oid, p in poses.items():
            adr = self.qpos[oid]
            sim.data.qpos[adr : adr + 3] = p.position_m
            sim.data.qpos[adr + 3 : adr + 7] = p.quat_wxyz
        mujoco.mj_forward(sim.model, sim.data)


def supports(sim: Simulator) -> dict[int, tuple[int, ...]]:
    """Object id -> the objects it rests on, from the current state's upright contacts."""
    objs = _Objects(sim)
    below: dict[int, set[int]] = {}
    z = {oid: float(sim.data.xipos[objs.body[oid]][2]) for oid in objs.ids}
    for a, b, _dist, nz in objs.pairs(sim):
        if nz >= _VERTICAL_NORMAL:
            upper, lower = (a, b) if z[a] > z[b] else (b, a)
            below.setdefault(upper, set()).add(lower)
    return {oid: tuple(sorted(s)) for oid, s in below.items()}


def state_hash(sim: Simulator) -> str:
    """sha256 (first 16 hex digits) of every object's position and orientation, rounded.

    Rounded to `HASH_DECIMALS`, quaternions with w >= 0, objects by id: the same start state
    gives the same hash; a different one (another seed) a different hash.
    """
    objs = _Objects(sim)
    rows = []
    for oid in objs.ids:
        q = np.array(sim.data.qpos[objs.qpos[oid] : objs.qpos[oid] + 7], float)
        q[3:] /= np.linalg.norm(q[3:])
        if q[3] < 0:
            q[3:] = -q[3:]
        rows.append([oid, *(float(v) + 0.0 for v in np.round(q, HASH_DECIMALS))])
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()[:16]


def perturbed_reset(
    sim: Simulator, arm_q: Sequence[float], seed: int, config: PerturbConfig
) -> InitialState:
    """Reset `sim` to the scene's state perturbed by `seed` (or exact when `config` is off).

    Args:
        sim: the simulator to reset; its scene file gives the unperturbed poses.
        arm_q: arm joints after the reset [rad].
        seed: the reset's seed (the episode seed); any integer.
        config: magnitudes and acceptance limits.
    """
    sim.reset(arm_q)
    if not config.enabled:
        return InitialState(state_hash(sim), perturbed=False, attempts=0)
    rng = np.random.default_rng([seed % 2**64, PERTURB_STREAM])
    objs = _Objects(sim)
    below = supports(sim)
    baseline = {(a, b): min(0.0, d) for a, b, d, _ in objs.pairs(sim)}
    stacks = _stacks(objs.ids, below)
    failures = []
    for attempt in range(1, config.max_attempts + 1):
        sim.reset(arm_q)
        kept = _draw(sim, objs, rng, stacks, below, baseline, config)
        drawn = {oid: objs.pose(sim, oid) for oid in objs.ids}
        why = _settle_and_check(sim, objs, drawn, below, config)
        if why is None:
            settled = {oid: objs.pose(sim, oid) for oid in objs.ids}
            sim.reset(arm_q, settled)  # at rest, time 0, arm exactly at arm_q
            note = f"stacks kept exact (every draw collided): {kept}" if kept else ""
            return InitialState(state_hash(sim), perturbed=True, attempts=attempt, note=note)
        failures.append(f"attempt {attempt}: {why}")
    sim.reset(arm_q)
    note = f"seed {seed}: every perturbation was rejected, the exact scene is used; " + "; ".join(
        failures
    )
    _log.warning("%s: %s", sim.scene.name, note)
    return InitialState(state_hash(sim), False, config.max_attempts, note)


def _stacks(ids: list[int], below: dict[int, tuple[int, ...]]) -> list[list[int]]:
    """Objects grouped by the object at the bottom of what they rest on, bottom first."""

    def bottom(oid: int) -> int:
        while oid in below:
            oid = below[oid][0]
        return oid

    def level(oid: int) -> int:
        return 0 if oid not in below else 1 + level(below[oid][0])

    groups: dict[int, list[int]] = {}
    for oid in ids:
        groups.setdefault(bottom(oid), []).append(oid)
    return [sorted(g, key=lambda o: (level(o), o)) for _, g in sorted(groups.items())]


def _draw(sim, objs: _Objects, rng, stacks, below, baseline, config: PerturbConfig) -> list[int]:
    """Place every stack at a drawn pose that collides with nothing; the stacks kept exact
    (by the id of their bottom object)."""
    half_yaw = math.radians(config.yaw_deg)
    kept = []
    for stack in stacks:
        exact = {oid: objs.pose(sim, oid) for oid in stack}
        for _ in range(config.stack_tries):
            moved: dict[int, tuple[float, float, float]] = {}  # oid -> (yaw, tx, ty) of p->Rp+t
            poses = {}
            for oid in stack:
                dx, dy = rng.uniform(-config.shift_m, config.shift_m, 2)
                dyaw = float(rng.uniform(-half_yaw, half_yaw))
                px, py = exact[oid].position_m[:2]
                own = _compose((dyaw, 0.0, 0.0), (0.0, -px, -py))
                own = _compose((0.0, px + dx, py + dy), own)  # about its own base origin
                parent = below.get(oid, (None,))[0]
                moved[oid] = _compose(moved[parent], own) if parent in moved else own
                poses[oid] = _apply(moved[oid], exact[oid])
            objs.write(sim, poses)
            if not _collides(objs.pairs(sim), set(stack), baseline, config):
                break
        else:
            objs.write(sim, exact)
            kept.append(stack[0])
    return kept


def _compose(a: tuple[float, float, float], b: tuple[float, float, float]):
    """Planar rigid transform a after b, each (yaw [rad], tx [m], ty [m]) of p -> R p + t."""
    c, s = math.cos(a[0]), math.sin(a[0])
    return (a[0] + b[0], c * b[1] - s * b[2] + a[1], s * b[1] + c * b[2] + a[2])


def _apply(T: tuple[float, float, float], pose: Pose) -> Pose:
    yaw, tx, ty = T
    c, s = math.cos(yaw), math.sin(yaw)
    x, y, z = pose.position_m
    q = np.zeros(4)
    mujoco.mju_mulQuat(
        q, np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]), np.array(pose.quat_wxyz)
    )
    return Pose((c * x - s * y + tx, s * x + c * y + ty, z), tuple(float(v) for v in q))  # type: ignore[arg-type]


def _collides(pairs, stack: set[int], baseline, config: PerturbConfig) -> bool:
    """True when a contact between `stack` and another object is deeper than the scene's."""
    for a, b, dist, _ in pairs:
        deeper = dist < baseline.get((a, b), 0.0) - config.max_new_penetration_m
        if deeper and (a in stack) != (b in stack):
            return True
    return False


def _settle_and_check(sim, objs: _Objects, drawn, below, config: PerturbConfig) -> str | None:
    """Settle with every body awake; None when the state is acceptable, else why not."""
    flags = sim.model.opt.enableflags
    sim.model.opt.enableflags = flags & ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    try:
        sim.settle(config.settle_s)
    finally:
        sim.model.opt.enableflags = flags
    mujoco.mj_forward(sim.model, sim.data)
    t = sim.scene.table
    for oid in objs.ids:
        now, then = objs.pose(sim, oid), drawn[oid]
        x, y, _ = now.position_m
        drift = float(np.linalg.norm(np.subtract(now.position_m, then.position_m)))
        up_now, up_then = now.matrix()[:3, 2], then.matrix()[:3, 2]
        tilt = math.degrees(math.acos(float(np.clip(up_now @ up_then, -1.0, 1.0))))
        dof = objs.dof[oid]
        speed = float(np.linalg.norm(sim.data.qvel[dof : dof + 3]))
        if abs(x - t.center_m[0]) > 0.5 * t.size_m[0] or abs(y - t.center_m[1]) > 0.5 * t.size_m[1]:
            return f"object {oid} left the table"
        if drift > config.max_drift_m:
            return f"object {oid} moved {drift * 1000:.1f} mm while settling"
        if tilt > config.max_tilt_change_deg:
            return f"object {oid} tilted {tilt:.1f} deg while settling"
        if speed > config.max_speed_m_s:
            return f"object {oid} still moves at {speed:.3f} m/s"
    pairs = objs.pairs(sim)
    touching = {(a, b) for a, b, _, _ in pairs}
    for upper, lowers in below.items():
        for lower in lowers:
            if (min(upper, lower), max(upper, lower)) not in touching:
                return f"object {upper} no longer rests on object {lower}"
    deep = [(a, b, d) for a, b, d, _ in pairs if d < -config.max_penetration_m]
    if deep:
        a, b, d = deep[0]
        return f"objects {a} and {b} interpenetrate by {-d * 1000:.1f} mm"
    return None
