"""Forward kinematics of many configurations at once, in numpy.

Pinocchio computes one configuration per call, and reading its joint placements back into
numpy costs more than the kinematics itself; a collision check of a straight joint-space
line needs hundreds. Here the joint placements of N configurations are composed as stacked
(N, 3, 3) rotations and (N, 3) translations along the model's kinematic tree, from the
same Pinocchio model, with each joint's motion taken from its motion subspace: a rotation
about (revolute) or a translation along (prismatic) one fixed axis.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

_PINOCCHIO_MAX = 2  # up to this many configurations, Pinocchio's FK is the faster one


class ChainFK:
    """World placements of every joint of `model`, for many configurations at once.

    Args:
        model: a Pinocchio model whose joints (the universe aside) each have one degree of
            freedom, revolute or prismatic about a fixed axis.

    Raises:
        ValueError: a joint has more than one degree of freedom or a screw motion.
    """

    def __init__(self, model: pin.Model) -> None:
        self.njoints = model.njoints
        self._model, self._data = model, model.createData()
        self._parent = list(model.parents)
        self._idx_q = np.array(model.idx_qs[1:])
        q0 = pin.neutral(model)
        revolute, basis = [], []
        for i in range(1, model.njoints):
            joint = model.joints[i]
            if joint.nq != 1 or joint.nv != 1:
                raise ValueError(f"joint {model.names[i]} has {joint.nq} coordinates, not 1")
            data = joint.createData()
            joint.calc(data, q0)
            motion = np.asarray(data.S).reshape(6)  # linear (3), angular (3)
            linear, angular = motion[:3], motion[3:]
            if np.any(angular) and np.any(linear):
                raise ValueError(f"joint {model.names[i]} is neither revolute nor prismatic")
            placement = model.jointPlacements[i].homogeneous
            terms = np.zeros((3, 4, 4))
            if np.any(angular):  # R(q) = cos q (I - u u^T) + sin q [u]x + u u^T
                u = angular
                terms[0, :3, :3] = np.eye(3) - np.outer(u, u)
                terms[1, :3, :3] = np.cross(np.eye(3), u)  # [u]x
                terms[2, :3, :3] = np.outer(u, u)
            else:  # a translation by q along u
                terms[0, :3, 3] = linear
                terms[2, :3, :3] = np.eye(3)
            terms[2, 3, 3] = 1.0
            revolute.append(bool(np.any(angular)))
            basis.append(placement @ terms)  # parent-joint frame: placement * motion(q)
        self._revolute = np.array(revolute)
        self._basis = np.array(basis).reshape(len(basis), 3, 16)

    def placements(self, q: np.ndarray) -> np.ndarray:
        """World placements of every joint as homogeneous transforms (N, J, 4, 4) [m].

        A few configurations go through Pinocchio one by one (faster than the numpy setup
        below that count); many are composed in numpy. Both agree to rounding (~1e-16 m).

        Args:
            q: full configurations (N, nq): joint angles [rad] and prismatic offsets [m].
        """
        q = np.asarray(q, float)
        if len(q) <= _PINOCCHIO_MAX:
            out = np.empty((len(q), self.njoints, 4, 4))
            for k, qk in enumerate(q):
                pin.forwardKinematics(self._model, self._data, qk)
                out[k] = [m.homogeneous for m in self._data.oMi]
            return out
        qj = q[:, self._idx_q]
        first = np.where(self._revolute, np.cos(qj), qj)
        coef = np.stack([first, np.sin(qj), np.ones_like(qj)], axis=-1)  # (N, J-1, 3)
        local = np.einsum("njk,jkm->njm", coef, self._basis).reshape(len(qj), -1, 4, 4)
        world = [np.broadcast_to(np.eye(4), (len(qj), 4, 4))]
        for i in range(1, self.njoints):
            world.append(world[self._parent[i]] @ local[:, i - 1])
        return np.stack(world, axis=1)
