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


@pytest.fixture(scope="module")
def table1():
    return load_script("table1")


@pytest.fixture(scope="module")
def granularity():
    return load_script("granularity")


@pytest.fixture(scope="module")
def seed_study():
    return load_script("seed_study")


@pytest.fixture(scope="module")
def bundled_results():
    return load_script("bundled_results")


@pytest.fixture(scope="module")
def constant_baseline():
    return load_script("constant_baseline")


@pytest.fixture(scope="module")
def rerecord_evaluation():
    return load_script("rerecord_evaluation")


@pytest.fixture(scope="module")
def table2():
    return load_script("table2")
