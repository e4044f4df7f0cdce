"""Fixtures of the integration tests: writing hand-built stable-baselines3 archives."""

from __future__ import annotations

import pytest
from integrations.sb3_layout import torch_bytes, write_zip


@pytest.fixture
def sb3_zip(tmp_path):
    """``sb3_zip(data, tensors, name)`` writes an archive and returns its path."""

    def make(data, tensors, name: str = "model.zip"):
        return write_zip(tmp_path / name, data, torch_bytes(dict(tensors)))

    return make


@pytest.fixture(autouse=True)
def sb3_log_dir(tmp_path, monkeypatch):
    """stable-baselines3 makes a log folder for every ``learn``; keep it in the test's tmp_path."""
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3-logs"))
