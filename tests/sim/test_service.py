"""The sim service handlers: observe, episode info, execute, reset and privileged state."""

from __future__ import annotations

import json

import numpy as np
import pytest

from protocol import codec
from protocol import messages as m
from protocol.errors import NotFound
from services.sim.scene import Scene
from services.sim.service import SimConfig, SimService


@pytest.fixture(scope="module")
def svc():
    service = SimService(SimConfig(scene="demo"))
    yield service
    service.close()


def test_observation_is_a_valid_frame_without_the_hidden_target(svc):
    """640x480 RGB-D + segmentation that round-trips the codec; the demo target is hidden."""
    obs = codec.decode(codec.encode(svc.observe(m.ObserveRequest())), m.Observation)
    assert obs.rgb.shape == (480, 640, 3) and obs.depth_m.shape == (480, 640)
    info = svc.episode_info(m.EpisodeInfoRequest())
    ids = set(np.unique(obs.segmentation)) - {0}
    assert info.target_id not in ids
    assert ids <= set(info.object_names)
    assert np.allclose(obs.arm_q_rad, info.observe_q_rad, atol=0.02)


def test_execute_moves_the_arm_and_reset_restores_it(svc):
    """A short joint move ends near its goal; reset brings the observe pose back."""
    info = svc.episode_info(m.EpisodeInfoRequest())
    q0 = info.observe_q_rad
    q1 = q0 + np.array([0.2, 0, 0, 0, 0, 0, 0])
    seg = m.TrajectorySegment(
        name="move",
        times_s=np.array([0.0, 1.0]),
        q_rad=np.vstack([q0, q1]),
        gripper_after="none",
        planning_s=0.0,
    )
    out = svc.execute(m.ExecuteRequest(segments=[seg], expected_object_id=0))
    assert out.reason == "" and np.allclose(out.final_q_rad, q1, atol=0.01)
    assert out.held_object_id == 0 and out.sim_time_s >= 1.0
    svc.reset(m.ResetRequest(scene="", seed=0))
    state = svc.state(m.SimStateRequest())
    assert state.in_bin_ids == [] and state.dropped_ids == []
    assert set(state.object_positions_m) == set(info.object_names)


def test_state_and_scene_document_give_the_true_poses(svc):
    """After a reset the privileged state holds the scene file's poses, and the scene
    document parses back to the loaded scene."""
    svc.reset(m.ResetRequest(scene="", seed=0))
    state = svc.state(m.SimStateRequest())
    doc = svc.scene_document(m.SceneDocumentRequest())
    scene = Scene.from_dict(json.loads(doc.scene_json))
    assert scene == svc.scene and state.scene == doc.scene == scene.name
    for obj in scene.objects:
        assert np.allclose(state.object_positions_m[obj.id], obj.pose.position_m, atol=0.01)
        q = np.asarray(state.object_quats_wxyz[obj.id])
        assert abs(abs(float(q @ np.asarray(obj.pose.quat_wxyz))) - 1.0) < 1e-3


def test_unknown_scene_names_the_known_ones(svc):
    """Resetting to a scene that does not exist raises NotFound listing the known scenes."""
    with pytest.raises(NotFound) as err:
        svc.reset(m.ResetRequest(scene="no_such_scene", seed=0))
    assert "demo" in err.value.evidence["known"]
