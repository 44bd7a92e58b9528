"""The code fingerprint that keeps a resumed benchmark from pooling other code's episodes."""

from __future__ import annotations

from pathlib import Path

from services.bench.fingerprint import code_files, code_fingerprint, file_hash


def _tree(root: Path) -> Path:
    (root / "services" / "sim").mkdir(parents=True)
    (root / "protocol").mkdir()
    (root / "services" / "sim" / "world.py").write_text("FRICTION = 1.0\n")
    (root / "protocol" / "codec.py").write_text("VERSION = 1\n")
    (root / "requirements.lock").write_text("mujoco==3.3.7\n")
    (root / "README.md").write_text("docs\n")
    return root


def test_code_and_pins_change_it_docs_do_not(tmp_path: Path):
    root = _tree(tmp_path)
    before = code_fingerprint(root)
    assert len(before) == 16 and before == code_fingerprint(root)
    (root / "README.md").write_text("other docs\n")
    assert code_fingerprint(root) == before
    (root / "services" / "sim" / "world.py").write_text("FRICTION = 2.0\n")
    changed = code_fingerprint(root)
    assert changed != before
    (root / "requirements.lock").write_text("mujoco==3.3.8\n")
    pinned = code_fingerprint(root)
    assert pinned != changed
    (root / "services" / "sim" / "prompt.v1.txt").write_text("Which object?\n")
    prompted = code_fingerprint(root)
    assert prompted != pinned  # prompts and schemas are code too
    (root / "services" / "sim" / "__pycache__").mkdir()
    (root / "services" / "sim" / "__pycache__" / "world.cpython-311.pyc").write_bytes(b"x")
    assert code_fingerprint(root) == prompted  # caches are not


def test_covers_the_real_services_and_pins():
    names = {p.name for p in code_files()}
    assert {"simulator.py", "codec.py", "requirements.lock", "vlm_select.v1.txt"} <= names
    assert "README.md" not in names


def test_file_hash_follows_the_bytes(tmp_path: Path):
    scene = tmp_path / "clutter_0000.json"
    scene.write_text('{"friction": 0.6}')
    before = file_hash(scene)
    scene.write_text('{"friction": 0.7}')
    assert len(before) == 16 and file_hash(scene) != before
