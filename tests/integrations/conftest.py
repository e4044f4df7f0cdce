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
