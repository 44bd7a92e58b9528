"""Shared geometry of the single-view grasp generators: slabs, occupied intervals, hand poses.

A single camera sees only the faces of an object turned toward it, so these generators do not
pair contact points. They cut the cloud with a thin slab through a grasp centre, spanned by
the closing axis and the approach, and read the object's extent along the closing axis off
the points inside: the visible top face (or front face) already spans the full width even
when the faces the pads will touch are hidden.

Hand frame (`panda_hand`): z = approach, y = closing axis, x = y cross z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.grasp.candidates import Candidate
from services.grasp.hand import HandModel


@dataclass(frozen=True)
class HandReach:
    """What the single-view generators need from the hand, `panda_hand` frame [m].

    Attributes:
        pad_centre_z_m: pad centre along hand z; the contacts sit there.
        pad_tip_m: finger tips beyond the pad centre along hand z.
        pad_half_x_m: half the pad length along hand x.
        palm_gap_m: palm face to pad centre along hand z.
        corners_m: (K, 3) corners of the hand boxes swept back to the pre-grasp.
    """

    pad_centre_z_m: float
    pad_tip_m: float
    pad_half_x_m: float
    palm_gap_m: float
    corners_m: np.ndarray

    @classmethod
    def from_hand(cls, hand: HandModel) -> HandReach:
        """Read the pad placement and swept corners off the hand box model."""
        centre = 0.5 * float(hand.pads_lo_m[2] + hand.pads_hi_m[2])
        return cls(
            pad_centre_z_m=centre,
            pad_tip_m=float(hand.gap_hi_m[2]) - centre,
            pad_half_x_m=0.5 * float(hand.pads_hi_m[0] - hand.pads_lo_m[0]),
            palm_gap_m=centre - float(hand.gap_lo_m[2]),
            corners_m=hand.swept_corners(),
        )


@dataclass(frozen=True)
class SlabCut:
    """Points of one object in hand-frame coordinates about a grasp centre [m].

    Attributes:
        px: (N,) offsets along hand x (across the slab).
        py: (N,) offsets along the closing axis.
        pz: (N,) offsets along the approach (depth into the object).
    """

    px: np.ndarray
    py: np.ndarray
    pz: np.ndarray


def cut(points: np.ndarray, centre: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray):
    """Hand-frame offsets of `points` (N, 3) from `centre` along axes x, y, z (all world) [m]."""
    rel = points - centre
    return SlabCut(rel @ x, rel @ y, rel @ z)


def intervals(s: np.ndarray, gap_m: float, min_m: float, max_m: float) -> list[tuple[float, float]]:
    """Occupied intervals along a line that a parallel gripper could close across.

    The values are split into runs wherever two neighbours are more than `gap_m` apart
    (distinct surfaces, e.g. the two walls of a mug); every group of consecutive runs whose
    total extent lies in [min_m, max_m] is one interval.

    Args:
        s: (N,) coordinates of points along the closing axis [m].
        gap_m: largest gap inside one run [m].
        min_m: narrowest interval kept [m].
        max_m: widest interval kept [m].

    Returns:
        (lo, hi) pairs [m], narrowest groups first within each starting run.
    """
    if len(s) == 0:
        return []
    s = np.sort(s)
    cuts = np.nonzero(np.diff(s) > gap_m)[0]
    lo = s[np.concatenate([[0], cuts + 1])]
    hi = s[np.concatenate([cuts, [len(s) - 1]])]
    out = []
    for i in range(len(lo)):
        for j in range(i, len(lo)):
            width = hi[j] - lo[i]
            if width > max_m:
                break
            if width >= min_m:
                out.append((float(lo[i]), float(hi[j])))
    return out


def contour_quality(
    py: np.ndarray,
    px: np.ndarray,
    lo: float,
    hi: float,
    offset_m: float,
    half_m: float,
) -> float:
    """2-D antipodal quality of an interval: how square the contour is to the closing axis.

    The interval [lo, hi] along the closing axis comes from the slab through the centre. Two
    thin slabs `offset_m` to either side (along hand x) give the same interval's ends there;
    the contour's slope at each end is their shift over the offset. A box closed square to
    its faces or a cylinder across its axis gives 1; across a box corner, 0.71.

    Args:
        py: (N,) closing-axis offsets of the points within the depth band [m].
        px: (N,) hand-x offsets of the same points [m].
        lo: interval start along the closing axis [m].
        hi: interval end along the closing axis [m].
        offset_m: offset of the side slabs along hand x [m].
        half_m: half-thickness of each side slab [m].

    Returns:
        min over both ends of cos(angle between the contour normal and the closing axis); 1
        when neither side slab holds points (an object thinner than the slabs).
    """
    reach = 1.5 * offset_m  # measures slopes up to 56 deg
    ends: list[tuple[float, float] | None] = []
    for sign in (1.0, -1.0):
        s = py[np.abs(px - sign * offset_m) <= half_m]
        s = s[(s >= lo - reach) & (s <= hi + reach)]
        ends.append((float(s.min()), float(s.max())) if len(s) else None)
    plus, minus = ends
    if plus is not None and minus is not None:
        span = 2.0 * offset_m
        slopes = ((plus[0] - minus[0]) / span, (plus[1] - minus[1]) / span)
    elif plus is not None or minus is not None:
        side = plus or minus or (lo, hi)  # the one side that holds points
        slopes = ((side[0] - lo) / offset_m, (side[1] - hi) / offset_m)  # inward or outward
    else:
        return 1.0
    return float(min(1.0 / np.sqrt(1.0 + k * k) for k in slopes))


def hand_candidate(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    mid_world: np.ndarray,
    width_m: float,
    score: float,
    reach: HandReach,
    radial: np.ndarray,
) -> Candidate:
    """A candidate whose contacts straddle `mid_world` along y, at the pad centre.

    The hand is turned 180 deg about its approach when that points its x axis back toward the
    robot base, like the antipodal generator does, so both generators use one convention.
    """
    if x @ radial < 0.0:
        x, y = -x, -y
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = mid_world - reach.pad_centre_z_m * z
    half = 0.5 * width_m * y
    return Candidate(
        T, float(width_m), float(score), np.stack([mid_world - half, mid_world + half])
    )


def lowest_z(reach: HandReach, x: np.ndarray, y: np.ndarray, z: np.ndarray, mid: np.ndarray):
    """World z of the lowest swept hand point when the contacts sit at `mid` [m]."""
    r_z = np.array([x[2], y[2], z[2]])
    return float(mid[2] - reach.pad_centre_z_m * z[2] + np.min(reach.corners_m @ r_z))


def finite_points(points_world: np.ndarray) -> np.ndarray:
    """The (N, 3) float rows of `points_world` [m] that hold no NaN or inf."""
    points = np.asarray(points_world, float).reshape(-1, 3)
    return points[np.isfinite(points).all(axis=1)]


def radial_of(points: np.ndarray) -> np.ndarray:
    """Unit horizontal direction from the robot base (world origin) to the cloud's centroid."""
    c = points.mean(axis=0)
    r = np.array([c[0], c[1], 0.0])
    n = np.linalg.norm(r)
    return r / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
