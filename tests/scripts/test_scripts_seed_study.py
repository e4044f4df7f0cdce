"""The seed study script reruns each pair's recorded command with other seeds and measures both."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from sarob_audit import AbstractPolicy, load, save
from sarob_audit.envs.defaults import default_grid

REPO = Path(__file__).resolve().parents[2]
TRAIN = "sarob-audit train --env MountainCar-v0 --algo dqn --steps 300"


@pytest.fixture
def pair(tmp_path):
    """A Mountain Car pair whose recorded commands are 300-step DQN runs (no updates yet)."""
    folder = tmp_path / "models"
    folder.mkdir()
    for kind, extra in (("nominal", ""), ("robust", " --robust-k 0.8 --target-radius 0.035")):
        policy = AbstractPolicy.mlp(
            default_grid("MountainCar-v0"), (8,), 3, env_id="MountainCar-v0", seed=0
        )
        policy.info = {"command": f"{TRAIN}{extra} --seed 0 --out somewhere/{kind}.pt"}
        save(policy, folder / f"mc-{kind}.pt")
    return folder


def test_reseeded_changes_only_seed_and_output(seed_study, tmp_path):
    argv = seed_study.reseeded(f"{TRAIN} --robust-k 0.8 --seed 0 --out a.pt", 3, tmp_path / "b.pt")
    assert argv[:3] == [sys.executable, "-m", "sarob_audit.cli"]
    assert argv[3:] == [
        "train", "--env", "MountainCar-v0", "--algo", "dqn", "--steps", "300",
        "--robust-k", "0.8", "--seed", "3", "--out", str(tmp_path / "b.pt"),
    ]  # fmt: skip


def test_study_trains_each_seed_and_writes_a_row_per_pair_and_seed(seed_study, pair, tmp_path):
    out, work = tmp_path / "docs" / "seeds.md", tmp_path / "work"
    argv = ["--models", str(pair), "--seeds", "1", "--episodes", "1"]
    argv += ["--workdir", str(work), "--out", str(out)]
    assert seed_study.main(argv) == 0
    # the retrained checkpoints record the reseeded command and its seed
    for kind in ("nominal", "robust"):
        info = load(work / f"mc-{kind}-1.pt").info
        assert info["seed"] == 1 and "--seed 1" in info["command"]
    robust = load(work / "mc-robust-1.pt").info
    assert robust["robust"]["k"] == 0.8 and robust["steps"] == 300
    md = out.read_text(encoding="utf-8")
    assert "$ python scripts/seed_study.py --models" in md
    assert "| mc | 0 (bundled) |" in md and "| mc | 1 |" in md  # one row per seed
    assert "| mc | 2 | " in md and " of 2 | " in md  # the per-pair summary over both seeds
    assert not [p for p in out.parent.iterdir() if p.name != "seeds.md"]  # written atomically


def test_study_bad_input_is_one_line(seed_study, pair, tmp_path, capsys):
    out = tmp_path / "s.md"
    assert seed_study.main(["--models", str(pair), "--seeds", "x", "--out", str(out)]) == 2
    assert "--seeds must be comma-separated integers" in capsys.readouterr().err
    assert seed_study.main(["--models", str(pair), "--pairs", "lunar", "--out", str(out)]) == 2
    assert "no pair 'lunar'; pairs: mc" in capsys.readouterr().err
    assert seed_study.main(["--models", str(pair), "--seeds", "0", "--out", str(out)]) == 2
    assert not out.exists()
