"""Atomic replacement: concurrent writers of one path, failures leave the target as it was."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from atlas_addon.core.atomic import replacing


def test_concurrent_writers_of_one_path_never_collide(tmp_path: Path):
    # Shard workers all write batch.json at start-up; a shared temporary name made one of them fail.
    target = tmp_path / "batch.json"
    errors: list[BaseException] = []
    start = threading.Barrier(8)

    def writer(i: int) -> None:
        try:
            start.wait()
            for _ in range(50):
                with replacing(target) as tmp:
                    tmp.write_text(f"{i}\n")
        except Exception as exc:  # noqa: BLE001 - any failure of a writer thread is collected for the assertion
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert target.read_text().strip() in {str(i) for i in range(8)}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["batch.json"]


def test_failure_leaves_target_and_no_temporary(tmp_path: Path):
    target = tmp_path / "x.json"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), replacing(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer failed")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]
