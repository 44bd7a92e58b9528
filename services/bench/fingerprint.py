"""A fingerprint of the code and pins that produce benchmark episodes.

`torc bench` resumes a results folder across sessions; episodes made by different code
must not be pooled silently. The fingerprint hashes the content of every file under
`protocol/` and `services/` (code, prompts, schemas; not Python's caches) and of
`requirements.lock`: documentation, results and benchmark scripts do not change it, an
edit to any service does, committed or not (no git needed). Scene files are checked on
their own (`file_hash`, kept per scene in the run's `bench.json`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CODE_DIRS = ("protocol", "services")
PINS = ("requirements.lock",)


def code_files(root: Path = ROOT) -> list[Path]:
    """The files the fingerprint covers, sorted by path relative to `root`."""
    files = [
        p
        for d in CODE_DIRS
        for p in (root / d).rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
    ]
    files += [root / name for name in PINS if (root / name).is_file()]
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def code_fingerprint(root: Path = ROOT) -> str:
    """16 hex digits of SHA-256 over the covered files' relative paths and contents."""
    digest = hashlib.sha256()
    for path in code_files(root):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def file_hash(path: Path) -> str:
    """16 hex digits of SHA-256 over one file's bytes (a scene file's identity)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
