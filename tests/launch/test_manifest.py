"""Launch manifests: the default, the TOML files in deploy/, and validation errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol.errors import ConfigError
from services.launch.manifest import (
    DEFAULT_MANIFEST,
    Manifest,
    ServiceSpec,
    check_modules,
    load_manifest,
    missing_modules,
    parse_manifest,
)

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "m.toml"
    path.write_text(text)
    return path


def test_default_manifest_start_order():
    """The default manifest starts sim first, the policies before the planner, the console
    last."""
    names = [s.name for s in DEFAULT_MANIFEST.services]
    assert names == [
        "sim",
        "perception",
        "grasp",
        "motion",
        "policy/random",
        "policy/dg_select",
        "policy/oracle",
        "vlm_gateway",
        "policy/vlm_select",
        "policy/vlm_grasps",
        "policy/vlm_fixes_dg",
        "policy/human",
        "planner",
        "console",
    ]
    assert DEFAULT_MANIFEST.spec("policy/random").module == "services.planner.policies.random"


def test_one_machine_toml_equals_default():
    """deploy/one_machine.toml describes exactly the default manifest."""
    assert load_manifest(DEPLOY / "one_machine.toml") == DEFAULT_MANIFEST


def test_split_deployment_covers_one_machine():
    """robot_pc + gpu_server together start every service once; perception, vlm and the
    segmenter (for `--segmentation remote`, not in the one-machine default) on the GPU."""
    robot = {s.name for s in load_manifest(DEPLOY / "robot_pc.toml").services}
    gpu = {s.name for s in load_manifest(DEPLOY / "gpu_server.toml").services}
    assert gpu == {"perception", "vlm_gateway", "segmenter"}
    assert robot.isdisjoint(gpu)
    assert robot | gpu == {s.name for s in DEFAULT_MANIFEST.services} | {"segmenter"}


def test_instances_replace_slash():
    """Instance ids are `<name>-<n>` with the policy slash made a dash (a valid key segment)."""
    assert ServiceSpec("policy/dg", "m", replicas=2).instances() == ["policy-dg-0", "policy-dg-1"]


def test_toml_args_and_replicas(tmp_path):
    """args become a tuple and replicas an int."""
    path = _write(
        tmp_path,
        'name = "x"\n[[service]]\nname = "echo"\nmodule = "a.b"\nargs = ["--k", "1"]\n'
        "replicas = 3\n",
    )
    spec = load_manifest(path).services[0]
    assert spec == ServiceSpec("echo", "a.b", ("--k", "1"), 3)


def test_unknown_service_key_names_entry(tmp_path):
    """An unknown key in a [[service]] table is rejected, naming the entry and the key."""
    path = _write(
        tmp_path,
        '[[service]]\nname = "sim"\nmodule = "services.sim"\n'
        '[[service]]\nname = "grasp"\nmodule = "services.grasp"\nreplica = 2\n',
    )
    with pytest.raises(ConfigError) as err:
        load_manifest(path)
    assert "#2 ('grasp')" in str(err.value)
    assert "replica" in str(err.value)
    assert err.value.evidence["valid"] == ["args", "module", "name", "replicas"]


def test_missing_module_key_names_entry(tmp_path):
    """A [[service]] without `module` is rejected, naming the entry."""
    path = _write(tmp_path, '[[service]]\nname = "motion"\n')
    with pytest.raises(ConfigError, match=r"#1 \('motion'\): missing required key 'module'"):
        load_manifest(path)


def test_unknown_top_level_key(tmp_path):
    """An unknown top-level key is rejected, naming it."""
    path = _write(tmp_path, 'services = 1\n[[service]]\nname = "a"\nmodule = "b"\n')
    with pytest.raises(ConfigError, match=r"unknown top-level key.*'services'"):
        load_manifest(path)


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ('name = "a b"\nmodule = "m"', "name segment 'a b'"),
        ('name = "a"\nmodule = "not a module"', "dotted Python module"),
        ('name = "a"\nmodule = "m"\nreplicas = 0', "replicas"),
        ('name = "a"\nmodule = "m"\nargs = "--x"', "args"),
    ],
)
def test_bad_values_name_entry(tmp_path, entry, message):
    """Bad names, modules, replica counts and args are rejected, naming the entry."""
    path = _write(tmp_path, f"[[service]]\n{entry}\n")
    with pytest.raises(ConfigError, match="#1") as err:
        load_manifest(path)
    assert message in str(err.value)


def test_duplicate_names_rejected(tmp_path):
    """Two services with the same name are rejected."""
    data = {"service": [{"name": "a", "module": "m"}, {"name": "a", "module": "n"}]}
    with pytest.raises(ConfigError, match="'a' listed twice"):
        parse_manifest(data, "dup.toml")


def test_not_toml_and_absent_file(tmp_path):
    """A file that is not TOML, or is absent, gives a ConfigError naming it."""
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_manifest(_write(tmp_path, "[[service]\n"))
    with pytest.raises(ConfigError, match="does not exist"):
        load_manifest(tmp_path / "absent.toml")


def test_check_modules_names_missing_module():
    """A module that `python -m` could not run is reported by service name and module."""
    manifest = Manifest(
        (
            ServiceSpec("echo", "tests.launch.echo_service"),
            ServiceSpec("ghost", "tests.launch.no_such_service"),
            ServiceSpec("pkg", "services.common"),  # a package without __main__
        )
    )
    assert [s.name for s in missing_modules(manifest)] == ["ghost", "pkg"]
    with pytest.raises(ConfigError, match=r"ghost \(tests.launch.no_such_service\)") as err:
        check_modules(manifest)
    assert err.value.evidence["missing"] == ["ghost", "pkg"]


def test_a_lean_cell_has_the_core_services_random_the_extras_and_the_planner_last():
    from services.launch.manifest import ServiceSpec, lean_cell

    cell = lean_cell("t", ServiceSpec("console", "services.console"), planner_args=("--x",))
    assert [s.name for s in cell.services] == [
        "sim", "perception", "grasp", "motion", "policy/random", "console", "planner",
    ]  # fmt: skip
    assert cell.services[-1].args == ("--x",)
