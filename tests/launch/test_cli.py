"""The `torc` command line: lazy sub-commands."""

from __future__ import annotations

import subprocess
import sys

import pytest

from services.launch.cli import COMMANDS, main

HEAVY = ("mujoco", "zenoh", "pinocchio", "ompl")


def test_top_level_help_loads_no_heavy_library():
    """`torc --help` lists every command without importing MuJoCo, Zenoh, Pinocchio, OMPL."""
    code = (
        "import sys\n"
        "from services.launch.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        f"print([m for m in {HEAVY!r} if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    *help_lines, loaded = out.stdout.strip().splitlines()
    assert loaded == "[]"
    listed = "\n".join(help_lines)
    assert all(name in listed for name in COMMANDS)


def test_a_command_gets_its_own_arguments(capsys):
    """A named command's --help shows its own options (its module was loaded for it)."""
    with pytest.raises(SystemExit) as info:
        main(["status", "--help"])
    assert info.value.code == 0
    assert "--connect" in capsys.readouterr().out


def test_an_unknown_command_is_refused(capsys):
    """A misspelt command is an argparse error naming the valid ones."""
    with pytest.raises(SystemExit) as info:
        main(["stauts"])
    assert info.value.code == 2
    assert "status" in capsys.readouterr().err


def test_version_prints_the_installed_version(capsys):
    """`torc --version` prints ``torc <version>`` of the installed distribution and exits 0."""
    import importlib.metadata

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"torc {importlib.metadata.version('torc')}"


def test_a_service_help_names_the_service():
    """`python -m services.planner --help` shows that command as the program, not __main__.py."""
    out = subprocess.run(
        [sys.executable, "-m", "services.planner", "--help"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: python -m services.planner ")
