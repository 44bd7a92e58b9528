"""DG-SELECT's geometry on scenes whose answer is known by construction.

Each scene is rendered by the simulator's handler, perceived and grasp-planned by the real
handlers (no bus), and the relations, graph and choice are checked against the construction.
"""

from __future__ import annotations

import pytest

from protocol import messages as m
from services.grasp.service import GraspService
from services.perception.service import PerceptionService
from services.planner.episode import EpisodeState
from services.planner.graph.dependency import build_graph
from services.planner.graph.paths import normalized_successors
from services.planner.graph.relations import blocked_by_relations, surface_relations
from services.planner.policies.dg_select import decide
from services.planner.select_request import candidates_of, select_request
from services.sim.scene import Scene, save_scene
from services.sim.service import SimConfig, SimService
from tests.known_scenes import behind_pair, boxed_in, hidden_behind_two, stacked_pair


@pytest.fixture(scope="module")
def services(tmp_path_factory):
    """Perception and grasp handlers shared by the module's scenes."""
    return PerceptionService(), GraspService(), tmp_path_factory.mktemp("scenes")


def _step(services, scene: Scene) -> tuple[m.SceneState, m.SelectRequest]:
    """Step 0 of an episode on `scene`: its scene state and its select request."""
    perception, grasp, folder = services
    path = folder / f"{scene.name}.json"
    save_scene(scene, path)
    sim = SimService(SimConfig(scene=str(path)))
    info = sim.episode_info(m.EpisodeInfoRequest())
    obs = sim.observe(m.ObserveRequest())
    state = perception.perceive(
        m.PerceiveRequest(observation=obs, target_id=info.target_id, episode_id=scene.name)
    )
    plan = grasp.plan(m.GraspRequest(scene=state, table_z_m=info.table_z_m, seed=0))
    request = m.EpisodeRequest(scene=scene.name, policy="dg_select", seed=0, max_picks=5,
                               episode_id=scene.name)  # fmt: skip
    st = EpisodeState(request=request, info=info)
    return state, select_request(st, state, plan, candidates_of(info, state, plan, set()))


def test_a_box_behind_a_box_gives_one_behind_edge(services) -> None:
    """The tall box seen above the short one in front is behind it, and nothing is below."""
    state, _ = _step(services, behind_pair())
    found = [(r.kind, r.v1, r.v2) for r in surface_relations(state.boundaries)]
    assert found == [("behind", 2, 1)]
    front_region = state.occlusion.region_m3[1]
    assert front_region > 0.0


def test_a_box_on_a_box_is_below_not_behind(services) -> None:
    """The flat box under the small one is below it; the pair is not also a behind edge."""
    state, _ = _step(services, stacked_pair())
    found = [(r.kind, r.v1, r.v2) for r in surface_relations(state.boundaries)]
    assert found == [("below", 1, 2)]


def test_a_boxed_in_target_is_blocked_by_its_neighbours(services) -> None:
    """The seen but boxed-in target has no valid grasp; its blocked-by relations name only
    its neighbours, and as graph edges their normalised weights sum to 1."""
    state, request = _step(services, boxed_in())
    assert state.target_visible
    assert 1 not in {c.object_id for c in request.candidates}
    blocked = blocked_by_relations(request.blocked_by, {c.object_id for c in request.candidates})
    blockers = {r.v2 for r in blocked if r.v1 == 1}
    assert blockers and blockers <= {2, 3, 4, 5}
    graph = build_graph(blocked, set(request.visible_ids), 1, True, {})
    weights = dict(normalized_successors(graph)[1])
    assert set(weights) == blockers and sum(weights.values()) == pytest.approx(1.0)
    assert decide(request).object_id in {2, 3, 4, 5}


def test_a_hidden_target_goes_to_the_larger_occluder_first(services) -> None:
    """Of two occluders, the one whose occlusion region is far larger is removed first."""
    state, request = _step(services, hidden_behind_two())
    assert not state.target_visible
    assert request.occlusion_m3[1] > 5 * request.occlusion_m3[2]
    decision = decide(request)
    assert decision.object_id == 1 and decision.target_hidden
    assert decision.path[0] == 3 and decision.path[-1] == 1
