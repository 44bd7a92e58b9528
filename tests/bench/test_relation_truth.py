"""Ground-truth relations for scoring (services/bench/relation_truth.py)."""

from __future__ import annotations

import pytest

from services.bench.relation_truth import precision_recall, true_relations
from services.robot.model import load_robot
from tests.known_scenes import behind_pair, stacked_pair


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def test_a_box_behind_a_box_is_behind_and_not_below(robot) -> None:
    """The short box right behind the tall one is behind it; nothing rests on anything."""
    truth = true_relations(behind_pair(), robot)
    assert truth.behind == {(2, 1)} and truth.below == frozenset()


def test_a_box_on_a_box_is_below_only(robot) -> None:
    """The box under another is below it, and that pair is not also scored as behind."""
    truth = true_relations(stacked_pair(), robot)
    assert truth.below == {(1, 2)}
    assert (1, 2) not in truth.behind


def test_precision_recall_counts() -> None:
    """True positives, predicted and true counts of one relation."""
    assert precision_recall({(1, 2), (3, 4)}, frozenset({(1, 2), (5, 6), (7, 8)})) == (1, 2, 3)
