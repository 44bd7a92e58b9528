"""Limits and clearances of pick plans (`pick.py`) and their deposition (`deposit.py`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from protocol.errors import ConfigError
from services.motion.cartesian import CartesianConfig
from services.motion.global_planner import GlobalPlannerConfig
from services.motion.timing import TimingConfig


@dataclass(frozen=True)
class PickConfig:
    """Everything a pick plan is allowed to spend and must keep clear.

    Attributes:
        approach_time_limit_s: OMPL budget of the approach query [s].
        deposit_time_limit_s: OMPL budget of the deposition query [s].
        move_time_limit_s: OMPL budget of a `plan_to` query [s].
        margin_m: clearance from scene points and bin in the global motions [m].
        table_margin_m: clearance above the table in the global motions [m].
        grasp_margin_m: clearance from non-target points in the grasp and lift lines [m].
        grasp_table_margin_m: clearance above the table of the fingers near the grasp [m].
        attached_radius_m: sphere radius around each attached-object point [m].
        attached_voxel_m: voxel size the attached cloud is thinned to [m].
        pregrasp_distance_m: pre-grasp offset back along hand z, used when none is given [m].
        lift_height_m: shortest extraction lift along world z [m].
        max_lift_height_m: longest extraction lift [m], when neighbours are taller.
        lift_clearance_m: target bottom over the tops of the neighbours beside it at the
            end of the lift, beyond `margin_m` and `attached_radius_m` [m].
        place_height_m: hand height above the bin floor at the place pose [m].
        place_clearance_m: attached object's bottom above the bin walls at the place [m].
        max_escape_m: how far [m] `plan_to` raises the hand first when its start is in
            collision (after a release among objects in the bin).
        carry_speed_factor: factor on the velocity and acceleration scales during extraction
            and deposition: a tall object held at its top swings about the closing axis.
        release_height_m: attached object's bottom above the bin floor, or the contents
            under it, at release [m].
        fill_margin_m: bin contents this far beside a deposit's footprint, beyond the
            carry clearance, count as under it [m].
        fill_step_m: release spots whose fills differ by less rank as equal [m].
        place_grid_n: release spots per bin axis.
        max_place_tries: place poses (spot and yaw) checked per deposition.
        retreat_clearance_m: finger tips above the released object's top after the
            retreat [m].
        bin_point_spacing_m: sampling of the bin surfaces as obstacle points [m].
        avoid_occluded: occluded voxels are obstacles of the approach and the deposition.
        hull_reach_m: own-region voxels this close to the object's points [m] join the
            convex hull it is carried as.
        hull_clear_m: occluded voxels this close to that hull [m] are not obstacles of the
            deposition.
        contact_m: neighbour points this close to the target [m] and not above its top
            count as side contact and are ignored during the lift (which separates them).
        planner: OMPL settings (its time limit is overridden per query).
        cartesian: straight-line tracking settings.
        timing: velocity/acceleration scaling of every segment.
    """

    approach_time_limit_s: float = 2.0  # a few s per pick overall (motion brief)
    deposit_time_limit_s: float = 2.0  # same budget as the approach
    move_time_limit_s: float = 2.0  # observe/home moves are usually in free space
    margin_m: float = 0.01  # 1 cm over the point cloud's noise and capsule padding
    table_margin_m: float = 0.01  # same as margin_m
    grasp_margin_m: float = 0.003  # fingers pass close to neighbours by design
    grasp_table_margin_m: float = 0.0  # finger capsules reach 1.5 cm past the TCP
    attached_radius_m: float = 0.005  # half the attached voxel size
    attached_voxel_m: float = 0.01  # ~1 cm sampling keeps a 2000-point object < 200
    pregrasp_distance_m: float = 0.10  # grasp approach length (motion brief)
    lift_height_m: float = 0.15  # extraction lift (motion brief)
    max_lift_height_m: float = 0.30  # a 20 cm box out from between 25 cm ones, within reach
    lift_clearance_m: float = 0.01  # one cloud voxel-and-a-half over the neighbours' tops
    place_height_m: float = 0.25  # hand over the bin floor (motion brief)
    place_clearance_m: float = 0.03  # object bottom over the bin walls
    release_height_m: float = 0.03  # object bottom over the bin floor (or contents) at release
    max_escape_m: float = 0.30  # how far a move may first raise a hand that starts in contact
    carry_speed_factor: float = 0.5  # velocity and acceleration scale while holding an object
    fill_margin_m: float = 0.01  # one cloud voxel-and-a-half around the footprint
    fill_step_m: float = 0.01  # cloud resolution: nearer spots win within it
    place_grid_n: int = 7  # ~5 cm apart in a 30 cm bin, about one object footprint
    max_place_tries: int = 24  # each try is an IK (~1 ms) and at most one lowering line
    retreat_clearance_m: float = 0.02  # fingers clear of a released object that settles
    bin_point_spacing_m: float = 0.01  # below 2 x the thinnest capsule radius (1.5 cm)
    contact_m: float = 0.01  # touching neighbours in clutter, at cloud resolution
    # Paper (motion planning): approach and deposition avoid the occlusion volume too.
    avoid_occluded: bool = True
    # The grasped object's own region joins its hull only this close to its seen points: the
    # paper gives no bound; 5 cm is about half the depth of the scenes' objects (torc's choice).
    hull_reach_m: float = 0.05
    # Occluded voxels this close to the rebuilt object are cleared for the deposition (paper:
    # "collision volume neighboring the reconstructed object is removed"); two voxels.
    hull_clear_m: float = 0.02
    planner: GlobalPlannerConfig = field(default_factory=GlobalPlannerConfig)
    cartesian: CartesianConfig = field(default_factory=CartesianConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)

    def __post_init__(self) -> None:
        for name in (
            "approach_time_limit_s",
            "deposit_time_limit_s",
            "move_time_limit_s",
            "attached_voxel_m",
            "lift_height_m",
            "max_lift_height_m",
            "place_height_m",
            "bin_point_spacing_m",
            "pregrasp_distance_m",
            "max_escape_m",
        ):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"{name} must be > 0", field=name, value=getattr(self, name))
        if not 0.0 < self.carry_speed_factor <= 1.0:
            raise ConfigError("carry_speed_factor must be in (0, 1]", value=self.carry_speed_factor)
        if self.max_lift_height_m < self.lift_height_m:
            raise ConfigError(
                "max_lift_height_m must be >= lift_height_m",
                lift_height_m=self.lift_height_m,
                max_lift_height_m=self.max_lift_height_m,
            )
        for name in (
            "lift_clearance_m",
            "retreat_clearance_m",
            "fill_margin_m",
            "hull_reach_m",
            "hull_clear_m",
        ):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"{name} must be >= 0", field=name, value=getattr(self, name))
        if self.fill_step_m <= 0.0 or self.place_grid_n < 2 or self.max_place_tries < 1:
            raise ConfigError(
                "need fill_step_m > 0, place_grid_n >= 2 and max_place_tries >= 1",
                fill_step_m=self.fill_step_m,
                place_grid_n=self.place_grid_n,
                max_place_tries=self.max_place_tries,
            )
