"""Which Panda capsules are tested against each other for self-collision, and the test.

Self-collision pairs (checked at home and over 3000 random configurations): the distal
links (forearm, wrist, hand, fingers) against the proximal ones (base, shoulder, upper
arm), and the hand and fingers against the forearm. Adjacent links overlap by design and
are never compared; link3-link5 is left out because the coarse elbow capsules overlap at
strongly bent but physically valid elbows; link4 cannot reach link0-link2.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from services.robot.segments import segment_distances

_HAND = ("panda_hand", "panda_leftfinger", "panda_rightfinger")
_SELF_PAIRS = (
    (
        ("panda_link5", "panda_link6", "panda_link7", *_HAND),
        ("panda_link0", "panda_link1", "panda_link2"),
    ),
    (("panda_link6", "panda_link7", *_HAND), ("panda_link3",)),
    (_HAND, ("panda_link5",)),
)


class SelfPairs:
    """The checked capsule pairs of one arm and their surface gaps.

    Args:
        links: the link of each capsule, (K,).
        radius_m: capsule radii [m], (K,).
        length_m: capsule axis lengths [m], (K,).
    """

    def __init__(self, links: Sequence[str], radius_m: np.ndarray, length_m: np.ndarray) -> None:
        pairs = [
            (i, j)
            for distal, proximal in _SELF_PAIRS
            for i, li in enumerate(links)
            for j, lj in enumerate(links)
            if li in distal and lj in proximal
        ]
        self._i = np.array([p[0] for p in pairs])
        self._j = np.array([p[1] for p in pairs])
        self._gap_m = radius_m[self._i] + radius_m[self._j]
        # Bounding spheres around each capsule's centre: their gap bounds the capsules'.
        self._bound_m = self._gap_m + 0.5 * (length_m[self._i] + length_m[self._j])

    def gaps(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Surface gaps [m] of every pair for capsules a -> b (K, 3) of one configuration."""
        i, j = self._i, self._j
        return segment_distances(a[i], b[i], a[j], b[j]) - self._gap_m

    def clear(self, a: np.ndarray, b: np.ndarray, margin_m: float) -> np.ndarray:
        """(N,) whether every pair keeps `margin_m` [m] for capsules a -> b (N, K, 3);
        bounding spheres settle most pairs, the others are measured."""
        centre, i, j = 0.5 * (a + b), self._i, self._j
        bound = np.linalg.norm(centre[:, i] - centre[:, j], axis=2) - self._bound_m
        ok = np.ones(len(a), bool)
        rows, pairs = np.nonzero(bound < margin_m)
        if len(rows):
            pi, pj = i[pairs], j[pairs]
            gap = segment_distances(a[rows, pi], b[rows, pi], a[rows, pj], b[rows, pj])
            ok[rows[gap - self._gap_m[pairs] < margin_m]] = False
        return ok
