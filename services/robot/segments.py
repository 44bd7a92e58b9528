"""Exact distances of line segments (capsule axes) to each other and to point sets."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def segment_point_gaps(
    tree: cKDTree, a: np.ndarray, b: np.ndarray, radius: np.ndarray, search_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Surface-to-point gaps of capsules a -> b (P, 3) with `radius` (P,) [m].

    Only points whose gap may be below `search_m` [m] are looked at: those within the
    capsule's bounding sphere widened by `search_m`.

    Returns:
        Gaps [m] (M,) of the points found and the capsule (row of `a`) of each, (M,).
    """
    centre = 0.5 * (a + b)
    reach = 0.5 * np.linalg.norm(b - a, axis=1) + radius + search_m
    candidates = tree.query_ball_point(centre, reach)
    counts = np.array([len(c) for c in candidates], dtype=np.intp)
    if counts.sum() == 0:
        return np.zeros(0), np.zeros(0, np.intp)
    idx = np.concatenate([np.asarray(c, dtype=np.intp) for c in candidates])
    owner = np.repeat(np.arange(len(a)), counts)
    pts = tree.data[idx]
    d = b[owner] - a[owner]
    t = np.einsum("ij,ij->i", pts - a[owner], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    closest = a[owner] + np.clip(t, 0.0, 1.0)[:, None] * d
    return np.linalg.norm(pts - closest, axis=1) - radius[owner], owner


def capsule_clearance(
    tree: cKDTree, a: np.ndarray, b: np.ndarray, radius: np.ndarray, search_m: float
) -> float:
    """Min over capsules of point-to-segment distance minus radius [m], capped at `search_m`."""
    gaps, _ = segment_point_gaps(tree, a, b, radius, search_m)
    return float(min(search_m, gaps.min())) if len(gaps) else search_m


def segment_distances(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray):
    """Closest distances [m] between segments p1->q1 and p2->q2, row by row, (P,).

    Vectorised form of the clamped closest-point computation (Ericson, Real-Time
    Collision Detection, 5.1.9), robust to degenerate and parallel segments.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    eps = 1e-12
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, eps)
    s = np.where(t < 0.0, np.clip(-c / np.maximum(a, eps), 0.0, 1.0), s)
    s = np.where(t > 1.0, np.clip((b - c) / np.maximum(a, eps), 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    point2 = e <= eps  # second segment degenerates to a point
    s = np.where(point2, np.clip(-c / np.maximum(a, eps), 0.0, 1.0), s)
    t = np.where(point2, 0.0, t)
    point1 = a <= eps  # first segment degenerates to a point
    s = np.where(point1, 0.0, s)
    t = np.where(point1, np.clip(f / np.maximum(e, eps), 0.0, 1.0), t)
    return np.linalg.norm((p1 + d1 * s[:, None]) - (p2 + d2 * t[:, None]), axis=1)
