"""Procedural cluttered scenes: packed, physically settled, with a mostly hidden target.

`generate_scene(seed, config)` draws 8-20 objects (boxes, cylinders, mugs, bottles, bowls,
irregular convex blobs), packs them in tight clusters in the reachable, camera-visible part
of the table (a "pocket":
a small object with a tall box between it and the camera, and a few small objects stacked
on wide low boxes), drops them a few mm onto their rest poses in MuJoCo with the arm at
`OBSERVE_Q`, rejects objects that fell, tilted, drifted or interpenetrate, and picks as the
target one object that the camera sees less than `max_visible_fraction` of. Everything
random comes from `numpy.random.default_rng(seed)`, so a seed always gives the same scene.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from protocol.errors import ConfigError
from services.robot import RobotModel, load_robot
from services.sim.camera import Camera
from services.sim.generator_config import DEMO_BIN, GeneratorConfig
from services.sim.generator_layout import PALETTE, STACK_MARGIN_M, Item, Packer, draw_shape
from services.sim.generator_layout import size_word as size_word
from services.sim.scene import (
    BoxShape,
    ObjectSpec,
    Pose,
    Provenance,
    Scene,
    Shape,
    TargetSpec,
)
from services.sim.simulator import OBSERVE_Q, Simulator
from services.sim.world import CAMERA_POS_M, object_body_name

__all__ = [
    "DEMO_BIN",
    "GENERATOR_VERSION",
    "GeneratorConfig",
    "TargetCheck",
    "Visibility",
    "generate_scene",
    "object_visibility",
    "size_word",
]

GENERATOR_VERSION = "torc.generator/2"  # bump when the same seed would give another scene
_FAR_M = 20.0  # objects moved this far along x leave the camera's view [m]


@dataclass(frozen=True)
class Visibility:
    """Pixels of one object seen by the scene camera, in the scene and rendered alone."""

    visible_px: int
    alone_px: int

    @property
    def fraction(self) -> float:
        """visible / alone [-]; 0 for an object the camera cannot see even alone."""
        return self.visible_px / self.alone_px if self.alone_px else 0.0


def _qpos_adr(model: mujoco.MjModel, object_id: int) -> int:
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, object_body_name(object_id))
    return int(model.jnt_qposadr[model.body_jntadr[body]])


def object_visibility(
    sim: Simulator, camera: Camera, object_ids: list[int] | None = None
) -> dict[int, Visibility]:
    """Visible pixels of each object in the current state, and when alone in the view.

    "Alone" renders move every other object out of view for one frame (kinematics only,
    no physics step); the state is restored afterwards.

    Args:
        sim: the simulator whose current `data` is rendered.
        camera: a `Camera` on `sim.model` (its resolution sets the pixel counts).
        object_ids: objects to measure; all scene objects when None.
    """
    model, data = sim.model, sim.data
    ids = [o.id for o in sim.scene.objects]
    adr = {oid: _qpos_adr(model, oid) for oid in ids}
    seen = np.bincount(camera.render(data).segmentation.ravel(), minlength=max(ids) + 1)
    saved = data.qpos.copy()
    out = {}
    for oid in ids if object_ids is None else object_ids:
        for other in ids:
            if other != oid:
                data.qpos[adr[other] : adr[other] + 3] = (_FAR_M + other, _FAR_M, 0.0)
        mujoco.mj_forward(model, data)
        alone = int(np.count_nonzero(camera.render(data).segmentation == oid))
        out[oid] = Visibility(int(seen[oid]), alone)
        data.qpos[:] = saved
    mujoco.mj_forward(model, data)
    return out


def _yaw_quat(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))


XYYaw = tuple[float, float, float]
TargetCheck = Callable[[Scene], str | None]  # scene -> None (keep) or why the target is pruned


def _stack_on(
    rng: np.random.Generator, base: Item, top_shape: Shape, cfg: GeneratorConfig
) -> XYYaw | None:
    """(x, y, yaw) of `top_shape` on `base`'s top face, or None if it does not fit."""
    if not isinstance(base.shape, BoxShape):
        return None
    bx, by = 0.5 * base.shape.size_m[0], 0.5 * base.shape.size_m[1]
    tx, ty = (0.5 * e for e in top_shape.bounding_box_m()[:2])
    room = (bx - tx - STACK_MARGIN_M, by - ty - STACK_MARGIN_M)
    if min(room) < 0.0:
        return None
    ox, oy = float(rng.uniform(-room[0], room[0])), float(rng.uniform(-room[1], room[1]))
    c, s = math.cos(base.yaw_rad), math.sin(base.yaw_rad)
    return base.x_m + c * ox - s * oy, base.y_m + s * ox + c * oy, base.yaw_rad


def _layout(rng: np.random.Generator, cfg: GeneratorConfig) -> list[Item]:
    """Draw and pack one scene's objects (some may be dropped when they do not fit)."""
    n = int(rng.integers(cfg.min_objects, cfg.max_objects + 1))
    n_stacks = int(rng.integers(cfg.stacks_range[0], cfg.stacks_range[1] + 1))
    middle = ["base"] * n_stacks + ["any"] * (n - 2 - 2 * n_stacks)
    roles = ["hidden", "occluder", *(middle[i] for i in rng.permutation(len(middle)))]
    roles += ["top"] * n_stacks
    packer, items = Packer(rng, cfg), []

    def material(shape: Shape, xyyaw: XYYaw, z_m: float, support: int | None) -> Item:
        colour = list(PALETTE)[int(rng.integers(len(PALETTE)))]
        mass = float(rng.uniform(*cfg.mass_range_kg))
        x, y, yaw = xyyaw
        friction = float(rng.uniform(*cfg.friction_range))
        return Item(shape, x, y, yaw, z_m, support, colour, mass, friction)

    hidden_xy = None
    xyyaw: XYYaw | None
    for role in roles:
        shape = draw_shape(rng, role)
        if role == "hidden":
            x0, x1 = cfg.region_x_m
            xyyaw = (
                float(rng.uniform(x0 + 0.45 * (x1 - x0), x1 - 0.05)),
                float(rng.uniform(-0.6, 0.6) * cfg.region_half_y_m),
                float(rng.uniform(-math.pi, math.pi)),
            )
            if not packer.place_at(shape, *xyyaw):
                continue
            hidden_xy = xyyaw[:2]
            items.append(material(shape, xyyaw, 0.0, None))
        elif role == "occluder" and hidden_xy is not None:
            toward = (CAMERA_POS_M[0] - hidden_xy[0], CAMERA_POS_M[1] - hidden_xy[1])
            xyyaw = packer.place(shape, toward=toward, anchor=0)
            if xyyaw is not None:
                items.append(material(shape, xyyaw, 0.0, None))
        elif role == "top":
            bases = [k for k, it in enumerate(items) if it.z_m == 0.0 and _is_base(it)]
            free = [k for k in bases if all(it.support != k for it in items)]
            if not free:
                continue
            k = free[int(rng.integers(len(free)))]
            xyyaw = _stack_on(rng, items[k], shape, cfg)
            if xyyaw is not None:
                items.append(material(shape, xyyaw, items[k].shape.bounding_box_m()[2], k))
        else:
            xyyaw = packer.place(shape)
            if xyyaw is not None:
                items.append(material(shape, xyyaw, 0.0, None))
    return items


def _is_base(item: Item) -> bool:
    size = getattr(item.shape, "size_m", None)
    return size is not None and size[2] <= 0.08 and min(size[:2]) >= 0.058


def _objects(items: list[Item], alive: list[int], drop_m: float) -> tuple[ObjectSpec, ...]:
    """ObjectSpecs (id = item index + 1) at the placed poses, lifted `drop_m` per level."""
    out = []
    for k in alive:
        it = items[k]
        levels = 1 if it.support is None else 2
        pose = Pose((it.x_m, it.y_m, it.z_m + levels * drop_m), _yaw_quat(it.yaw_rad))
        name = f"{it.colour}_{it.shape.kind}_{k + 1}"
        out.append(
            ObjectSpec(k + 1, name, it.shape, pose, it.mass_kg, it.friction, PALETTE[it.colour])
        )
    return tuple(out)


def _rejects(sim: Simulator, items: list[Item], alive: list[int], cfg: GeneratorConfig) -> set[int]:
    """Indices of items that fell, tilted, drifted, still move or interpenetrate."""
    m, d = sim.model, sim.data
    bodies = {
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, object_body_name(k + 1)): k for k in alive
    }
    (x0, x1), hy = cfg.region_x_m, cfg.region_half_y_m
    bad = set()
    for body, k in bodies.items():
        x, y, z = d.xpos[body]
        tilt = math.degrees(math.acos(min(1.0, float(d.xmat[body][8]))))
        drift = math.hypot(x - items[k].x_m, y - items[k].y_m)
        dof = m.jnt_dofadr[m.body_jntadr[body]]
        speed = float(np.linalg.norm(d.qvel[dof : dof + 3]))
        off_table = not (x0 <= x <= x1 and abs(y) <= hy and z > -0.005)
        moved = drift > cfg.max_drift_m or speed > cfg.max_speed_m_s
        if off_table or moved or tilt > cfg.max_tilt_deg:
            bad.add(k)
    for c in d.contact[: d.ncon]:
        b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
        if b1 in bodies and b2 in bodies and c.dist < -cfg.max_penetration_m:
            bad.add(max(bodies[b1], bodies[b2]))  # the later-placed one goes
    return bad


def _settle(
    items: list[Item], robot: RobotModel, cfg: GeneratorConfig
) -> tuple[Simulator, list[int]] | None:
    """Drop and settle; resettle without rejected items. (simulator, kept indices) or None."""
    alive = list(range(len(items)))
    for _ in range(cfg.settle_rounds):
        objects = _objects(items, alive, cfg.drop_height_m)
        scene = Scene(
            "settling", 0, "", cfg.table, cfg.bin, TargetSpec(objects[0].id, "any"), objects
        )
        sim = Simulator(scene, robot, *cfg.render_size_px, sleep=False)  # scenes as made
        sim.reset(OBSERVE_Q)
        sim.settle(cfg.settle_s)
        bad = _rejects(sim, items, alive, cfg)
        if not bad:
            return sim, alive
        changed = True
        while changed:  # an object resting on a rejected one goes with it
            keep = [k for k in alive if k not in bad]
            extra = {k for k in keep if items[k].support is not None and items[k].support in bad}
            changed, bad = bool(extra), bad | extra
        alive = [k for k in alive if k not in bad]
        if len(alive) < cfg.min_objects:
            return None
    return None


def generate_scene(
    seed: int, config: GeneratorConfig | None = None, accept: TargetCheck | None = None
) -> Scene:
    """A settled cluttered scene with a mostly hidden target, determined by `seed`.

    Args:
        seed: random seed; the same seed and config always give the same scene.
        config: generator settings; `GeneratorConfig()` when None.
        accept: called with the scene for each hidden candidate target in turn (a random
            order); returns None to keep it or the reason it is pruned. All kept when None.

    Raises:
        ConfigError: no layout out of `max_attempts` kept enough objects and an accepted
            hidden target; `evidence["failures"]` lists why each attempt failed.
    """
    cfg = GeneratorConfig() if config is None else config
    rng = np.random.default_rng(seed)
    robot = load_robot()
    failures: list[str] = []
    for attempt in range(cfg.max_attempts):
        items = _layout(rng, cfg)
        if len(items) < cfg.min_objects:
            failures.append(f"attempt {attempt}: only {len(items)} objects fit")
            continue
        settled = _settle(items, robot, cfg)
        if settled is None:
            failures.append(f"attempt {attempt}: too many objects rejected while settling")
            continue
        sim, alive = settled
        scene, pruned = _with_target(rng, sim, items, alive, cfg, seed, accept)
        if scene is not None:
            return scene
        why = "; ".join(pruned) if pruned else "no object below the visible fraction"
        failures.append(f"attempt {attempt}: {why}")
    raise ConfigError(
        f"seed {seed}: no scene after {cfg.max_attempts} attempts", seed=seed, failures=failures
    )


def _with_target(
    rng,
    sim: Simulator,
    items: list[Item],
    alive: list[int],
    cfg: GeneratorConfig,
    seed: int,
    accept: TargetCheck | None,
) -> tuple[Scene | None, list[str]]:
    """The final scene from the settled `sim` with the first hidden object `accept` keeps.

    Returns (scene, []) or (None, the pruning reasons of every hidden candidate).
    """
    supports = {items[k].support for k in alive}
    camera = Camera(sim.model, [k + 1 for k in alive], *cfg.render_size_px)
    try:
        wanted = [k + 1 for k in alive if k not in supports]
        vis = object_visibility(sim, camera, wanted)
    finally:
        camera.close()
    hidden = [
        oid
        for oid in wanted
        if vis[oid].alone_px >= cfg.min_alone_pixels
        and vis[oid].fraction < cfg.max_visible_fraction
    ]
    reasons = []
    for oid in (hidden[i] for i in rng.permutation(len(hidden))):
        scene = _scene_with_target(rng, sim, items, alive, oid - 1, vis[oid].fraction, cfg, seed)
        why = None if accept is None else accept(scene)
        if why is None:
            return scene, []
        reasons.append(f"target {scene.object(scene.target.object_id).name}: {why}")
    return None, reasons


def _scene_with_target(
    rng,
    sim: Simulator,
    items: list[Item],
    alive: list[int],
    target_k: int,
    visible_fraction: float,
    cfg: GeneratorConfig,
    seed: int,
) -> Scene:
    """The scene file of the settled `sim` with item `target_k` as the target."""
    colours = {k: items[k].colour for k in alive}
    target_colour, target_kind = colours[target_k], items[target_k].shape.kind
    others = [c for c in PALETTE if c != target_colour]
    for k in alive:  # the target is the only object of its kind in its colour
        if k != target_k and items[k].shape.kind == target_kind and colours[k] == target_colour:
            colours[k] = others[int(rng.integers(len(others)))]
    objects = []
    for new_id, k in enumerate(alive, start=1):
        adr = _qpos_adr(sim.model, k + 1)
        qpos = sim.data.qpos[adr : adr + 7]
        quat = qpos[3:] / np.linalg.norm(qpos[3:])
        it = items[k]
        objects.append(
            ObjectSpec(
                new_id,
                f"{colours[k]}_{it.shape.kind}_{new_id}",
                it.shape,
                Pose(
                    (float(qpos[0]), float(qpos[1]), float(qpos[2])),
                    (float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3])),
                ),
                it.mass_kg,
                it.friction,
                PALETTE[colours[k]],
            )
        )
    target_id = alive.index(target_k) + 1
    description = f"the {size_word(items[target_k].shape)} {target_colour} {target_kind}"
    return Scene(
        name=f"clutter_{seed:04d}",
        seed=seed,
        description=(
            f"{len(objects)} packed objects; {description} is {visible_fraction:.0%} visible."
        ),
        table=cfg.table,
        bin=cfg.bin,
        target=TargetSpec(target_id, description),
        objects=tuple(objects),
        provenance=Provenance(generator=GENERATOR_VERSION),
    )
