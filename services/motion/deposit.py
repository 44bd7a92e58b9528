"""Where a grasped object goes into the bin, and how the hand gets it down there and back.

Release spots are a grid over the bin's inner floor, each with four hand-down yaws. A spot
and yaw count only when the carried object's footprint (its points seen from above) lies
inside the walls with the carry clearance; its fill is the highest seen bin content under
that footprint (the floor if none). Spots are tried lowest fill first, nearest to the
robot's base next: an object goes onto the bin floor beside what is already there rather
than onto it, where it would stand on a pile above the walls and topple out. For each,
the hand is placed pointing down high enough that the object clears the walls and the
fill, and lowered until the object is `release_height_m` above the fill, or less far
where the hand would not fit between the walls and the contents (the hand capsule is
25 cm long). The first spot released at the planned height is used; when none within
`max_tries` is, the one releasing the object lowest. After the release, the open hand is
raised until its fingers are above the released object's top, since a hand left around it
would drag it out of the bin on the next move.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import maximum_filter

from protocol.errors import InvalidRequest, PlanningFailed
from services.motion.cartesian import CartesianPlanner
from services.motion.scene import BinBox, PickScene
from services.robot.collision import CollisionScene, RobotCollision
from services.robot.kinematics import fk_hand, seeds_toward, solve_ik_multi
from services.robot.model import RobotModel

_YAWS_RAD = (0.0, 0.5 * np.pi, -0.5 * np.pi, np.pi)  # hand yaws tried, from the lift's


@dataclass(frozen=True)
class DepositLimits:
    """Heights, clearances and search size of the deposition.

    Attributes:
        place_height_m: lowest hand height over the bin floor at the place pose [m].
        place_clearance_m: object bottom over the walls and the fill at the place pose [m].
        release_height_m: object bottom over the fill at the release [m].
        fill_margin_m: bin contents this far beside the object's footprint, beyond the
            carry clearance, count as under it [m].
        fill_step_m: fills that differ by less are ranked as equal, so that the nearer
            spot wins [m].
        grid_n: release spots per bin axis.
        max_tries: place poses (spot and yaw) checked before giving up.
    """

    place_height_m: float
    place_clearance_m: float
    release_height_m: float
    fill_margin_m: float
    fill_step_m: float
    grid_n: int
    max_tries: int


@dataclass(frozen=True)
class Deposit:
    """The chosen release.

    Attributes:
        q_place_rad: hand-down arm joints over the spot [rad], (7,).
        q_lower_rad: the straight lowering from `q_place_rad` [rad], (N, 7), N >= 1.
        lower_m: how far the hand goes down [m].
        spot_xy_m: the spot [m], (2,).
        fill_z_m: the fill under the object's footprint there [m].
    """

    q_place_rad: np.ndarray
    q_lower_rad: np.ndarray
    lower_m: float
    spot_xy_m: np.ndarray
    fill_z_m: float


def hang_m(attached_hand_m: np.ndarray, attached_radius_m: float) -> float:
    """How far the attached object reaches below the hand origin along hand z [m]."""
    return float(attached_hand_m[:, 2].max()) + attached_radius_m


def _hand_down(yaw: float, xy: np.ndarray, z: float) -> np.ndarray:
    """T_world_hand (4, 4) pointing down, hand x at `yaw` [rad], origin at (xy, z) [m]."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = [xy[0], xy[1], z]
    return T


def ranked_spots(
    attached_hand_m: np.ndarray,
    pick_scene: PickScene,
    yaws_rad: np.ndarray,
    keep_m: float,
    limits: DepositLimits,
) -> list[tuple[float, np.ndarray, float]]:
    """(fill z [m], spot xy [m], yaw [rad]) of every spot and yaw whose footprint fits in
    the bin `keep_m` [m] from the walls, lowest fill first, then nearest to the base.

    The fill is read from a height map of the bin contents on a `fill_step_m` grid, each
    cell raised to the highest cell within `keep_m + fill_margin_m` (a disk), at the cells
    under the footprint's points.
    """
    bin_box = pick_scene.bin_box
    if bin_box is None:
        raise InvalidRequest("a deposit needs the bin's geometry")
    centre, half = bin_box.centre_m[:2], 0.5 * bin_box.inner_size_m
    floor_z = float(bin_box.centre_m[2])
    axes = [np.linspace(-h, h, limits.grid_n) for h in half]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2) + centre
    heights = _height_map(pick_scene.bin_contents_m, bin_box, keep_m + limits.fill_margin_m, limits)
    origin = centre - half
    px, py = attached_hand_m[:, 0], attached_hand_m[:, 1]
    ranked = []
    for yaw in yaws_rad:
        c, s = np.cos(yaw), np.sin(yaw)
        foot = np.stack([c * px + s * py, s * px - c * py], axis=1)  # hand-down rotation
        lo, hi = foot.min(axis=0), foot.max(axis=0)
        fits = np.all(
            (grid + lo >= centre - half + keep_m) & (grid + hi <= centre + half - keep_m), axis=1
        )
        spots = grid[fits]
        cells = np.floor((spots[:, None, :] + foot[None] - origin) / limits.fill_step_m)
        cells = np.clip(cells.astype(np.intp), 0, np.array(heights.shape) - 1)
        fills = np.maximum(heights[cells[..., 0], cells[..., 1]].max(axis=1), floor_z)
        ranked += [(float(f), spot, float(yaw)) for f, spot in zip(fills, spots, strict=True)]
    ranked.sort(key=lambda r: (np.floor(r[0] / limits.fill_step_m), float(np.hypot(*r[1]))))
    return ranked


def _height_map(
    contents: np.ndarray, bin_box: BinBox, reach_m: float, limits: DepositLimits
) -> np.ndarray:
    """Highest content z [m] per `fill_step_m` cell of the inner floor, dilated by `reach_m`
    [m] (the floor where nothing is), (X, Y)."""
    half = 0.5 * bin_box.inner_size_m
    shape = tuple(int(n) for n in np.ceil(2.0 * half / limits.fill_step_m) + 1)
    heights = np.full(shape, float(bin_box.centre_m[2]))
    if len(contents):
        cells = np.floor((contents[:, :2] - bin_box.centre_m[:2] + half) / limits.fill_step_m)
        cells = np.clip(cells.astype(np.intp), 0, np.array(shape) - 1)
        np.maximum.at(heights, (cells[:, 0], cells[:, 1]), contents[:, 2])
    r = int(np.ceil(reach_m / limits.fill_step_m))
    di, dj = np.mgrid[-r : r + 1, -r : r + 1]
    disk = np.hypot(di, dj) * limits.fill_step_m <= reach_m + 0.5 * limits.fill_step_m
    return maximum_filter(heights, footprint=disk, mode="nearest")


def plan_deposit(
    robot: RobotModel,
    collision: RobotCollision,
    cartesian: CartesianPlanner,
    lift_q: np.ndarray,
    attached_hand_m: np.ndarray,
    pick_scene: PickScene,
    carry: CollisionScene,
    limits: DepositLimits,
) -> Deposit:
    """The reachable, collision-free release that lets the object go lowest.

    Args:
        robot: the shared robot model.
        collision: capsule model for the validity checks.
        cartesian: straight-line planner for the lowering.
        lift_q: arm joints at the end of the extraction [rad], (7,); the first IK seed.
        attached_hand_m: the grasped object in the hand frame [m], (M, 3).
        pick_scene: obstacles of the pick, with the bin and its contents.
        carry: the scene the carried object must clear (its radius included); the
            lowering drops its table test (inside the bin the walls and floor are points).
        limits: heights, clearances and search size.

    Raises:
        PlanningFailed: no release was found; the evidence lists what each try met.
    """
    bin_box = pick_scene.bin_box
    if bin_box is None:
        raise InvalidRequest("a deposit needs the bin's geometry")
    floor_z = float(bin_box.centre_m[2])
    wall_top_z = floor_z + bin_box.wall_height_m
    hang = hang_m(attached_hand_m, carry.attached_radius_m)
    x_lift = fk_hand(robot, lift_q)[:3, 0]
    yaw0 = float(np.arctan2(x_lift[1], x_lift[0]))
    keep_m = carry.attached_radius_m + carry.margin_m
    spots = ranked_spots(attached_hand_m, pick_scene, yaw0 + np.array(_YAWS_RAD), keep_m, limits)
    seeds = [lift_q, *seeds_toward(robot, bin_box.centre_m)]
    in_bin = replace(carry, table_z_m=None)
    # The fingers open at the release: they must fit there too, or the retreat starts stuck.
    opened = replace(in_bin, finger_m=OPEN_FINGER_M, attached_hand_m=None)
    tried: list[dict] = []
    feasible: list[tuple[float, int, Deposit]] = []  # (object bottom z at release [m], try)
    for fill_z, spot, yaw in spots[: limits.max_tries]:
        hand_z = max(
            floor_z + limits.place_height_m,
            max(wall_top_z, fill_z) + limits.place_clearance_m + hang,
        )
        record: dict = {"xy_m": np.round(spot, 3).tolist(), "yaw_rad": round(yaw, 3)}
        tried.append(record)
        q = solve_ik_multi(robot, _hand_down(yaw, spot, hand_z), seeds)
        if q is None:
            record["place"] = "no IK"
            continue
        if not collision.is_valid(q, carry):
            record["place"] = collision.diagnose(q, carry)
            continue
        full_m = max(0.0, hand_z - hang - fill_z - limits.release_height_m)
        lower_m = _deepest_release(
            robot, collision, q, (yaw, spot, hand_z), full_m, (in_bin, opened), limits
        )
        drop_m = full_m - lower_m
        record["drop_m"] = round(drop_m, 3)
        bottom_z = fill_z + limits.release_height_m + drop_m
        feasible.append((bottom_z, len(tried), Deposit(q, q[None, :], lower_m, spot, fill_z)))
        if drop_m <= limits.fill_step_m:
            break  # released as planned: later spots have no lower fill
    for _, _, deposit in sorted(feasible, key=lambda f: f[:2]):
        if deposit.lower_m <= 0.0:
            return deposit
        try:
            down = cartesian.offset(
                deposit.q_place_rad, np.array([0.0, 0.0, -deposit.lower_m]), in_bin, frame="world"
            )
        except PlanningFailed as exc:
            tried.append({"xy_m": np.round(deposit.spot_xy_m, 3).tolist(), "lowering": exc.message})
            continue
        return replace(deposit, q_lower_rad=down.q_rad)
    raise PlanningFailed(
        "deposition: no collision-free place pose and lowering above the bin",
        spots=len(spots),
        tried=tried,
    )


OPEN_FINGER_M = 0.04  # each finger joint fully open [m], as the release leaves them


def _deepest_release(
    robot: RobotModel,
    collision: RobotCollision,
    q_place: np.ndarray,
    place: tuple[float, np.ndarray, float],
    full_m: float,
    scenes: tuple[CollisionScene, ...],
    limits: DepositLimits,
) -> float:
    """How far [m] (up to `full_m`) the hand can go down from the place pose, `place` =
    (yaw [rad], spot xy [m], hand z [m]), with the release pose valid in every one of
    `scenes` (the hand with the fingers closed on the object, and then opened, fit between
    the walls and contents there); bisected to `fill_step_m` when the full depth does not fit."""
    yaw, spot, hand_z = place

    def fits(lower_m: float) -> bool:
        q = solve_ik_multi(robot, _hand_down(yaw, spot, hand_z - lower_m), [q_place])
        return q is not None and all(collision.is_valid(q, scene) for scene in scenes)

    if full_m <= 0.0 or fits(full_m):
        return full_m
    ok, bad = 0.0, full_m
    while bad - ok > limits.fill_step_m:
        mid = 0.5 * (ok + bad)
        ok, bad = (mid, bad) if fits(mid) else (ok, mid)
    return ok


def retreat_m(
    lower_m: float,
    attached_hand_m: np.ndarray,
    attached_radius_m: float,
    finger_tip_m: float,
    clearance_m: float,
) -> float:
    """How far [m] to raise the open hand after the release: back up the `lower_m` [m] it
    went down, and at least until the finger tips (`finger_tip_m` [m] along hand z) are
    `clearance_m` [m] above where the released object's top was in the hand."""
    top_in_hand_m = float(attached_hand_m[:, 2].min()) - attached_radius_m
    return max(lower_m, finger_tip_m - top_in_hand_m + clearance_m)
