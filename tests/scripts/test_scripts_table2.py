"""scripts/table2.py on a pair of tiny CNNs on the tiny catch game (few, short games)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sarob_audit import AbstractPolicy, save
from sarob_audit.audit.images import ImageAuditConfig, episode_rows
from sarob_audit.core.checkpoint import load
from sarob_audit.core.image import ImageGrid
from sarob_audit.core.policy import tiny_cnn_arch

ENV = "sarob_audit/Pixels-v0"


def _model(folder: Path, name: str, seed: int) -> Path:
    grid = ImageGrid((2, 12, 12), 0, 256, 8)
    policy = AbstractPolicy.cnn(
        grid, 3, arch=tiny_cnn_arch(grid.obs_shape, 3), env_id=ENV, seed=seed
    )
    return save(policy, folder / f"{name}.pt")


def test_table2_rows_are_the_seeded_games_of_each_model(table2, tmp_path):
    nominal = _model(tmp_path, "pixels-dqn-nominal", 1)
    _model(tmp_path, "pixels-dqn-robust", 2)
    out, runs = tmp_path / "table2.md", tmp_path / "runs"
    argv = [
        "--models",
        str(tmp_path),
        "--game",
        "pixels",
        "--episodes",
        "2",
        "--frames",
        "3",
        "--pixels",
        "3,40",
        "--runs",
        str(runs),
        "--out",
        str(out),
        "--quiet",
    ]
    assert table2.main(argv) == 0
    page = out.read_text()
    assert "PGD 3/255 | PGD 40/255" in page and page.count("(ours) |") == 2
    # the nominal row is what episode_rows gives for the same seeded games
    config = ImageAuditConfig(budgets=(3.0, 40.0), episodes=2, seed=0)
    rows = episode_rows(load(nominal), config, ENV)
    want = " | ".join(f"{r.mean_return:.1f} ± {r.std_return:.1f}" for r in rows)
    assert f"| DQN (ours) | {want} |" in page
    saved = json.loads((runs / "pixels-dqn-nominal.json").read_text())["run"]
    assert saved["violations"] == 0 and saved["frames"] == 3
    assert np.allclose(saved["change_rate"], [r.action_change_rate for r in rows[1:]])
    # a second call reuses the saved runs and writes the same page
    assert table2.main(argv) == 0
    assert out.read_text() == page


def test_table2_names_the_command_of_a_missing_model_and_refuses_bad_budgets(table2, tmp_path):
    out = tmp_path / "t.md"
    assert table2.main(["--models", str(tmp_path), "--game", "freeway", "--out", str(out)]) == 0
    page = out.read_text()
    assert "| paper: DQN | 33.9 ± 0.1 |" in page and "not trained yet" in page
    assert "--env ALE/Freeway-v5 --algo dqn" in page
    assert table2.main(["--models", str(tmp_path), "--game", "pong", "--out", str(out)]) == 0
    page = out.read_text()
    assert "`pong-dqn-nominal`: not bundled; trained once with Freeway's recipe" in page
    assert "(docs/images.md#pong says what it reached)" in page
    assert "`pong-dqn-robust`: not trained yet" in page
    with pytest.raises(SystemExit):
        table2.main(["--pixels", "0,3"])
