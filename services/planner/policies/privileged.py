"""Ground-truth grasp options from privileged geometry: the true meshes at the true poses.

The ORACLE and the dataset's pruning both need to know, for every object on the table, which
sets of other objects block its grasps, and whether the camera would see the target once
some objects are gone (the pipeline can only grasp what perception sees).

Perception's clouds show only what the camera sees; here every object's whole surface (its
scene mesh, minus the faces it rests on) is sampled at the simulator's pose and handed to
the same grasp planner the pipeline uses. Its
`blocker_sets` then say: object i can be grasped once any one of these sets is removed.

Never give this to a policy that is evaluated as a method; it is ground truth.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import trimesh

from protocol.errors import InvalidRequest
from services.common.visibility import EXPOSED_MIN_FRACTION, is_seen
from services.grasp.planner import GraspPlanner, ObjectGrasps
from services.robot import RobotModel
from services.sim.camera import Camera
from services.sim.meshes import shape_parts
from services.sim.scene import Scene, Shape
from services.sim.simulator import OBSERVE_Q, Simulator

Options = dict[int, tuple[frozenset[int], ...]]  # object id -> minimal blocker sets


@dataclass(frozen=True)
class SurfaceSampling:
    """How true surfaces are turned into clouds for the grasp planner."""

    spacing_m: float = 0.004  # mean point spacing, as perception's voxel size [m]
    max_points: int = 6000  # per object; large boxes are thinned to this
    # Faces whose outward normal points this far down are skipped: they rest on the table
    # or on another object, where no finger can reach and no camera sees.
    down_normal_z: float = -0.9


class TrueSurfaces:
    """Surface clouds of a scene's objects, meshed once and placed at any poses.

    Args:
        scene: the scene whose shapes are sampled.
        sampling: density and face selection.
    """

    def __init__(self, scene: Scene, sampling: SurfaceSampling | None = None) -> None:
        self.scene = scene
        self.sampling = sampling or SurfaceSampling()
        self._local: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for obj in scene.objects:
            self._local[obj.id] = _sample(obj.shape, self.sampling, seed=obj.id)

    def clouds(
        self, poses: dict[int, np.ndarray]
    ) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
        """World points and normals of the objects in `poses` (id -> T_world_object (4, 4))."""
        points, normals = {}, {}
        for oid, T in poses.items():
            if oid not in self._local:
                raise InvalidRequest(f"object {oid} is not in scene {self.scene.name!r}")
            p, n = self._local[oid]
            R, t = np.asarray(T, float)[:3, :3], np.asarray(T, float)[:3, 3]
            points[oid] = p @ R.T + t
            normals[oid] = n @ R.T
        return points, normals


def _sample(shape: Shape, cfg: SurfaceSampling, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(points, outward normals) on `shape`'s visual mesh in its base frame."""
    mesh: trimesh.Trimesh = shape_parts(shape).visual
    keep = mesh.face_normals[:, 2] > cfg.down_normal_z
    weights = np.where(keep, mesh.area_faces, 0.0)
    count = int(min(cfg.max_points, max(64, weights.sum() / cfg.spacing_m**2)))
    points, faces = trimesh.sample.sample_surface(mesh, count, face_weight=weights, seed=seed)
    return np.asarray(points, float), np.asarray(mesh.face_normals[faces], float)


def true_grasps(
    planner: GraspPlanner,
    surfaces: TrueSurfaces,
    poses: dict[int, np.ndarray],
    table_z: float,
    seed: int = 0,
    only: Iterable[int] | None = None,
) -> dict[int, ObjectGrasps]:
    """The grasp planner's outcome on the true surfaces of the objects in `poses`.

    Args:
        planner: the pipeline's grasp planner (same candidates and checks).
        surfaces: the scene's sampled surfaces.
        poses: id -> T_world_object of the objects present (those still on the table).
        table_z: table top height [m].
        seed: grasp sampling seed.
        only: plan for these objects only (all present objects stay obstacles).
    """
    points, normals = surfaces.clouds(poses)
    return planner.plan(points, normals, table_z, seed, only=only)


def options_around(
    planner: GraspPlanner,
    surfaces: TrueSurfaces,
    poses: dict[int, np.ndarray],
    table_z: float,
    target: int,
    seed: int = 0,
    also: Iterable[int] = (),
) -> Options:
    """Blocker sets of the target and of every object that could matter for reaching it.

    Starts from the target (and `also`, e.g. the objects hiding it), then plans for the
    objects in their blocker sets, then for theirs, and so on: an object no chain of
    blockers leads to never needs to move first. Objects resting on an object join each of
    its sets: lifting it would carry or tip them.
    """
    if target not in poses:
        raise InvalidRequest(f"target {target} is not on the table", present=sorted(poses))
    points, normals = surfaces.clouds(poses)
    loads = resting_on(points, table_z)
    options: Options = {}
    frontier = sorted({target, *also})
    while frontier:
        plan = planner.plan(points, normals, table_z, seed, only=frontier)
        for oid, g in plan.items():  # what rests on an object must go before it
            options[oid] = tuple(
                dict.fromkeys(s | loads.get(oid, frozenset()) for s in g.blocker_sets)
            )
        named = {b for oid in plan for s in options[oid] for b in s}
        frontier = sorted(named - options.keys())
    return options


def resting_on(
    points_by_id: dict[int, np.ndarray], table_z: float, contact_m: float = 0.01
) -> dict[int, frozenset[int]]:
    """Object id -> the objects resting on it (their bottom touches its surface from above).

    Object b rests on a when b's lowest point is above the table and some of a's points lie
    within `contact_m` below it, inside b's footprint box.
    """
    loads: dict[int, set[int]] = {}
    for b, pb in points_by_id.items():
        bottom = float(pb[:, 2].min())
        if bottom < table_z + contact_m:
            continue  # on the table
        lo, hi = pb[:, :2].min(axis=0), pb[:, :2].max(axis=0)
        for a, pa in points_by_id.items():
            if a == b:
                continue
            near = (pa[:, 2] > bottom - contact_m) & (pa[:, 2] < bottom + 0.5 * contact_m)
            inside = np.all((pa[:, :2] >= lo) & (pa[:, :2] <= hi), axis=1)
            if np.any(near & inside):
                loads.setdefault(a, set()).add(b)
    return {a: frozenset(bs) for a, bs in loads.items()}


@dataclass(frozen=True)
class VisibilityConfig:
    """When the target counts as exposed in a scratch render (`services.common.visibility`)."""

    width_px: int = 320  # render size; perception's camera is 640x480 with the same view
    height_px: int = 240
    # Visible pixels over the pixels of the target rendered alone: perception needs a good
    # share of the target's top and front to find a grasp on a single view.
    min_fraction: float = EXPOSED_MIN_FRACTION


class TrueVisibility:
    """How much of the target the scene camera sees when some objects are gone.

    A scratch MuJoCo copy of the scene with the arm at the observe pose, rendered (ground
    truth segmentation only) with the removed objects moved out of view. Create and use it
    on one thread (its GL context is that thread's); `close` releases it.

    Args:
        scene: the scene.
        robot: the shared robot model.
        config: render size and threshold.
    """

    def __init__(
        self, scene: Scene, robot: RobotModel, config: VisibilityConfig | None = None
    ) -> None:
        self.config = config or VisibilityConfig()
        c = self.config
        self.sim = Simulator(scene, robot, c.width_px, c.height_px)
        self.sim.reset(OBSERVE_Q)
        self.camera = Camera(self.sim.model, [o.id for o in scene.objects], c.width_px, c.height_px)
        self._alone: dict[tuple[int, bytes], int] = {}

    def pixels(self, poses: dict[int, np.ndarray], target: int) -> int:
        """Target pixels with the objects in `poses` at their poses and no others."""
        self.sim.place_objects(poses)
        return int(np.count_nonzero(self.camera.segmentation(self.sim.data) == target))

    def _alone_pixels(self, poses: dict[int, np.ndarray], target: int) -> int:
        key = (target, np.asarray(poses[target]).tobytes())
        if key not in self._alone:
            self._alone[key] = self.pixels({target: poses[target]}, target)
        return self._alone[key]

    def _kept_pixels(self, poses: dict[int, np.ndarray], removed: frozenset[int], target: int):
        return self.pixels({oid: T for oid, T in poses.items() if oid not in removed}, target)

    def fraction(self, poses: dict[int, np.ndarray], removed: frozenset[int], target: int) -> float:
        """Visible share of the target once `removed` are gone (0 when it is out of view)."""
        alone = self._alone_pixels(poses, target)
        return self._kept_pixels(poses, removed, target) / alone if alone else 0.0

    def occluders(self, poses: dict[int, np.ndarray], target: int) -> set[int]:
        """Objects that cover some pixel of the target as seen alone."""
        self.sim.place_objects({target: poses[target]})
        alone = self.camera.segmentation(self.sim.data) == target
        self.sim.place_objects(poses)
        covering = self.camera.segmentation(self.sim.data)[alone]
        return {int(i) for i in np.unique(covering)} - {0, target}

    def seen(self, poses: dict[int, np.ndarray], removed: frozenset[int], target: int) -> bool:
        """Whether the target is exposed once `removed` are gone: seen (as perception
        defines it) and at least `min_fraction` of it visible."""
        c, alone = self.config, self._alone_pixels(poses, target)
        visible = self._kept_pixels(poses, removed, target)
        exposed = alone > 0 and visible / alone >= c.min_fraction
        return exposed and is_seen(visible, c.width_px, c.height_px)

    def close(self) -> None:
        self.camera.close()
