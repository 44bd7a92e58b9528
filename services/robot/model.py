"""The Franka Panda as every service sees it: URDF, joint limits, hand geometry, camera mount.

Sim builds its MuJoCo model from this; grasp and motion build Pinocchio models from the
same URDF, so the simulated and the planned robot cannot disagree.
"""

from __future__ import annotations

import functools
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin


def _share_dir() -> Path:
    """The cmeel prefix where `example-robot-data` installs its robots."""
    purelib = Path(sysconfig.get_paths()["purelib"])
    share = purelib / "cmeel.prefix" / "share"
    if not (share / "example-robot-data").is_dir():
        raise FileNotFoundError(
            f"example-robot-data not found under {share}; install it with `make setup`"
        )
    return share


@dataclass(frozen=True)
class HandGeometry:
    """Panda hand dimensions in [m], in the `panda_hand` frame (z = approach axis)."""

    max_opening_m: float = 0.08  # both fingers at their 0.04 m limit
    finger_depth_m: float = 0.045  # length of the rubber pad region along the approach axis
    tcp_offset_m: float = 0.1034  # panda_hand -> panda_hand_tcp along z (URDF)
    pad_width_m: float = 0.0175  # finger pad extent along the hand x axis (URDF box)


@dataclass(frozen=True)
class RobotSpec:
    """Names and constants of one arm; the URDF supplies everything kinematic."""

    urdf_relpath: str
    collision_urdf_relpath: str
    arm_joints: tuple[str, ...]
    finger_joints: tuple[str, ...]
    hand_frame: str
    tcp_frame: str
    home_q: tuple[float, ...]  # [rad] arm joints
    hand: HandGeometry = field(default_factory=HandGeometry)


PANDA = RobotSpec(
    urdf_relpath="example-robot-data/robots/panda_description/urdf/panda.urdf",
    collision_urdf_relpath="example-robot-data/robots/panda_description/urdf/panda_collision.urdf",
    arm_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
    finger_joints=("panda_finger_joint1", "panda_finger_joint2"),
    hand_frame="panda_hand",
    tcp_frame="panda_hand_tcp",
    home_q=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
)


@dataclass(frozen=True)
class RobotModel:
    """Pinocchio models of the arm built from the shared URDF.

    Attributes:
        spec: names and constants.
        urdf_path: absolute path of the URDF with mesh collision geometry (sim uses it).
        model: full kinematic model, arm + two finger joints (nq = 9).
        collision: mesh/box collision geometry of `model`.
        capsules: capsule/sphere geometry from the collision URDF (motion uses it).
        package_dir: directory that resolves `package://` URIs.
    """

    spec: RobotSpec
    urdf_path: Path
    package_dir: Path
    model: pin.Model
    collision: pin.GeometryModel
    capsules: pin.GeometryModel

    @property
    def lower_rad(self) -> np.ndarray:
        """Lower limits of the 7 arm joints [rad]."""
        return self.model.lowerPositionLimit[:7].copy()

    @property
    def upper_rad(self) -> np.ndarray:
        """Upper limits of the 7 arm joints [rad]."""
        return self.model.upperPositionLimit[:7].copy()

    @property
    def velocity_limit_rad_s(self) -> np.ndarray:
        """Velocity limits of the 7 arm joints [rad/s]."""
        return self.model.velocityLimit[:7].copy()

    def full_q(self, arm_q: np.typing.ArrayLike, finger_m: float = 0.04) -> np.ndarray:
        """Arm joints [rad] plus both finger joints [m] as a Pinocchio configuration."""
        return np.concatenate([np.asarray(arm_q, float), [finger_m, finger_m]])

    def frame_id(self, name: str) -> int:
        """Pinocchio frame index, with a clear error when the name is wrong."""
        if not self.model.existFrame(name):
            raise KeyError(f"no frame {name!r} in {self.urdf_path.name}")
        return self.model.getFrameId(name)


@functools.cache
def load_robot(spec: RobotSpec = PANDA) -> RobotModel:
    """Load (once per process) the Pinocchio models of `spec` from example-robot-data."""
    share = _share_dir()
    urdf = share / spec.urdf_relpath
    model, collision, _visual = pin.buildModelsFromUrdf(
        str(urdf), package_dirs=[str(share)], geometry_types=[pin.COLLISION, pin.VISUAL]
    )
    capsules = pin.buildGeomFromUrdf(
        model, str(share / spec.collision_urdf_relpath), pin.COLLISION, package_dirs=[str(share)]
    )
    return RobotModel(spec, urdf, share, model, collision, capsules)
