"""Ground-truth grasp options from privileged geometry: the true meshes at the true poses.

The ORACLE and the dataset's pruning both need to know, for every object on the table, which
sets of other objects block its grasps. Perception's clouds show only what the camera sees;
here every object's whole surface (its scene mesh, minus the faces it rests on) is sampled at
the simulator's pose and handed to the same grasp planner the pipeline uses. Its
`blocker_sets` then say: object i can be grasped once any one of these sets is removed.

Never give this to a policy that is evaluated as a method; it is ground truth.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import trimesh

from protocol.errors import InvalidRequest
from services.grasp.planner import GraspPlanner, ObjectGrasps
from services.sim.meshes import shape_parts
from services.sim.scene import Scene, Shape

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
) -> Options:
    """Blocker sets of the target and of every object that could matter for reaching it.

    Starts from the target, then plans for the objects in its blocker sets, then for theirs,
    and so on: an object no chain of blockers leads to never needs to move first. Objects
    resting on an object join each of its sets: lifting it would carry or tip them.
    """
    if target not in poses:
        raise InvalidRequest(f"target {target} is not on the table", present=sorted(poses))
    points, normals = surfaces.clouds(poses)
    loads = resting_on(points, table_z)
    options: Options = {}
    frontier = [target]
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
