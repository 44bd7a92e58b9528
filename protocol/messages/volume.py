"""Occlusion volume and mask-boundary messages: what perception knows beyond the visible surfaces.

The occlusion volume is a voxel grid over the workspace. Each voxel is unknown (never seen),
free (a camera ray passed through it), occupied (a seen surface lies in it) or occluded (it
lies behind a seen surface); occluded voxels carry the set of object ids whose surfaces hide
them. On the wire the state grid travels as run lengths over the flattened grid and the
occluder sets as one index per occluded voxel into a table of distinct sets, so a scene of
20 objects costs about 100 kB at 1 cm (a few runs per voxel column) instead of the 250 kB
of a dense state grid plus a set per voxel.
"""

from __future__ import annotations

import numpy as np

from protocol.codec import array, struct

# Voxel state codes in `OcclusionVolume.state_values` (array data, not an enumeration field).
UNKNOWN, FREE, OCCUPIED, OCCLUDED = 0, 1, 2, 3
VOXEL_STATES = ("unknown", "free", "occupied", "occluded")


@struct
class OcclusionVolume:
    """The workspace voxel grid with per-voxel state and occluder sets.

    Voxel (ix, iy, iz) spans `origin_m + voxel_m * (ix, iy, iz)` to `... + voxel_m` in the
    world frame; its flat index is `(ix * ny + iy) * nz + iz` for `shape = (nx, ny, nz)`.

    Attributes:
        origin_m: world-frame corner of voxel (0, 0, 0) [m].
        voxel_m: voxel edge length [m].
        shape: voxel counts along world x, y, z.
        state_runs: run lengths over the flattened state grid, uint32; they sum to nx*ny*nz.
        state_values: the state code of each run (`VOXEL_STATES`), uint8.
        occluded_set: for each occluded voxel in flat-index order, its row in `occluder_sets`.
        occluder_sets: the distinct occluder sets, each a sorted list of object ids; a voxel
            hidden only by the background (table, bin, floor) has the empty set.
        region_m3: object id -> volume of the voxels it occludes (its occlusion region) [m³].
    """

    origin_m: tuple[float, float, float]
    voxel_m: float
    shape: tuple[int, int, int]
    state_runs: np.ndarray = array("<u4", (None,))
    state_values: np.ndarray = array("|u1", (None,))
    occluded_set: np.ndarray = array("<u2", (None,))
    occluder_sets: list[list[int]]
    region_m3: dict[int, float]

    def __post_init__(self) -> None:
        if self.voxel_m <= 0 or min(self.shape) < 1:
            raise ValueError(f"voxel_m must be > 0 and shape >= 1, got {self.voxel_m} {self.shape}")
        if len(self.state_runs) != len(self.state_values):
            raise ValueError("state_runs and state_values differ in length")
        total = int(np.prod(self.shape, dtype=np.int64))
        if int(self.state_runs.sum(dtype=np.int64)) != total:
            raise ValueError(f"state runs cover {int(self.state_runs.sum())} voxels, not {total}")
        if len(self.state_values) and int(self.state_values.max()) >= len(VOXEL_STATES):
            raise ValueError(f"voxel state codes must be < {len(VOXEL_STATES)}")
        n_occluded = int(self.state_runs[self.state_values == OCCLUDED].sum(dtype=np.int64))
        if len(self.occluded_set) != n_occluded:
            raise ValueError(
                f"{len(self.occluded_set)} occluder-set indices for {n_occluded} occluded voxels"
            )
        if len(self.occluded_set) and int(self.occluded_set.max()) >= len(self.occluder_sets):
            raise ValueError("an occluded voxel refers to a missing occluder set")

    @classmethod
    def from_dense(
        cls,
        origin_m: tuple[float, float, float],
        voxel_m: float,
        states: np.ndarray,
        set_index: np.ndarray,
        sets: list[list[int]],
    ) -> OcclusionVolume:
        """Encode a dense (nx, ny, nz) state grid and per-voxel set index (used where occluded).

        `set_index` is (nx, ny, nz) with the row in `sets` of each occluded voxel (other
        voxels' entries are ignored). Region volumes are computed here.
        """
        if len(sets) > np.iinfo(np.uint16).max + 1:
            raise ValueError(f"{len(sets)} distinct occluder sets; the wire form holds 65536")
        flat = np.ascontiguousarray(states, dtype=np.uint8).reshape(-1)
        if len(flat):
            change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
            starts = np.concatenate([[0], change])
            runs = np.diff(np.concatenate([starts, [len(flat)]]))
        else:
            starts = runs = np.zeros(0, np.int64)
        occluded = flat == OCCLUDED
        index = np.asarray(set_index).reshape(-1)[occluded].astype(np.uint16)
        per_set = np.bincount(index, minlength=len(sets)) if len(sets) else np.zeros(0)
        voxel_m3 = float(voxel_m) ** 3
        region: dict[int, float] = {}
        for row, ids in enumerate(sets):
            for oid in ids:
                region[int(oid)] = region.get(int(oid), 0.0) + float(per_set[row]) * voxel_m3
        shape = tuple(int(s) for s in states.shape)
        return cls(
            origin_m=tuple(float(v) for v in origin_m),  # type: ignore[arg-type]
            voxel_m=float(voxel_m),
            shape=shape,  # type: ignore[arg-type]
            state_runs=runs.astype(np.uint32),
            state_values=flat[starts].astype(np.uint8),
            occluded_set=index,
            occluder_sets=[sorted(int(i) for i in s) for s in sets],
            region_m3=dict(sorted(region.items())),
        )

    def dense_states(self) -> np.ndarray:
        """The (nx, ny, nz) uint8 state grid."""
        return np.repeat(self.state_values, self.state_runs.astype(np.int64)).reshape(self.shape)

    def occluded_voxels(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres of the occluded voxels (M, 3) [m] and their rows in `occluder_sets` (M,)."""
        flat = np.flatnonzero(self.dense_states().reshape(-1) == OCCLUDED)
        ijk = np.stack(np.unravel_index(flat, self.shape), axis=1)
        centres = np.asarray(self.origin_m) + (ijk + 0.5) * self.voxel_m
        return centres, self.occluded_set.astype(np.int64)

    def occluded_by(self, object_id: int) -> np.ndarray:
        """Centres (M, 3) [m] of the voxels that `object_id` occludes (its occlusion region)."""
        centres, rows = self.occluded_voxels()
        hit = np.array([object_id in s for s in self.occluder_sets], bool)
        return centres[hit[rows]] if len(hit) else np.zeros((0, 3))


@struct
class BoundarySide:
    """One object's side of a shared mask boundary.

    The per-pixel arrays have one entry per boundary pixel of this object with a valid
    depth: the pixels of this object's mask that the other object's dilated mask covers.

    Attributes:
        object_id: the object.
        pixel_count: boundary pixels with valid depth.
        mean_depth_m: mean camera depth of those pixels [m].
        normal_z: world z component of each pixel's unit surface normal.
        gap_m: each pixel's 3D distance to the other object's nearest surface point [m].
        dz_m: each pixel's world z minus that nearest point's world z [m].
    """

    object_id: int
    pixel_count: int
    mean_depth_m: float
    normal_z: np.ndarray = array("<f4", (None,))
    gap_m: np.ndarray = array("<f4", (None,))
    dz_m: np.ndarray = array("<f4", (None,))

    def __post_init__(self) -> None:
        n = len(self.normal_z)
        if len(self.gap_m) != n or len(self.dz_m) != n or self.pixel_count != n:
            raise ValueError("boundary arrays and pixel_count must agree in length")


@struct
class Boundary:
    """The shared boundary of two adjacent objects (their dilated masks intersect).

    Attributes:
        a: the side of the object with the smaller id.
        b: the side of the other object.
    """

    a: BoundarySide
    b: BoundarySide

    def __post_init__(self) -> None:
        if self.a.object_id >= self.b.object_id:
            raise ValueError("boundary sides must be ordered by object id (a < b)")
