"""Tests of the console's step-picture store (services/console/pictures.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
import threading

import pytest

from services.console.pictures import PictureStore


@pytest.fixture
def store(tmp_path):
    s = PictureStore(250, root=tmp_path)
    yield s
    s.close()


def test_past_the_budget_the_oldest_pictures_go_and_their_files_with_them(store):
    """Over the byte budget the oldest pictures are dropped, files and count included."""
    for i in range(5):
        assert store.put(("e1", i), bytes([i]) * 100)
    assert [store.get(("e1", i)) is not None for i in range(5)] == [False] * 3 + [True] * 2
    assert store.get(("e1", 4)) == bytes([4]) * 100
    assert store.total_bytes == 200 and len(store) == 2
    assert sorted(p.stat().st_size for p in store.folder.iterdir()) == [100, 100]


def test_a_picture_larger_than_the_budget_is_still_kept_alone(store):
    """The newest picture stays even when it alone is over the budget."""
    store.put("a", b"x" * 100)
    store.put("b", b"y" * 1000)
    assert store.get("a") is None and store.get("b") == b"y" * 1000
    assert len(list(store.folder.iterdir())) == 1


def test_putting_a_key_again_replaces_its_picture_and_its_size(store):
    """A second put under one key replaces the picture, its file and its bytes."""
    store.put("a", b"1" * 100)
    store.put("a", b"2" * 50)
    assert store.get("a") == b"2" * 50
    assert store.total_bytes == 50 and len(list(store.folder.iterdir())) == 1


def test_a_picture_that_cannot_be_written_is_refused_and_nothing_else_changes(store, caplog):
    """A failed write returns False with a warning and leaves the count and bytes alone."""
    store.put("a", b"1" * 100)
    shutil.rmtree(store.folder)  # as if the temporary folder were cleaned under us
    assert store.put("b", b"2" * 100) is False
    assert "step picture not kept" in caplog.text
    assert store.get("b") is None
    assert store.total_bytes == 100 and len(store) == 1
    assert store.get("a") is None  # its file went with the folder: "not found", no error


def test_close_removes_the_folder_and_later_puts_are_refused(tmp_path):
    """Closing removes the folder; later puts are refused and gets find nothing."""
    s = PictureStore(1000, root=tmp_path)
    s.put("a", b"1" * 10)
    s.close()
    assert not s.folder.exists()
    assert s.put("b", b"2") is False and s.get("a") is None


def test_concurrent_puts_and_gets_keep_the_count_and_the_budget(tmp_path):
    """Four threads putting and getting leave exactly the budget's worth of files."""
    s = PictureStore(10_000, root=tmp_path)
    errors: list[BaseException] = []

    def writer(w: int) -> None:
        try:
            for i in range(200):
                s.put((w, i), bytes([w]) * 100)
                got = s.get((w, i))
                assert got is None or got == bytes([w]) * 100
        except BaseException as exc:  # handed to the main thread
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(w,)) for w in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert s.total_bytes == 10_000 and len(s) == 100
    assert len(list(s.folder.iterdir())) == 100
    s.close()


def test_budget_must_be_positive(tmp_path):
    """A budget below one byte is a ValueError naming it."""
    with pytest.raises(ValueError, match="max_bytes"):
        PictureStore(0, root=tmp_path)


def test_a_new_store_removes_the_folders_of_consoles_that_no_longer_run(tmp_path):
    """A killed console leaves its folder; the next store removes it, not a live one's."""
    proc = subprocess.Popen(["sleep", "30"])
    try:
        gone = tmp_path / f"torc-console-{2**22 + 7}-abc"  # above Linux's largest pid
        alive = tmp_path / f"torc-console-{proc.pid}-def"
        other = tmp_path / "torc-console-notapid-x"
        for folder in (gone, alive, other):
            folder.mkdir()
            (folder / "1.png").write_bytes(b"x")
        store = PictureStore(100, root=tmp_path)
        assert not gone.exists() and alive.exists() and other.exists()
        assert store.folder.name.startswith(f"torc-console-{os.getpid()}-")
        store.close()
    finally:
        proc.kill()
        proc.wait()
