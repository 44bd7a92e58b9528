"""Small scenes whose relations are known by construction (shared by several test packages).

The scene camera stands at x = -0.25 m looking along +x and down, so a larger x is farther
from it ("behind"). Boxes are (size x, y, z) [m] at (x, y) on the table, or on another box.
"""

from __future__ import annotations

from services.sim.scene import BinSpec, ObjectSpec, Pose, Scene, TableSpec, TargetSpec
from services.sim.shapes import BoxShape

Box = tuple[int, tuple[float, float, float], tuple[float, float, float]]  # id, size, position


def box_scene(name: str, target_id: int, *boxes: Box) -> Scene:
    """A scene of boxes (id, size (x, y, z) [m], bottom-centre position [m])."""
    objects = tuple(
        ObjectSpec(
            oid,
            f"box_{oid}",
            BoxShape(size),
            Pose(position),
            0.2,
            0.8,
            (0.2 + 0.1 * (oid % 7), 0.3, 0.9 - 0.1 * (oid % 7), 1.0),
        )
        for oid, size, position in boxes
    )
    return Scene(name, 0, "", TableSpec(), BinSpec(), TargetSpec(target_id, "a box"), objects)


def behind_pair() -> Scene:
    """Box 2 (tall) stands right behind box 1 (short), its top seen above 1: 2 behind 1."""
    return box_scene(
        "behind_pair",
        2,
        (1, (0.06, 0.12, 0.12), (0.50, 0.0, 0.0)),
        (2, (0.06, 0.10, 0.24), (0.58, 0.0, 0.0)),
    )


def stacked_pair() -> Scene:
    """Box 2 lies on the wide, flat box 1: 1 below 2."""
    return box_scene(
        "stacked_pair",
        2,
        (1, (0.16, 0.16, 0.06), (0.55, 0.0, 0.0)),
        (2, (0.06, 0.06, 0.06), (0.57, 0.0, 0.06)),
    )


def hidden_behind_two() -> Scene:
    """Target 3 (small) hidden behind the big box 1; box 2 (small) hides little of the table."""
    return box_scene(
        "hidden_behind_two",
        3,
        (1, (0.06, 0.20, 0.24), (0.50, 0.0, 0.0)),
        (2, (0.05, 0.05, 0.06), (0.50, 0.25, 0.0)),
        (3, (0.04, 0.04, 0.05), (0.58, 0.0, 0.0)),
    )


def boxed_in() -> Scene:
    """Target 1 stands in a pocket of four boxes with 1 cm gaps, its top seen over the lower
    front box: no finger fits beside it, so it has no valid grasp."""
    return box_scene(
        "boxed_in",
        1,
        (1, (0.05, 0.05, 0.08), (0.60, 0.0, 0.0)),
        (2, (0.05, 0.17, 0.10), (0.545, 0.0, 0.0)),  # in front (towards the camera)
        (3, (0.05, 0.17, 0.16), (0.655, 0.0, 0.0)),  # behind
        (4, (0.05, 0.05, 0.16), (0.60, 0.06, 0.0)),  # left
        (5, (0.05, 0.05, 0.16), (0.60, -0.06, 0.0)),  # right
    )
