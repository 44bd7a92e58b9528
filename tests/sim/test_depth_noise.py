"""The Kinect-like depth model: Nguyen et al.'s sigma, dropout, shadows, seeding, off = exact."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from protocol import messages as m
from protocol.errors import ConfigError
from services.perception.pointcloud import CloudConfig, object_clouds
from services.sim.depth_noise import DepthNoiseConfig, apply_depth_noise, projector_shadow
from services.sim.service import SimConfig, SimService

H, W, F = 480, 640, 461.0  # the scene camera's size and focal length [px]
K = np.array([[F, 0.0, 0.5 * (W - 1)], [0.0, F, 0.5 * (H - 1)], [0.0, 0.0, 1.0]])
KINECT = DepthNoiseConfig(model="kinect")
QUIET = DepthNoiseConfig(model="kinect", random_dropout=0.0, lateral_base_px=0.0)


def _plane(z_m: float) -> np.ndarray:
    return np.full((H, W), z_m, np.float32)


def _interior(a: np.ndarray) -> np.ndarray:
    return a[2:-2, 2:-2]  # the image border has no normal, so no return


@pytest.mark.parametrize("z_m", [0.8, 1.0, 2.0])
def test_axial_noise_matches_nguyen_sigma_at_each_depth(z_m):
    """On a plane facing the camera the depth error's std is 0.0012 + 0.0019 (z - 0.4)^2 m
    (Nguyen et al. 2012) within 3 %, and its mean is 0 within 0.1 mm."""
    out = _interior(apply_depth_noise(_plane(z_m), K, np.random.default_rng(0), KINECT))
    err = out[out > 0] - z_m
    sigma = 0.0012 + 0.0019 * (z_m - 0.4) ** 2
    assert abs(err.std() / sigma - 1.0) < 0.03
    assert abs(err.mean()) < 1e-4


def test_random_dropout_fraction_is_the_configured_probability():
    """On a plane without edges the share of pixels without a return is `random_dropout`
    (0.2 % by default; 5 % when asked) within sampling error."""
    for p in (KINECT.random_dropout, 0.05):
        config = DepthNoiseConfig(model="kinect", random_dropout=p)
        out = _interior(apply_depth_noise(_plane(1.0), K, np.random.default_rng(1), config))
        fraction = float(np.mean(out == 0))
        assert abs(fraction - p) < 5 * np.sqrt(p * (1 - p) / out.size) + 1e-4


def test_projector_shadow_left_of_a_near_box_has_the_baseline_width():
    """A box 0.9 m away in front of a wall 1.2 m away leaves no return in a band left of it
    as wide as f b (1/0.9 - 1/1.2) = 9.6 px, and none right of it beyond the edge pixel."""
    depth = _plane(1.2)
    depth[200:280, 300:380] = 0.9
    out = apply_depth_noise(depth, K, np.random.default_rng(2), QUIET)
    row = out[240]
    left = int(np.sum(row[280:300] == 0))
    right = int(np.sum(row[380:400] == 0))
    assert 9 <= left <= 11 and right <= 1
    shadow = projector_shadow(depth, F, 0.075)
    assert int(shadow[240, 280:300].sum()) in (9, 10) and not shadow[240, 300:].any()


def test_out_of_range_and_grazing_surfaces_give_no_return():
    """Depths outside 0.5-5 m and a surface seen edge-on (> 80 deg) read 0."""
    depth = _plane(1.0)
    depth[:, :100] = 0.3
    depth[:, 540:] = 20.0
    # a ramp seen at 85 deg: per pixel row its depth grows by tan(85 deg) pixel pitches z / F
    rows = np.arange(40, dtype=np.float32)
    depth[300:340, 200:400] = ((1.0 + np.tan(np.radians(85.0)) / F) ** rows)[:, None]
    out = apply_depth_noise(depth, K, np.random.default_rng(3), QUIET)
    assert not out[:, :100].any() and not out[:, 540:].any()
    assert np.mean(out[302:338, 220:380] == 0) > 0.99
    assert np.mean(out[50:150, 200:400] == 0) < 0.01


def test_off_returns_the_rendered_depth_itself():
    """With the model "none" the depth is returned untouched (the same array)."""
    depth = _plane(1.0)
    assert apply_depth_noise(depth, K, np.random.default_rng(0), DepthNoiseConfig()) is depth


def test_unknown_model_is_refused_with_the_valid_ones():
    """A model name that does not exist is a ConfigError listing the valid names."""
    with pytest.raises(ConfigError, match="none, kinect"):
        DepthNoiseConfig(model="realsense")


@pytest.fixture(scope="module")
def services():
    clean = SimService(SimConfig(scene="demo"))
    noisy = SimService(SimConfig(scene="demo", depth_noise=KINECT))
    yield clean, noisy
    clean.close()
    noisy.close()


def test_service_noise_is_seeded_per_observation_and_keeps_segmentation(services):
    """With noise on, frames after a reset differ from each other, the same seed repeats
    them exactly, another seed does not, and the segmentation stays the ground truth; with
    noise off the depth is the renderer's, bit for bit."""
    clean, noisy = services
    clean.reset(m.ResetRequest(scene="", seed=5))
    rendered = clean.sim.render().depth_m
    assert np.array_equal(clean.observe(m.ObserveRequest()).depth_m, rendered)
    noisy.reset(m.ResetRequest(scene="", seed=5))
    first = noisy.observe(m.ObserveRequest())
    second = noisy.observe(m.ObserveRequest())
    assert not np.array_equal(first.depth_m, second.depth_m)
    noisy.reset(m.ResetRequest(scene="", seed=5))
    assert np.array_equal(noisy.observe(m.ObserveRequest()).depth_m, first.depth_m)
    noisy.reset(m.ResetRequest(scene="", seed=6))
    assert not np.array_equal(noisy.observe(m.ObserveRequest()).depth_m, first.depth_m)
    assert np.array_equal(first.segmentation, clean.observe(m.ObserveRequest()).segmentation)


def test_perception_sees_the_same_objects_in_a_noisy_frame(services):
    """Perception treats the dropouts (0) as no return: every object it sees in the exact
    frame it still sees, and 98 % of its points lie within 1 cm of the exact cloud (shadows
    and grazing dropout may hide whole faces, so centroids may move more)."""
    clean, noisy = services
    clean.reset(m.ResetRequest(scene="", seed=0))
    noisy.reset(m.ResetRequest(scene="", seed=0))
    frames = [s.observe(m.ObserveRequest()) for s in (clean, noisy)]
    config = CloudConfig()
    clouds = [
        {
            c.object_id: c
            for c in object_clouds(
                f.depth_m, f.segmentation, f.camera.K, f.camera.T_world_camera, config
            )
            if c.pixel_count >= config.min_pixels_visible
        }
        for f in frames
    ]
    assert set(clouds[1]) == set(clouds[0]) and clouds[0]
    for oid, exact in clouds[0].items():
        gap, _ = cKDTree(exact.points_world).query(clouds[1][oid].points_world)
        assert np.mean(gap < 0.01) > 0.98, oid
