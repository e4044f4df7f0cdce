"""Atomic writes and the library-version record shared by every output."""

import pytest

from sarob_audit.core.checkpoint import torch_save_atomic
from sarob_audit.serialize import atomic_path, library_versions, write_atomic


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = write_atomic(tmp_path / "r.json", "old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("disk full")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_torch_save_atomic_refuses_objects_it_cannot_write_and_keeps_the_old_file(tmp_path):
    path = torch_save_atomic({"meta": "{}"}, tmp_path / "c.pt")
    before = path.read_bytes()
    with pytest.raises(Exception):  # noqa: B017 - a lambda cannot be pickled
        torch_save_atomic({"meta": lambda: 0}, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.pt"]


def test_library_versions_name_python_and_torch():
    versions = library_versions()
    assert {"python", "torch", "numpy", "sarob-audit"} <= set(versions)
    assert (
        library_versions(("no-such-distribution-xyz",))["no-such-distribution-xyz"]
        == "not installed"
    )


def test_atomic_writes_get_the_usual_file_mode(tmp_path):
    import os

    mask = os.umask(0o022)
    try:
        path = write_atomic(tmp_path / "x.txt", "hello")
    finally:
        os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o644
