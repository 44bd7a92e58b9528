"""Synthetic scenes for the grasp tests: box surfaces sampled with trimesh, with normals, and
occlusion volumes whose occluded voxels fill given world boxes.

Full clouds cover every face. Single-view clouds keep only what the project's one camera at
(-0.25, 0, 0.90) m sees: faces turned toward it, minus points another box (or the box itself)
hides from it, as in the simulator's rendered clouds.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from protocol.messages.volume import FREE, OCCLUDED, OcclusionVolume
from services.robot.model import RobotModel, load_robot


def box_cloud(
    extents_m: tuple[float, float, float],
    centre_world: tuple[float, float, float],
    n: int = 2000,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) surface points and outward normals of an axis-aligned box, world frame [m]."""
    mesh = trimesh.creation.box(extents=extents_m)
    mesh.apply_translation(centre_world)
    points, faces = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(points), np.asarray(mesh.face_normals[faces])


def scene(
    boxes: list[tuple[tuple[float, float, float], tuple[float, float, float]]], n: int = 2000
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Points and normals by object id (1, 2, ...) for boxes given as (extents, centre)."""
    points, normals = {}, {}
    for oid, (extents, centre) in enumerate(boxes, start=1):
        points[oid], normals[oid] = box_cloud(extents, centre, n, seed=oid)
    return points, normals


def boxed_in_scene(gap_m: float = 0.01) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """A 4 x 4 x 6 cm box (id 1) walled in on four sides by 15 cm tall boxes `gap_m` away."""
    x0, tall, wall = 0.55, 0.15, 0.06
    off = 0.02 + gap_m + wall / 2
    long_y = 0.04 + 2 * (gap_m + wall)
    return scene(
        [
            ((0.04, 0.04, 0.06), (x0, 0.0, 0.03)),
            ((wall, long_y, tall), (x0 + off, 0.0, tall / 2)),
            ((wall, long_y, tall), (x0 - off, 0.0, tall / 2)),
            ((0.04, wall, tall), (x0, off, tall / 2)),
            ((0.04, wall, tall), (x0, -off, tall / 2)),
        ]
    )


def _ray_hits_box(origins: np.ndarray, dirs: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """(N,) whether rays from `origins` along `dirs` hit the axis-aligned box [lo, hi]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - origins) / dirs, (hi - origins) / dirs
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    return (t_near <= t_far) & (t_far > 0.0)


CAMERA_WORLD = np.array([-0.25, 0.0, 0.90])  # the scene camera's position [m]


def single_view_scene(
    boxes: list[tuple[tuple[float, float, float], tuple[float, float, float]]],
    n: int = 4000,
    camera_world: np.ndarray = CAMERA_WORLD,
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Points and normals by object id of the box surfaces one camera sees, world frame [m].

    Objects with no visible point are left out, like perception leaves out hidden objects.
    """
    meshes = []
    for extents, centre in boxes:
        mesh = trimesh.creation.box(extents=extents)
        mesh.apply_translation(centre)
        meshes.append(mesh)
    points, normals = {}, {}
    for oid, mesh in enumerate(meshes, start=1):
        p, faces = trimesh.sample.sample_surface(mesh, n, seed=oid)
        nrm = mesh.face_normals[faces]
        to_cam = camera_world - p
        facing = np.einsum("ij,ij->i", nrm, to_cam) > 0.0
        p, nrm, to_cam = p[facing], nrm[facing], to_cam[facing]
        dirs = to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True)
        hidden = np.zeros(len(p), bool)
        for other in meshes:
            hidden |= _ray_hits_box(p + 1e-5 * dirs, dirs, *other.bounds)
        if np.any(~hidden):
            points[oid], normals[oid] = np.asarray(p[~hidden]), np.asarray(nrm[~hidden])
    return points, normals


@pytest.fixture(scope="session")
def robot() -> RobotModel:
    """The shared Panda model."""
    return load_robot()


@pytest.fixture(scope="session")
def make_box_cloud():
    """`box_cloud` as a fixture, so test modules need not import this conftest."""
    return box_cloud


@pytest.fixture(scope="session")
def make_scene():
    """`scene` as a fixture."""
    return scene


@pytest.fixture(scope="session")
def boxed_in():
    """Points and normals of `boxed_in_scene` with 1 cm gaps."""
    return boxed_in_scene(0.01)


@pytest.fixture(scope="session")
def make_single_view():
    """`single_view_scene` as a fixture."""
    return single_view_scene


def region_volume(
    regions: list[tuple[tuple[float, float, float], tuple[float, float, float], list[int]]],
    origin_m: tuple[float, float, float] = (0.2, -0.4, 0.0),
    shape: tuple[int, int, int] = (80, 80, 80),
    voxel_m: float = 0.01,
) -> OcclusionVolume:
    """A volume whose voxels with centres in each world box (lo, hi) [m] are occluded by
    that box's occluder set (later boxes win); all other voxels are free."""
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1)
    centres = np.asarray(origin_m) + (ijk + 0.5) * voxel_m
    states = np.full(shape, FREE, np.uint8)
    set_index = np.zeros(shape, np.int64)
    for row, (lo, hi, _) in enumerate(regions):
        inside = np.all((centres >= lo) & (centres <= hi), axis=-1)
        states[inside] = OCCLUDED
        set_index[inside] = row
    return OcclusionVolume.from_dense(
        origin_m, voxel_m, states, set_index, [list(ids) for _, _, ids in regions]
    )


@pytest.fixture(scope="session")
def make_region_volume():
    """`region_volume` as a fixture."""
    return region_volume
