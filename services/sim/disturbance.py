"""Which objects a motion disturbed: moved or turned beyond a threshold without being picked.

A pick that knocks a neighbour over or shoves a stack aside has not failed, but a reviewer
of a retrieval method wants to see it: the benchmark counts, per step, every object whose
base frame moved more than `position_m` or turned more than `rotation_deg` during the
executions, leaving out the object being picked, the one the gripper closed on, objects
already in the bin (the pile settles under each deposit) and dropped objects (counted as
drops).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from protocol.errors import ConfigError

Poses = dict[int, np.ndarray]  # object id -> T_world_object (4, 4) [m]


@dataclass(frozen=True)
class DisturbanceConfig:
    """When an object counts as disturbed.

    Attributes:
        position_m: displacement of its base frame beyond which it is disturbed [m].
        rotation_deg: rotation of its base frame beyond which it is disturbed [deg]
            (a toppled object turns by ~90 deg; resting contact shifts are well below 10).
    """

    position_m: float = 0.01
    rotation_deg: float = 10.0

    def __post_init__(self) -> None:
        if not (self.position_m > 0.0 and self.rotation_deg > 0.0):
            raise ConfigError(
                "disturbance thresholds must be > 0",
                position_m=self.position_m, rotation_deg=self.rotation_deg,
            )  # fmt: skip


def rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of the rotation that takes frame `R_a` to `R_b` [rad], in [0, pi]."""
    cos = 0.5 * (float(np.trace(R_a.T @ R_b)) - 1.0)
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def disturbed_objects(
    before: Poses, after: Poses, exclude: Iterable[int], config: DisturbanceConfig
) -> tuple[int, ...]:
    """Objects (sorted ids) of `before` that moved or turned beyond `config` by `after`.

    Args:
        before: poses at the start of the motion.
        after: poses at its end; an id missing here counts as not disturbed.
        exclude: ids never counted (picked, held, in the bin, dropped).
        config: thresholds.
    """
    skip = set(exclude)
    limit_rad = np.deg2rad(config.rotation_deg)
    out = []
    for oid, T0 in before.items():
        T1 = after.get(oid)
        if oid in skip or T1 is None:
            continue
        moved = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3])) > config.position_m
        if moved or rotation_angle_rad(T0[:3, :3], T1[:3, :3]) > limit_rad:
            out.append(oid)
    return tuple(sorted(out))
