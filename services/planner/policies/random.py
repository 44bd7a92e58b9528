"""RANDOM: uniform over the objects that have a valid grasp.

Run as ``python -m services.planner.policies.random``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from protocol import messages as m
from services.common.runtime import service_main
from services.planner.policies.base import PolicyService


class RandomPolicy(PolicyService):
    """Uniform choice, reproducible from the request's seed and step."""

    policy = "random"

    def choose(self, request: m.SelectRequest) -> tuple[int, str]:
        rng = np.random.default_rng([request.seed, request.step])
        ids = sorted(c.object_id for c in request.candidates)
        choice = int(ids[rng.integers(len(ids))])
        return choice, f"uniform over {len(ids)} graspable objects"


def build(args: argparse.Namespace) -> RandomPolicy:
    return RandomPolicy(args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc RANDOM selection policy", build))
