"""The seed study script reruns each pair's recorded command with other seeds and measures both."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from sarob_audit import AbstractPolicy, load, save
from sarob_audit.envs.defaults import default_grid

REPO = Path(__file__).resolve().parents[2]
TRAIN = "sarob-audit train --env MountainCar-v0 --algo dqn --steps 300"


def make_pair(folder: Path) -> Path:
    """A Mountain Car pair whose recorded commands are 300-step DQN runs (no updates yet)."""
    folder.mkdir()
    for kind, extra in (("nominal", ""), ("robust", " --robust-k 0.8 --target-radius 0.035")):
        policy = AbstractPolicy.mlp(
            default_grid("MountainCar-v0"), (8,), 3, env_id="MountainCar-v0", seed=0
        )
        policy.info = {"command": f"{TRAIN}{extra} --seed 0 --out somewhere/{kind}.pt"}
        save(policy, folder / f"mc-{kind}.pt")
    return folder


@pytest.fixture
def pair(tmp_path):
    return make_pair(tmp_path / "models")


@pytest.fixture(scope="module")
def studied(seed_study, tmp_path_factory):
    """One run of the study on the pair (seeds 0 and 1, one episode) with the given backend;
    the local run is shared by the tests that read it."""
    base = tmp_path_factory.mktemp("study")
    models = make_pair(base / "models")
    done = {}

    def run(backend: str) -> tuple[Path, Path]:
        if backend not in done:
            out, work = base / backend / "seeds.md", base / backend / "work"
            argv = ["--models", str(models), "--seeds", "1", "--episodes", "1"]
            argv += ["--workdir", str(work), "--out", str(out), "--backend", backend]
            assert seed_study.main(argv) == 0
            done[backend] = out, work
        return done[backend]

    return run


def test_reseeded_changes_only_seed_and_output(seed_study, tmp_path):
    argv = seed_study.reseeded(f"{TRAIN} --robust-k 0.8 --seed 0 --out a.pt", 3, tmp_path / "b.pt")
    assert argv[:3] == [sys.executable, "-m", "sarob_audit.cli"]
    assert argv[3:] == [
        "train", "--env", "MountainCar-v0", "--algo", "dqn", "--steps", "300",
        "--robust-k", "0.8", "--seed", "3", "--out", str(tmp_path / "b.pt"),
    ]  # fmt: skip


def test_study_trains_each_seed_and_writes_a_row_per_pair_and_seed(studied):
    out, work = studied("local")
    # the retrained checkpoints record the reseeded command and its seed
    for kind in ("nominal", "robust"):
        info = load(work / f"mc-{kind}-1.pt").info
        assert info["seed"] == 1 and "--seed 1" in info["command"]
    robust = load(work / "mc-robust-1.pt").info
    assert robust["robust"]["k"] == 0.8 and robust["steps"] == 300
    assert (work / "mc-robust-1.log").exists()  # the run's output beside its checkpoint
    md = out.read_text(encoding="utf-8")
    assert "$ python scripts/seed_study.py --models" in md
    assert "| mc | 0 (bundled) |" in md and "| mc | 1 |" in md  # one row per seed
    assert "| mc | 2 | " in md and " of 2 | " in md  # the per-pair summary over both seeds
    assert not [p for p in out.parent.iterdir() if p.name not in ("seeds.md", "work")]


def test_study_on_ray_trains_and_measures_the_same(studied, ray_instance):
    (local, local_work), (on_ray, ray_work) = studied("local"), studied("ray")
    for kind in ("nominal", "robust"):  # each training run was a Ray task: the same weights
        a, b = load(local_work / f"mc-{kind}-1.pt"), load(ray_work / f"mc-{kind}-1.pt")
        assert a.state_dict().keys() == b.state_dict().keys()
        assert all(torch.equal(a.state_dict()[k], b.state_dict()[k]) for k in a.state_dict())
    rows = [
        [line for line in p.read_text(encoding="utf-8").splitlines() if line.startswith("| mc")]
        for p in (local, on_ray)
    ]
    assert len(rows[0]) == 3 and rows[0] == rows[1]  # seeds 0 and 1, and the summary


def test_study_ray_address_needs_the_ray_backend(seed_study, pair, tmp_path, capsys):
    argv = ["--models", str(pair), "--ray-address", "head:6379", "--out", str(tmp_path / "s.md")]
    assert seed_study.main(argv) == 2
    assert capsys.readouterr().err.strip() == "error: --ray-address needs --backend ray"


def test_study_bad_input_is_one_line(seed_study, pair, tmp_path, capsys):
    out = tmp_path / "s.md"
    assert seed_study.main(["--models", str(pair), "--seeds", "x", "--out", str(out)]) == 2
    assert "--seeds must be comma-separated integers" in capsys.readouterr().err
    assert seed_study.main(["--models", str(pair), "--pairs", "lunar", "--out", str(out)]) == 2
    assert "no pair 'lunar'; pairs: mc" in capsys.readouterr().err
    assert seed_study.main(["--models", str(pair), "--seeds", "0", "--out", str(out)]) == 2
    assert not out.exists()
