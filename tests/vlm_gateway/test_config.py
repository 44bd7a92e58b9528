"""The gateway's flags: defaults, environment, and their way through the launch commands."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from protocol.errors import ConfigError
from services.launch.cli import main
from services.launch.manifest import Manifest, ServiceSpec
from services.vlm_gateway.cache import AnswerCache
from services.vlm_gateway.config import add_vlm_args, gateway_config, vlm_flags, with_vlm_flags
from tests.vlm_gateway.test_cache import _entry


def _parse(argv: list[str], with_defaults: bool = True) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_vlm_args(parser, with_defaults)
    return parser.parse_args(argv)


def test_service_defaults_and_environment():
    """Defaults: no backend, cache from TORC_VLM_CACHE; gemini takes GOOGLE_API_KEY and the
    Robotics-ER model; openai takes OPENAI_BASE_URL."""
    env = {"TORC_VLM_CACHE": "/c", "GOOGLE_API_KEY": "g", "OPENAI_BASE_URL": "http://h/v1"}
    none = gateway_config(_parse([]), env)
    assert (none.backend, none.cache_dir, none.limits.requests_per_min) == ("none", Path("/c"), 8)
    gem = gateway_config(_parse(["--vlm-backend", "gemini"]), env)
    assert (gem.api_key, gem.default_model) == ("g", "gemini-robotics-er-1.5-preview")
    oai = gateway_config(_parse(["--vlm-backend", "openai", "--vlm-model", "m"]), env)
    assert (oai.base_url, oai.api_key, oai.default_model) == ("http://h/v1", "", "m")
    with pytest.raises(ConfigError):
        gateway_config(_parse(["--vlm-rpm", "0"]), env)


def test_launch_commands_pass_on_only_the_given_flags():
    """`torc up/demo/bench` hand the gateway only the flags the user set, after its own."""
    args = _parse(["--vlm-backend", "replay", "--vlm-rpm", "5"], with_defaults=False)
    flags = vlm_flags(args)
    assert flags == ("--vlm-backend", "replay", "--vlm-rpm", "5")
    gw = ServiceSpec("vlm_gateway", "services.vlm_gateway", args=("--vlm-backend", "gemini"))
    manifest = with_vlm_flags(Manifest((ServiceSpec("sim", "services.sim"), gw)), flags)
    assert manifest.services[1].args == ("--vlm-backend", "gemini", *flags)
    assert manifest.services[0].args == ()
    assert vlm_flags(_parse([], with_defaults=False)) == ()
    with pytest.raises(ConfigError):
        with_vlm_flags(Manifest((ServiceSpec("sim", "services.sim"),)), flags)


def test_torc_vlm_cache_export_import_stats(tmp_path, capsys):
    """`torc vlm cache export` then `import` into another folder copies every answer."""
    AnswerCache(tmp_path / "a").put(_entry("3" * 64))
    out = tmp_path / "run.jsonl"
    assert main(["vlm", "cache", "export", str(out), "--vlm-cache", str(tmp_path / "a")]) == 0
    assert main(["vlm", "cache", "import", str(out), "--vlm-cache", str(tmp_path / "b")]) == 0
    assert main(["vlm", "cache", "stats", "--vlm-cache", str(tmp_path / "b")]) == 0
    assert '"entries": 1' in capsys.readouterr().out
    assert main(["vlm", "cache", "import", "--vlm-cache", str(tmp_path / "b")]) == 2
