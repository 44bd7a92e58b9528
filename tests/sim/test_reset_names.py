"""A reset names a scene of the simulator's scene folder; it never reads a file elsewhere."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from protocol import codec
from protocol import messages as m
from protocol.errors import ConfigError, InvalidRequest, NotFound
from services.bench.cells import bench_manifest
from services.bench.runner import scene_folder
from services.launch.manifest import DEFAULT_MANIFEST
from services.sim.service import SCENE_DIR, SimConfig, SimService, resolve_scene

BAD_NAMES = ["../x", "/etc/passwd", "a/b", "..", "demo.json", "a\\b", "a b"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """A scene folder holding the demo scene twice: as `demo` and as `copy`."""
    d = tmp_path_factory.mktemp("scenes")
    shutil.copy(SCENE_DIR / "demo.json", d / "demo.json")
    shutil.copy(SCENE_DIR / "demo.json", d / "copy.json")
    return d


@pytest.fixture(scope="module")
def svc(folder) -> SimService:
    return SimService(SimConfig(scene="demo", scene_dir=folder))


def _reset(svc: SimService, scene: str) -> m.EpisodeInfo:
    """A reset as the bus delivers it: encoded, decoded, handled."""
    request = codec.decode(codec.encode(m.ResetRequest(scene=scene, seed=0)), m.ResetRequest)
    return svc.reset(request)


@pytest.mark.parametrize("name", BAD_NAMES)
def test_a_path_is_not_a_scene_name(folder, name):
    """Paths, '..' and odd characters are InvalidRequest on `scene`, listing names only."""
    with pytest.raises(InvalidRequest) as err:
        resolve_scene(name, folder)
    assert err.value.evidence["field"] == "scene"
    assert err.value.evidence["known"] == ["copy", "demo"]
    assert str(folder) not in str(err.value)


def test_an_unknown_name_lists_the_known_names_not_the_folder(folder):
    """NotFound names the known scenes and no server path."""
    with pytest.raises(NotFound) as err:
        resolve_scene("no_such_scene", folder)
    assert err.value.evidence["known"] == ["copy", "demo"]
    assert str(folder) not in str(err.value) and "scene_dir" not in err.value.evidence


def test_reset_by_name_loads_that_file_and_empty_keeps_the_scene(svc):
    """A name loads `<scene_dir>/<name>.json`; "" restarts the loaded scene without loading."""
    _reset(svc, "copy")
    loaded = svc.sim
    assert svc._scene_name == "copy"
    _reset(svc, "")
    _reset(svc, "copy")
    assert svc.sim is loaded and svc._scene_name == "copy"
    _reset(svc, "demo")
    assert svc._scene_name == "demo" and svc.sim is not loaded


def test_refused_resets_leave_the_service_serving(svc):
    """After bad and unknown names the scene is unchanged and the sim still resets and observes."""
    before = svc.scene
    for name in [*BAD_NAMES, "nope"]:
        with pytest.raises((InvalidRequest, NotFound)):
            _reset(svc, name)
    assert svc.scene is before
    info = _reset(svc, "")
    assert info.scene == before.name
    assert svc.observe(m.ObserveRequest()).depth_m.size > 0


def test_bench_cells_send_names_of_one_folder(folder, tmp_path):
    """Bench cells' simulators get the run's folder as --scene-dir; mixed folders are refused."""
    sim = bench_manifest(DEFAULT_MANIFEST, (), folder).spec("sim")
    args = list(sim.args)
    assert args[args.index("--scene-dir") + 1] == str(folder.resolve())
    assert scene_folder((folder / "demo.json", folder / "copy.json")) == folder.resolve()
    (tmp_path / "other.json").write_text("{}")
    with pytest.raises(ConfigError, match="one folder"):
        scene_folder((folder / "demo.json", tmp_path / "other.json"))
