"""The scripts as modules, loaded from their files as ``python scripts/<name>.py`` runs them."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def load_script(name: str):
    """``scripts/<name>.py`` as a module; the scripts folder is importable while it loads."""
    folder = str(REPO / "scripts")
    sys.path.insert(0, folder)
    try:
        spec = importlib.util.spec_from_file_location(f"script_{name}", Path(folder, f"{name}.py"))
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(folder)
    return module


def _script_fixture(name: str):
    """A module-scoped fixture that gives ``scripts/<name>.py`` as a module."""

    @pytest.fixture(scope="module", name=name)
    def fixture():
        return load_script(name)

    return fixture


table1 = _script_fixture("table1")
table2 = _script_fixture("table2")
granularity = _script_fixture("granularity")
seed_study = _script_fixture("seed_study")
bundled_results = _script_fixture("bundled_results")
constant_baseline = _script_fixture("constant_baseline")
rerecord_evaluation = _script_fixture("rerecord_evaluation")
