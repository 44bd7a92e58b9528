"""Antipodal candidate generation on synthetic box point clouds."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import ConfigError, InvalidRequest
from services.grasp.candidates import CandidateConfig, generate_candidates
from services.grasp.hand import HandModel

CONFIG = CandidateConfig()


@pytest.fixture(scope="module")
def envelope(robot):
    """Hand envelope of the fully open Panda hand, swept 0.10 m back."""
    return HandModel.from_robot(robot, 0.08, 0.004, 0.10).envelope()


def _generate(points, normals, envelope, seed=0, config=CONFIG):
    rng = np.random.default_rng(seed)
    return generate_candidates(points, normals, table_z=0.0, hand=envelope, rng=rng, config=config)


def test_box_candidates_are_antipodal_hand_poses(make_box_cloud, envelope) -> None:
    """Every candidate is a proper rotation whose y axis joins two contacts `width_m` apart."""
    points, normals = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))
    candidates = _generate(points, normals, envelope)
    assert len(candidates) == CONFIG.max_candidates
    for c in candidates:
        R = c.T_world_hand[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        joint = c.contacts_world[1] - c.contacts_world[0]
        assert np.linalg.norm(joint) == pytest.approx(c.width_m)
        assert abs(R[:, 1] @ joint) / c.width_m > 0.999  # closing axis along the contact line
        assert CONFIG.min_width_m <= c.width_m <= CONFIG.max_width_m
        assert R[2, 2] <= CONFIG.max_approach_up  # never from below
        # The contact midpoint lies inside the pads along the hand z axis.
        depth_m = (c.contacts_world.mean(axis=0) - c.T_world_hand[:3, 3]) @ R[:, 2]
        assert envelope.pad_z_min_m <= depth_m <= envelope.pad_z_max_m
        offset = c.contacts_world.mean(axis=0) - c.T_world_hand[:3, 3]
        assert np.linalg.norm(offset - depth_m * R[:, 2]) < 1e-9  # midpoint on the hand z axis


def test_box_widths_match_box_faces(make_box_cloud, envelope) -> None:
    """On a 5 x 5 x 10 cm box, contact pairs span the 5 cm faces (both horizontal axes)."""
    points, normals = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))
    candidates = _generate(points, normals, envelope)
    widths = np.array([c.width_m for c in candidates])
    np.testing.assert_allclose(widths, 0.05, atol=2e-3)
    axes = np.abs(np.array([c.T_world_hand[:3, 1] for c in candidates]))
    assert np.all(axes.max(axis=1) > np.cos(np.deg2rad(CONFIG.friction_cone_deg)))
    assert np.any(axes[:, 0] > 0.99) and np.any(axes[:, 1] > 0.99)


def test_best_candidates_come_from_above(make_box_cloud, envelope) -> None:
    """The first candidate approaches top-down; all scores lie in [0, 1]."""
    points, normals = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))
    candidates = _generate(points, normals, envelope)
    assert candidates[0].T_world_hand[2, 2] < -0.9
    scores = [c.score for c in candidates]
    assert all(0.0 <= s <= 1.0 for s in scores)


def test_same_seed_same_candidates(make_box_cloud, envelope) -> None:
    """Generation is deterministic given the Generator seed and varies with it."""
    points, normals = make_box_cloud((0.04, 0.06, 0.08), (0.6, 0.1, 0.04))
    a = _generate(points, normals, envelope, seed=5)
    b = _generate(points, normals, envelope, seed=5)
    c = _generate(points, normals, envelope, seed=6)
    assert all(np.array_equal(x.T_world_hand, y.T_world_hand) for x, y in zip(a, b, strict=True))
    assert not all(
        np.array_equal(x.T_world_hand, y.T_world_hand) for x, y in zip(a, c, strict=False)
    )


def test_box_wider_than_the_opening_has_no_candidates(make_box_cloud, envelope) -> None:
    """A 12 cm cube has no pair narrower than the 7 cm maximum width."""
    points, normals = make_box_cloud((0.12, 0.12, 0.12), (0.5, 0.0, 0.06))
    assert _generate(points, normals, envelope) == []


def test_flipped_normals_give_the_same_pairs(make_box_cloud, envelope) -> None:
    """Normals of either sign (camera-facing or outward) are accepted alike."""
    points, normals = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))
    a = _generate(points, normals, envelope)
    b = _generate(points, -normals, envelope)
    np.testing.assert_allclose([c.width_m for c in a], [c.width_m for c in b])


def test_bad_inputs_raise_invalid_request(envelope) -> None:
    """Mismatched shapes raise InvalidRequest; impossible configs raise ConfigError."""
    with pytest.raises(InvalidRequest):
        _generate(np.zeros((10, 3)), np.zeros((9, 3)), envelope)
    with pytest.raises(ConfigError):
        CandidateConfig(friction_cone_deg=95.0)
    with pytest.raises(ConfigError):
        CandidateConfig(min_width_m=0.08, max_width_m=0.07)


def test_two_point_cloud_gives_its_pair_without_crashing(envelope) -> None:
    """Two points (fewer than three principal axes) give only their own antipodal pair."""
    points = np.array([[0.5, 0.0, 0.02], [0.5, 0.03, 0.02]])
    normals = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    candidates = _generate(points, normals, envelope)
    assert candidates
    assert all(c.width_m == pytest.approx(0.03) for c in candidates)
