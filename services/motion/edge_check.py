"""OMPL edge checks as one batch of configurations instead of one Python call per state.

OMPL's default `DiscreteMotionValidator` checks an edge s1 -> s2 state by state: s2, then
the interpolated states j / n (j = 1 .. n - 1, n = `validSegmentCount`) in bisection order,
each a call back into Python. `BatchMotionValidator` builds the same states with the same
arithmetic (`s1 + (s2 - s1) * t`, as `RealVectorStateSpace::interpolate`) and checks them
with `RobotCollision.all_valid`, so every edge gets the answer the default validator gives.
"""

from __future__ import annotations

import numpy as np
import ompl.base as ob

from services.robot.collision import CollisionScene, RobotCollision


def state_array(state: ob.State, dim: int) -> np.ndarray:
    """The values of an OMPL real-vector state as a (dim,) array."""
    return np.fromiter((state[i] for i in range(dim)), float, dim)


class BatchMotionValidator(ob.MotionValidator):
    """Checks OMPL edges in a `CollisionScene` as batches of joint configurations.

    Args:
        info: the query's space information (its space sets the check resolution).
        collision: the capsule model.
        scene: what every state must clear.

    Attributes:
        state_checks: edge states handed to the collision check so far.
    """

    def __init__(
        self, info: ob.SpaceInformation, collision: RobotCollision, scene: CollisionScene
    ) -> None:
        super().__init__(info)
        self._space = info.getStateSpace()
        self._dim = self._space.getDimension()
        self._collision = collision
        self._scene = scene
        self.state_checks = 0

    def checkMotion(self, s1: ob.State, s2: ob.State) -> bool:
        """Whether every state of the edge s1 -> s2 (s1 excluded, as in OMPL) is valid."""
        start, end = state_array(s1, self._dim), state_array(s2, self._dim)
        n = self._space.validSegmentCount(s1, s2)
        t = np.arange(1, n, dtype=float) / float(n)
        states = np.vstack([start + (end - start) * t[:, None], end[None, :]])
        self.state_checks += len(states)
        return self._collision.all_valid(states, self._scene)
