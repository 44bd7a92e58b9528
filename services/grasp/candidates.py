"""Antipodal grasp candidates on one object's world-frame point cloud with normals.

A candidate is a closing axis through two contact points whose normals lie inside the
friction cone of the line joining them, plus an approach direction perpendicular to that
axis. Pairs come from random point pairs (any shape) and from the object's principal axes
(box-like objects). Approaches are sampled about the closing axis, always including the most
top-down one and the one from the robot's side; approaches from below are dropped.

Hand frame (`panda_hand`): z = approach, y = closing axis, x = y cross z. The contacts sit
`depth` [m] along hand z from the hand origin, inside the finger pads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol.errors import ConfigError, InvalidRequest


@dataclass(frozen=True)
class Candidate:
    """One 6-DoF grasp hypothesis.

    Attributes:
        T_world_hand: (4, 4) pose of `panda_hand` at the grasp, world frame [m].
        width_m: object extent between the pads along the closing axis [m].
        score: heuristic quality in [0, 1], higher is better.
        contacts_world: (2, 3) the two contact points, world frame [m].
    """

    T_world_hand: np.ndarray
    width_m: float
    score: float
    contacts_world: np.ndarray


@dataclass(frozen=True)
class HandEnvelope:
    """What candidate poses need from the hand model, all in the `panda_hand` frame [m].

    Attributes:
        pad_z_min_m: pad start along hand z.
        pad_z_max_m: pad end along hand z.
        palm_z_m: palm face (nearest hand point between the fingers) along hand z.
        corners_m: (K, 3) corners of the hand boxes swept back to the pre-grasp; the lowest
            point of the hand over the approach is one of them.
    """

    pad_z_min_m: float
    pad_z_max_m: float
    palm_z_m: float
    corners_m: np.ndarray


@dataclass(frozen=True)
class CandidateConfig:
    """Sampling and scoring of antipodal candidates."""

    n_anchors: int = 256  # points drawn as first contacts
    n_partners: int = 1024  # points drawn as possible second contacts
    n_pairs: int = 24  # antipodal pairs kept after non-maximum suppression
    friction_cone_deg: float = 17.0  # half-angle between each normal and the closing line [deg]
    max_width_m: float = 0.07  # widest graspable extent: 0.08 m opening minus 0.01 m margin [m]
    min_width_m: float = 0.004  # narrower pairs are noise on one surface [m]
    pair_separation_m: float = 0.01  # two kept pairs have midpoints at least this apart [m]
    axis_line_radius_m: float = 0.006  # points this close to a principal line count on it [m]
    n_approaches: int = 8  # approach directions sampled about each closing axis
    max_approach_up: float = 0.1  # drop approaches whose world z component exceeds this
    table_clearance_m: float = 0.006  # finger tips kept this far above the table [m]
    palm_clearance_m: float = 0.006  # object kept this far from the palm face [m]
    pad_edge_m: float = 0.003  # contacts kept this far inside the pad ends [m]
    max_candidates: int = 96  # best-scored candidates kept per object
    w_antipodal: float = 1.0  # score weight: normals aligned with the closing line
    w_centroid: float = 1.0  # score weight: contact midpoint close to the object centroid
    w_top_down: float = 1.0  # score weight: approach along gravity
    w_robot_side: float = 0.5  # score weight: approach pointing away from the robot base

    def __post_init__(self) -> None:
        if not 0.0 < self.friction_cone_deg < 90.0:
            raise ConfigError("friction_cone_deg must be in (0, 90)", got=self.friction_cone_deg)
        if not 0.0 <= self.min_width_m < self.max_width_m:
            raise ConfigError(
                "need 0 <= min_width_m < max_width_m",
                min_width_m=self.min_width_m,
                max_width_m=self.max_width_m,
            )
        if min(self.n_anchors, self.n_partners, self.n_pairs, self.n_approaches) < 1:
            raise ConfigError("sample counts must be >= 1")


@dataclass(frozen=True)
class _Pairs:
    """Closing axes: midpoints (P,3), unit axes (P,3), widths (P,), contacts (P,2,3), quality."""

    mid: np.ndarray
    axis: np.ndarray
    width: np.ndarray
    contacts: np.ndarray
    quality: np.ndarray  # min |cos| of the two normals against the axis


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _random_pairs(
    points: np.ndarray, normals: np.ndarray, rng: np.random.Generator, cfg: CandidateConfig
) -> _Pairs:
    """Antipodal pairs among random anchor x partner point pairs, thinned by separation."""
    n = len(points)
    anchors = rng.choice(n, size=min(cfg.n_anchors, n), replace=False)
    partners = rng.choice(n, size=min(cfg.n_partners, n), replace=False)
    centre = points.mean(axis=0)
    p_a, n_a = points[anchors] - centre, normals[anchors]
    p_b, n_b = points[partners] - centre, normals[partners]
    # All (S, M) pair quantities as matrix products, no (S, M, 3) tensor.
    dist_sq = (p_a * p_a).sum(1)[:, None] + (p_b * p_b).sum(1)[None, :] - 2.0 * p_a @ p_b.T
    proj_a = n_a @ p_b.T - (n_a * p_a).sum(1)[:, None]  # n_a . (p_b - p_a)
    proj_b = (n_b * p_b).sum(1)[None, :] - p_a @ n_b.T  # n_b . (p_b - p_a)
    cos_cone = np.cos(np.deg2rad(cfg.friction_cone_deg))
    lim_sq = cos_cone**2 * dist_sq
    ok = (dist_sq >= cfg.min_width_m**2) & (dist_sq <= cfg.max_width_m**2)
    ok &= (proj_a * proj_a >= lim_sq) & (proj_b * proj_b >= lim_sq)
    ia, ip = np.nonzero(ok)
    dist = np.sqrt(dist_sq[ia, ip])
    d_hat = (p_b[ip] - p_a[ia]) / dist[:, None]
    quality = np.minimum(np.abs(proj_a[ia, ip]), np.abs(proj_b[ia, ip])) / dist
    p_a, p_b = p_a[ia] + centre, p_b[ip] + centre
    mid = 0.5 * (p_a + p_b)
    order = np.argsort(-(quality + rng.uniform(0.0, 0.05, len(quality))), kind="stable")
    # Greedy by rank: a pair is kept unless a kept one is near it and parallel to it.
    ranked = order[: 50 * cfg.n_pairs]
    ranked_mid, ranked_axis, cos_parallel = mid[ranked], d_hat[ranked], np.cos(np.deg2rad(20.0))
    ruled_out = np.zeros(len(ranked), bool)  # by a kept pair
    chosen: list[int] = []
    for rank, k in enumerate(ranked.tolist()):
        if ruled_out[rank]:
            continue
        chosen.append(k)
        if len(chosen) == cfg.n_pairs:
            break
        sep = np.linalg.norm(ranked_mid - mid[k], axis=1)
        parallel = np.abs(ranked_axis @ d_hat[k]) > cos_parallel
        ruled_out |= (sep < cfg.pair_separation_m) & parallel
    c = np.asarray(chosen, int)
    return _Pairs(
        mid=mid[c],
        axis=d_hat[c],
        width=dist[c],
        contacts=np.stack([p_a[c], p_b[c]], axis=1),
        quality=quality[c],
    )


def _principal_pairs(points: np.ndarray, normals: np.ndarray, cfg: CandidateConfig) -> _Pairs:
    """Closing axes along the principal axes, through the centroid and near both ends.

    Needs three principal axes, so at least three points; fewer give no pairs.
    """
    rows: list[tuple[np.ndarray, np.ndarray, float, np.ndarray, float]] = []
    if len(points) < 3:
        return _pairs_of(rows)
    centroid = points.mean(axis=0)
    _, _, axes = np.linalg.svd(points - centroid, full_matrices=False)
    cos_cone = np.cos(np.deg2rad(cfg.friction_cone_deg))
    for i, u in enumerate(axes):
        others = [axes[j] for j in range(3) if j != i]
        w = max(others, key=lambda v: abs(v[2]))  # the most vertical other axis
        extent_w = np.ptp((points - centroid) @ w)
        shift = max(0.5 * extent_w - 0.02, 0.0)
        for offset in (0.0, shift, -shift) if shift > 0.0 else (0.0,):
            origin = centroid + offset * w
            rel = points - origin
            along = rel @ u
            perp = np.linalg.norm(rel - along[:, None] * u, axis=1)
            on_line = np.nonzero(perp < cfg.axis_line_radius_m)[0]
            if len(on_line) < 2:
                continue
            lo, hi = on_line[np.argmin(along[on_line])], on_line[np.argmax(along[on_line])]
            width = float(along[hi] - along[lo])
            quality = float(min(abs(normals[lo] @ u), abs(normals[hi] @ u)))
            if cfg.min_width_m <= width <= cfg.max_width_m and quality >= cos_cone:
                contacts = np.stack([origin + along[lo] * u, origin + along[hi] * u])
                rows.append((contacts.mean(axis=0), u, width, contacts, quality))
    return _pairs_of(rows)


def _pairs_of(rows: list[tuple[np.ndarray, np.ndarray, float, np.ndarray, float]]) -> _Pairs:
    """(mid, axis, width, contacts, quality) rows as `_Pairs`; none gives empty arrays."""
    if not rows:
        return _Pairs(
            np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2, 3)), np.zeros(0)
        )
    mid, axis, width, contacts, quality = (np.asarray(col) for col in zip(*rows, strict=True))
    return _Pairs(mid, axis, width, contacts, quality)


def _approaches(axis: np.ndarray, radial: np.ndarray, n: int) -> np.ndarray:
    """(P, n + 1, 3) unit approaches perpendicular to each axis: top-down first, robot side last."""
    down = np.array([0.0, 0.0, -1.0])
    e1 = down - (axis @ down)[:, None] * axis
    degenerate = np.linalg.norm(e1, axis=1) < 1e-3  # vertical closing axis: no top-down
    side = radial - (axis @ radial)[:, None] * axis
    e1[degenerate] = side[degenerate]
    e1 = _unit(e1)
    e2 = np.cross(axis, e1)
    theta = 2.0 * np.pi * np.arange(n) / n
    ring = (
        np.cos(theta)[None, :, None] * e1[:, None, :]
        + np.sin(theta)[None, :, None] * e2[:, None, :]
    )
    return np.concatenate([ring, _unit(side)[:, None, :]], axis=1)


def generate_candidates(
    points_world: np.ndarray,
    normals_world: np.ndarray,
    *,
    table_z: float,
    hand: HandEnvelope,
    rng: np.random.Generator,
    config: CandidateConfig,
) -> list[Candidate]:
    """Scored grasp candidates for one object, deterministic given `rng`.

    Args:
        points_world: (N, 3) surface points of the object, world frame [m].
        normals_world: (N, 3) surface normals (either sign), world frame.
        table_z: height of the table top [m].
        hand: pad placement and box corners of the hand (from the hand model).
        rng: source of all sampling randomness.
        config: sampling and scoring parameters.

    Returns:
        At most `config.max_candidates` candidates: first those whose finger tips can clear
        the table and whose palm can clear the object, then the rest; by score within each.
    """
    points = np.asarray(points_world, float)
    normals = np.asarray(normals_world, float)
    if points.ndim != 2 or points.shape[1] != 3 or normals.shape != points.shape:
        raise InvalidRequest("points and normals must both be (N, 3)", points=points.shape)
    norm = np.linalg.norm(normals, axis=1)
    usable = np.isfinite(points).all(axis=1) & (norm > 1e-9)
    points, normals = points[usable], normals[usable] / norm[usable, None]
    if len(points) < 2:
        return []
    found = [_random_pairs(points, normals, rng, config), _principal_pairs(points, normals, config)]
    pairs = _Pairs(
        *(np.concatenate([getattr(p, f) for p in found]) for f in _Pairs.__dataclass_fields__)
    )
    if len(pairs.width) == 0:
        return []
    centroid = points.mean(axis=0)
    radius_m = max(float(np.percentile(np.linalg.norm(points - centroid, axis=1), 90)), 1e-3)
    radial = np.array([centroid[0], centroid[1], 0.0])
    radial = radial / max(np.linalg.norm(radial), 1e-9)

    a = _approaches(pairs.axis, radial, config.n_approaches)  # (P, A, 3)
    y = np.broadcast_to(pairs.axis[:, None, :], a.shape)
    x = np.cross(y, a)
    flip = (x @ radial) < 0.0  # canonical sign: hand x away from the base, like the home pose
    x = np.where(flip[..., None], -x, x)
    y = np.where(flip[..., None], -y, y)
    mid = np.broadcast_to(pairs.mid[:, None, :], a.shape)

    # Contact depth along hand z: the pad centre, or deeper (towards the finger tips) so the
    # tips clear the table and the object clears the palm. Candidates that cannot meet both
    # are kept but ranked after those that can.
    depth_lo = hand.pad_z_min_m + config.pad_edge_m
    depth_hi = hand.pad_z_max_m - config.pad_edge_m
    depth_nominal = 0.5 * (depth_lo + depth_hi)
    # Lowest hand point = mid_z - depth * a_z + min over corners of (corner . R[2]).
    r_z = np.stack([x[..., 2], y[..., 2], a[..., 2]], axis=-1)  # (P, A, 3) world z row of R
    lowest_rel = (r_z @ hand.corners_m.T).min(axis=-1)
    slack = mid[..., 2] + lowest_rel - table_z - config.table_clearance_m  # at depth 0
    down = np.maximum(-a[..., 2], 1e-6)
    for_table = np.where(a[..., 2] < 0.0, -slack / down, -np.inf)
    along = (points @ a.reshape(-1, 3).T).min(axis=0).reshape(a.shape[:2])  # (P, A)
    extent_back = np.einsum("pak,pak->pa", mid, a) - along  # object behind the contacts
    for_palm = hand.palm_z_m + config.palm_clearance_m + extent_back
    required = np.maximum(for_table, for_palm)
    depth = np.clip(np.maximum(depth_nominal, required), depth_lo, depth_hi)
    feasible = (required <= depth_hi) & (slack - depth * a[..., 2] >= 0.0)

    antipodal = (pairs.quality - np.cos(np.deg2rad(config.friction_cone_deg))) / (
        1.0 - np.cos(np.deg2rad(config.friction_cone_deg))
    )
    centred = 1.0 - np.minimum(np.linalg.norm(pairs.mid - centroid, axis=1) / radius_m, 1.0)
    weights = config.w_antipodal + config.w_centroid + config.w_top_down + config.w_robot_side
    score = (
        config.w_antipodal * antipodal[:, None]
        + config.w_centroid * centred[:, None]
        + config.w_top_down * np.maximum(-a[..., 2], 0.0)
        + config.w_robot_side * np.maximum(a @ radial, 0.0)
    ) / weights

    allowed = a[..., 2] <= config.max_approach_up
    ip, ia = np.nonzero(allowed)
    order = np.lexsort((-score[ip, ia], ~feasible[ip, ia]))[: config.max_candidates]
    out: list[Candidate] = []
    for k in order:
        i, j = ip[k], ia[k]
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x[i, j], y[i, j], a[i, j]])
        T[:3, 3] = mid[i, j] - depth[i, j] * a[i, j]
        out.append(
            Candidate(T, float(pairs.width[i]), float(score[i, j]), pairs.contacts[i].copy())
        )
    return out
