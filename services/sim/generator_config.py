"""Configuration of the procedural cluttered-scene generator (`services.sim.generator`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from protocol.errors import ConfigError
from services.common.visibility import HIDDEN_MAX_FRACTION
from services.sim.scene import BinSpec, TableSpec

# The deposit bin of data/scenes/demo.json (deeper and larger than `BinSpec`'s defaults).
DEMO_BIN = BinSpec(
    center_m=(0.35, -0.64), inner_size_m=(0.32, 0.30), wall_height_m=0.20, floor_z_m=-0.12
)


@dataclass(frozen=True)
class GeneratorConfig:
    """How cluttered scenes are drawn, placed, settled and given a hidden target.

    Validated on construction; a bad field raises `ConfigError` naming it.
    """

    # --- objects ---
    min_objects: int = 8  # objects per scene, lower bound (task brief: 8-20)
    max_objects: int = 20  # objects per scene, upper bound
    mass_range_kg: tuple[float, float] = (0.05, 0.4)  # uniform object mass [kg]
    friction_range: tuple[float, float] = (0.5, 1.0)  # uniform sliding friction [-]
    stacks_range: tuple[int, int] = (1, 2)  # small objects resting on a wide low box
    # --- placement (world frame, table top at z = 0) ---
    # Reachable by the Panda and visible to the scene camera (which misses x < 0.35).
    region_x_m: tuple[float, float] = (0.38, 0.72)  # footprints stay inside [m]
    region_half_y_m: float = 0.25  # footprints stay inside |y| <= this [m]
    gap_range_m: tuple[float, float] = (0.005, 0.03)  # clearance to the nearest neighbour [m]
    new_cluster_probability: float = 0.15  # an object starts a new cluster instead of joining
    placement_tries: int = 40  # random anchor/direction tries per object before dropping it
    # --- physics settle ---
    drop_height_m: float = 0.003  # objects start this far above their rest pose [m]
    settle_s: float = 1.5  # simulated settling time [s]
    settle_rounds: int = 3  # settle, drop the objects that failed, settle again
    max_tilt_deg: float = 10.0  # settled up axis vs world z, above this is rejected [deg]
    max_drift_m: float = 0.03  # settled xy displacement from the placed pose, above: rejected
    max_penetration_m: float = 0.003  # object-object contact depth, above: rejected [m]
    max_speed_m_s: float = 0.02  # an object still moving faster after settling is rejected
    # --- target ---
    # Target's visible pixels / its pixels rendered alone (`services.common.visibility`).
    max_visible_fraction: float = HIDDEN_MAX_FRACTION
    min_alone_pixels: int = 40  # an object must cover this many pixels alone to be a target
    render_size_px: tuple[int, int] = (320, 240)  # width, height of visibility renders
    # --- retries and the static world ---
    max_attempts: int = 8  # fresh layouts tried before giving up
    table: TableSpec = field(default_factory=TableSpec)
    bin: BinSpec = DEMO_BIN

    def __post_init__(self) -> None:
        def bad(name: str, message: str) -> ConfigError:
            return ConfigError(f"GeneratorConfig.{name}: {message}", field=name)

        if not 1 <= self.min_objects <= self.max_objects:
            got = (self.min_objects, self.max_objects)
            raise bad("min_objects", f"need 1 <= min_objects <= max_objects, got {got}")
        for name in ("mass_range_kg", "friction_range", "gap_range_m", "region_x_m"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise bad(name, f"need 0 < low <= high, got {(lo, hi)}")
        lo, hi = self.stacks_range
        if not 0 <= lo <= hi:
            raise bad("stacks_range", f"need 0 <= low <= high, got {(lo, hi)}")
        if 2 + 2 * hi > self.min_objects:
            raise bad("stacks_range", f"2 + 2 * {hi} objects exceed min_objects")
        if not 0.0 < self.max_visible_fraction < 1.0:
            raise bad("max_visible_fraction", f"must be in (0, 1), got {self.max_visible_fraction}")
        positive = ("region_half_y_m", "settle_s", "max_tilt_deg", "max_drift_m")
        for name in (*positive, "max_penetration_m", "max_speed_m_s"):
            if getattr(self, name) <= 0:
                raise bad(name, f"must be > 0, got {getattr(self, name)}")
        for name in ("placement_tries", "settle_rounds", "max_attempts"):
            if getattr(self, name) < 1:
                raise bad(name, f"must be >= 1, got {getattr(self, name)}")
