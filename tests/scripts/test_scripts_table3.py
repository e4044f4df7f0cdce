"""Smoke test of scripts/table3.py on a tiny InvertedPendulum pair (few episodes, cheap RS)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from sarob_audit import AbstractPolicy, save
from sarob_audit.core.policy import ActionSpec
from sarob_audit.envs.defaults import default_grid

REPO = Path(__file__).resolve().parents[2]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"script_{name}", REPO / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def table3():
    return _script("table3")


def _model(folder: Path, name: str, seed: int) -> None:
    grid = default_grid("InvertedPendulum-v5")
    spec = ActionSpec.continuous([-3.0], [3.0], tau=0.5)
    policy = AbstractPolicy.mlp(grid, (8,), action=spec, env_id="InvertedPendulum-v5", seed=seed)
    policy.info = {"state_std": {"values": [0.05, 0.02, 0.2, 0.4], "states": 100}}
    save(policy, folder / f"{name}.pt")


def test_table3_writes_our_rows_beside_the_papers_and_names_what_is_missing(table3, tmp_path):
    _model(tmp_path, "invertedpendulum-ddpg-nominal", 0)
    _model(tmp_path, "invertedpendulum-ddpg-robust", 1)
    out = tmp_path / "table3.md"
    code = table3.main(
        [
            "--models",
            str(tmp_path),
            "--env",
            "invertedpendulum",
            "--episodes",
            "2",
            "--rs-training",
            "train_steps=20,data_episodes=1",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    page = out.read_text()
    assert "paper: SA-DDPG (Convex)" in page and "paper: SARob-DDPG" in page
    assert "| SARob-DDPG (ours) | " in page and "| DDPG on the layer (ours) | " in page
    assert "| DDPG, no layer (ours) | not trained yet |" in page
    assert "`invertedpendulum-ddpg-robust` |" in page  # the certificate table row
    assert "eps 0.3 std, RS+MAD ratio 0.9999" in page
    differ = page.split("## Where our numbers differ from the paper's, and why")[1]
    assert "`invertedpendulum-ddpg-robust` against the paper's SARob-DDPG: clean" in differ
    assert "of eps, ACR" in differ and "Known reasons" in differ
    assert "Hopper" not in page  # only the systems asked for


def test_runs_folder_keeps_each_model_and_reuses_it_for_the_same_checkpoint(
    table3, tmp_path, monkeypatch
):
    _model(tmp_path, "invertedpendulum-ddpg-nominal", 0)
    args = ["--models", str(tmp_path), "--env", "invertedpendulum", "--episodes", "1"]
    args += ["--rs-training", "train_steps=20,data_episodes=1", "--quiet"]
    runs = tmp_path / "runs"
    assert table3.main([*args, "--runs", str(runs), "--out", str(tmp_path / "a.md")]) == 0
    assert (runs / "invertedpendulum-ddpg-nominal.json").exists()

    def measured_again(*a, **k):
        raise AssertionError("a kept run was measured again")

    monkeypatch.setattr(table3, "run_model", measured_again)
    assert table3.main([*args, "--runs", str(runs), "--out", str(tmp_path / "b.md")]) == 0
    first, second = (tmp_path / "a.md").read_text(), (tmp_path / "b.md").read_text()
    assert first.split("\n", 3)[3] == second.split("\n", 3)[3]  # the same page below its command
    _model(tmp_path, "invertedpendulum-ddpg-nominal", 5)  # another checkpoint: measured anew
    with pytest.raises(AssertionError, match="measured again"):
        table3.main([*args, "--runs", str(runs), "--out", str(tmp_path / "c.md")])
