"""The Panda hand as axis-aligned boxes in the `panda_hand` frame, measured from the URDF.

At a given finger opening, every collision geometry of the hand link and of both fingers in
`robot.collision` (the hand mesh, the finger boxes) becomes its bounding box in the hand
frame. The palm box is made symmetric in x and y so a grasp and its 180 deg flip about the
approach axis collide alike. Three regions are derived:

- body: palm + finger boxes, inflated by a margin and swept back along -z by the pre-grasp
  distance, so the straight approach from the pre-grasp is covered too;
- pads: the closing region between the two innermost finger boxes (the pads);
- gap: the free space between the fingers from the palm to the finger tips.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from protocol.errors import ConfigError
from services.grasp.candidates import HandEnvelope
from services.robot.model import RobotModel

_CUBE_SIGNS = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T  # (8, 3)


def _inside(points_t: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n,) mask of points given as rows x, y, z (3, n) inside the box [lo, hi]."""
    mask = points_t[0] >= lo[0]
    for k in range(3):
        if k:
            mask &= points_t[k] >= lo[k]
        mask &= points_t[k] <= hi[k]
    return mask


@dataclass(frozen=True)
class HandModel:
    """Hand boxes in the `panda_hand` frame at one finger opening, all in [m].

    Attributes:
        body_lo_m: (B, 3) lower corners of the palm (row 0) and finger boxes, as measured.
        body_hi_m: (B, 3) upper corners.
        pads_lo_m: (3,) lower corner of the closing region between the pads.
        pads_hi_m: (3,) upper corner.
        gap_lo_m: (3,) lower corner of the space between the fingers, palm to tip.
        gap_hi_m: (3,) upper corner.
        opening_m: distance between the pads.
        margin_m: inflation of the body boxes for point tests.
        sweep_m: how far the body boxes are swept back along -z.
    """

    body_lo_m: np.ndarray
    body_hi_m: np.ndarray
    pads_lo_m: np.ndarray
    pads_hi_m: np.ndarray
    gap_lo_m: np.ndarray
    gap_hi_m: np.ndarray
    opening_m: float
    margin_m: float = 0.0
    sweep_m: float = 0.0

    @classmethod
    def from_robot(
        cls, robot: RobotModel, opening_m: float, margin_m: float = 0.0, sweep_m: float = 0.0
    ) -> HandModel:
        """Measure the boxes from `robot.collision` with each finger at `opening_m / 2`.

        Args:
            robot: the shared robot model.
            opening_m: finger opening, 0 to 0.08 [m].
            margin_m: inflation of the body boxes for point tests [m].
            sweep_m: sweep of the body boxes back along the approach [m].
        """
        model = robot.model
        data = model.createData()
        pin.framesForwardKinematics(model, data, robot.full_q(robot.spec.home_q, 0.5 * opening_m))
        hand_fid = robot.frame_id(robot.spec.hand_frame)
        T_hand_world = data.oMf[hand_fid].inverse()
        finger_joints = {model.getJointId(n) for n in robot.spec.finger_joints}
        palm: list[tuple[np.ndarray, np.ndarray]] = []
        fingers: list[tuple[np.ndarray, np.ndarray]] = []
        for g in robot.collision.geometryObjects:
            if g.parentFrame != hand_fid and g.parentJoint not in finger_joints:
                continue
            M = T_hand_world * data.oMi[g.parentJoint] * g.placement
            if isinstance(g.geometry, coal.Box):
                local = _CUBE_SIGNS * np.asarray(g.geometry.halfSide)
            else:
                local = np.asarray(g.geometry.vertices()) * np.asarray(g.meshScale)
            pts = local @ M.rotation.T + M.translation
            (fingers if g.parentJoint in finger_joints else palm).append(
                (pts.min(axis=0), pts.max(axis=0))
            )
        left = [b for b in fingers if b[0][1] > 0.0]
        if not palm or not left:
            raise ConfigError(
                "collision model lacks hand or finger geometry", urdf=robot.urdf_path.name
            )
        p_lo = np.min([b[0] for b in palm], axis=0)
        p_hi = np.max([b[1] for b in palm], axis=0)
        half = np.maximum(np.abs(p_lo[:2]), np.abs(p_hi[:2]))
        palm_box = (np.array([-half[0], -half[1], p_lo[2]]), np.array([half[0], half[1], p_hi[2]]))
        boxes = [palm_box, *fingers]
        pad = min(left, key=lambda b: b[0][1])  # the finger box whose inner face is innermost
        inner_y = float(pad[0][1])
        f_lo = np.min([b[0] for b in fingers], axis=0)
        f_hi = np.max([b[1] for b in fingers], axis=0)
        return cls(
            body_lo_m=np.array([b[0] for b in boxes]),
            body_hi_m=np.array([b[1] for b in boxes]),
            pads_lo_m=np.array([pad[0][0], -inner_y, pad[0][2]]),
            pads_hi_m=np.array([pad[1][0], inner_y, pad[1][2]]),
            gap_lo_m=np.array([f_lo[0], -inner_y, palm_box[1][2]]),
            gap_hi_m=np.array([f_hi[0], inner_y, f_hi[2]]),
            opening_m=2.0 * inner_y,
            margin_m=margin_m,
            sweep_m=sweep_m,
        )

    def envelope(self) -> HandEnvelope:
        """Pad placement and swept box corners, as candidate generation needs them."""
        return HandEnvelope(
            pad_z_min_m=float(self.pads_lo_m[2]),
            pad_z_max_m=float(self.pads_hi_m[2]),
            palm_z_m=float(self.gap_lo_m[2]),
            corners_m=self.swept_corners(),
        )

    def swept_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(B, 3) lower and upper corners of the body boxes swept back by `sweep_m`, no margin."""
        lo = self.body_lo_m - np.array([0.0, 0.0, self.sweep_m])
        return lo, self.body_hi_m.copy()

    def swept_corners(self) -> np.ndarray:
        """(8 B, 3) corners of the swept body boxes: the lowest hand point is one of them."""
        lo, hi = self.swept_boxes()
        centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        return (centre[:, None, :] + _CUBE_SIGNS[None] * half[:, None, :]).reshape(-1, 3)

    def bounding_ball(self) -> tuple[np.ndarray, float]:
        """Centre (3,) and radius of a ball around the inflated swept body [m]."""
        lo, hi = self.swept_boxes()
        lo, hi = lo.min(axis=0) - self.margin_m, hi.max(axis=0) + self.margin_m
        return 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))

    def classify(self, local_t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where points given in the hand frame lie.

        Args:
            local_t: (3, n) points in the `panda_hand` frame, one row per axis [m].

        Returns:
            Masks (n,) `in_pads` (closing region), `in_gap` (between the fingers) and
            `in_body` (inside the inflated swept palm or fingers, outside the gap: finger
            margins reaching into the gap are where the pads touch the object).
        """
        lo, hi = self.swept_boxes()
        lo, hi = lo - self.margin_m, hi + self.margin_m
        n = local_t.shape[1]
        in_pads, in_gap, in_body = (np.zeros(n, bool) for _ in range(3))
        # Most points miss the thin hand entirely: test the union box first.
        near = np.nonzero(_inside(local_t, np.minimum(lo.min(0), self.gap_lo_m), hi.max(0)))[0]
        sub = local_t[:, near]
        in_pads[near] = _inside(sub, self.pads_lo_m, self.pads_hi_m)
        gap = _inside(sub, self.gap_lo_m, self.gap_hi_m)
        in_gap[near] = gap
        body = _inside(sub, lo[0], hi[0])
        for k in range(1, len(lo)):
            body |= _inside(sub, lo[k], hi[k]) & ~gap
        in_body[near] = body
        return in_pads, in_gap, in_body
