"""``sarob-audit train``: a short run writes a checkpoint with full provenance; bad options fail
with one line."""

import json

import pytest
import torch
from typer.testing import CliRunner

from sarob_audit import load
from sarob_audit.cli.app import app

runner = CliRunner()
FAST = ["--steps", "300", "--eval-episodes", "1"]


def run(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


def test_train_writes_checkpoint_with_provenance(tmp_path):
    out = tmp_path / "m.pt"
    result = run(
        "train",
        "--env",
        "MountainCar-v0",
        "--algo",
        "dqn",
        "--robust-k",
        "0.5",
        "--granularity",
        "0.1,0.01",
        *FAST,
        "--seed",
        "7",
        "--out",
        out,
        "--quiet",
    )
    assert result.exit_code == 0, result.output
    assert "trained dqn on MountainCar-v0" in result.stdout
    policy = load(out)
    info = policy.info
    assert policy.env_id == "MountainCar-v0"
    assert policy.grid.shape == (18, 14)
    assert info["command"] == (
        f"sarob-audit train --env MountainCar-v0 --algo dqn --robust-k 0.5 --granularity "
        f"0.1,0.01 --steps 300 --seed 7 --out {out} --eval-episodes 1"
    )
    assert (info["seed"], info["algo"], info["steps"], info["robust_k"]) == (7, "dqn", 300, 0.5)
    assert set(info["versions"]) >= {"torch", "gymnasium", "numpy", "sarob-audit"}
    assert info["cpu"]["torch_capability"] == torch.backends.cpu.get_cpu_capability()
    assert info["final_metrics"]["step"] == 300
    assert info["evaluation"]["episodes"] == 1
    assert info["config"]["robust"]["k"] == 0.5


def test_json_prints_the_provenance(tmp_path):
    result = run(
        "train",
        "--env",
        "MountainCar-v0",
        *FAST,
        "--eval-episodes",
        "0",
        "--out",
        tmp_path / "m.pt",
        "--json",
        "-q",
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["algo"] == "dqn" and "evaluation" not in doc and doc["robust_k"] == 1.0


@pytest.mark.parametrize(
    "args,code,message",
    [
        (["--env", "NoSuchEnv-v0"], 3, "unknown environment 'NoSuchEnv-v0'"),
        (
            ["--env", "Acrobot-v1"],
            3,
            "'Acrobot-v1' has no default grid (defaults exist for Ant-v5, CartPole-v1, Hopper-v5, "
            "InvertedPendulum-v5, MountainCar-v0, MountainCarContinuous-v0, Pendulum-v1, "
            "Reacher-v5, sarob_audit/ACC-v0, sarob_audit/B1-v0): give "
            "its grid with --low, --high and --granularity (or --cells), and --algo",
        ),
        (
            ["--env", "Acrobot-v1", "--low", "-1", "--high", "1", "--cells", "4"],
            2,
            "'Acrobot-v1' has no default algorithm: pass --algo (dqn, ppo, ddpg, sac)",
        ),
        (
            ["--env", "Acrobot-v1", "--algo", "dqn", "--low", "-1", "--high", "1"],
            3,
            "grid bounds need a cell size too: add --granularity or --cells",
        ),
        (
            ["--env", "MountainCar-v0", "--granularity", "0.1", "--cells", "4"],
            2,
            "give --granularity or --cells, not both",
        ),
        (["--env", "Pendulum-v1", "--algo", "dqn"], 3, "DQN needs discrete actions"),
        (
            ["--env", "MountainCar-v0", "--algo", "ddpg"],
            3,
            "DDPG needs continuous (Box) actions but 'MountainCar-v0' has Discrete(3)",
        ),
        (["--env", "MountainCar-v0", "--algo", "sac"], 3, "SAC needs continuous (Box) actions"),
        (["--env", "MountainCar-v0", "--robust-k", "1.5"], 3, "robust k must lie in [0, 1]"),
        (
            ["--env", "MountainCar-v0", "--granularity", "abc"],
            2,
            "--granularity expects comma-separated numbers",
        ),
        (["--env", "MountainCar-v0", "--granularity", "0.07"], 3, "does not divide the bounds"),
        (
            ["--env", "MountainCar-v0", "--hidden", "64,0.5"],
            2,
            "--hidden expects positive whole numbers",
        ),
        (["--env", "MountainCar-v0", "--steps", "0"], 2, "--steps must be at least 1, got 0"),
        (
            ["--env", "MountainCar-v0", "--target-radius", "-1", "--robust-k", "0.5"],
            3,
            "target radius must be a positive number",
        ),
        (["--env", "MountainCar-v0", "--eval-episodes", "-2"], 2, "--eval-episodes must be >= 0"),
        (["--env", "MountainCar-v0", "--ramp", "0.5"], 2, "--ramp expects START,END"),
        (
            ["--env", "MountainCar-v0", "--action-tau", "0.1"],
            3,
            "--action-tau applies to continuous",
        ),
        (
            ["--env", "Pendulum-v1", "--algo", "ddpg", "--action-tau", "-1"],
            3,
            "action_tau must be >= 0",
        ),
        (["--env", "MountainCar-v0", "--ramp", "0.5,2"], 3, "robust ramp must lie in [0, 1]"),
        (
            ["--env", "MountainCar-v0", "--ramp", "0.6,0.2"],
            3,
            "robust ramp ends (0.2) before it starts (0.6)",
        ),
        (["--env", "MountainCar-v0", "--plain"], 3, "--plain applies to ddpg, not to dqn"),
        (
            ["--env", "Pendulum-v1", "--algo", "ddpg", "--plain", "--robust-k", "0.5"],
            3,
            "needs the abstraction layer's cells: drop --plain or --robust-k",
        ),
        (
            ["--env", "MountainCar-v0", "--algo", "xyz"],
            2,
            "'xyz' is not one of 'dqn', 'ppo', 'ddpg', 'sac'",
        ),
    ],
)
def test_bad_options_fail_with_one_line(tmp_path, args, code, message):
    result = run("train", *args, "--out", tmp_path / "m.pt", "-q")
    assert result.exit_code == code, result.output
    assert message in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "m.pt").exists()


def test_train_ddpg_on_a_continuous_env(tmp_path):
    out = tmp_path / "p.pt"
    result = run(
        "train",
        "--env",
        "sarob_audit/B1-v0",
        "--algo",
        "ddpg",
        "--action-tau",
        "0.1",
        "--steps",
        "200",
        "--eval-episodes",
        "1",
        "--out",
        out,
        "-q",
    )
    assert result.exit_code == 0, result.output
    policy = load(out)
    assert policy.action.tau == 0.1 and "critic" in policy.extras
    assert policy.info["algo"] == "ddpg"


def test_out_directory_is_refused(tmp_path):
    result = run("train", "--env", "MountainCar-v0", "--out", tmp_path, "-q")
    assert result.exit_code == 2
    assert "is a directory" in result.output


@pytest.mark.parametrize("where", ["a file", "a file's child"])
def test_out_folder_is_checked_before_training(tmp_path, monkeypatch, where):
    import sarob_audit.train.algorithms as algorithms

    def never(*args, **kwargs):
        raise AssertionError("training started although --out cannot be written")

    monkeypatch.setattr(algorithms, "run", never)
    file = tmp_path / "folder"
    file.write_text("")
    target = file / "m.pt" if where == "a file" else file / "sub" / "m.pt"
    result = run("train", "--env", "MountainCar-v0", "--out", target, "-q")
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [f"error: --out {target}: {file} is not a folder"]


def test_a_failed_write_is_one_line(tmp_path, monkeypatch):
    import sarob_audit.core.checkpoint as checkpoint

    def full(policy, path):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(checkpoint, "save", full)
    result = run("train", "--env", "MountainCar-v0", *FAST, "--out", tmp_path / "m.pt", "-q")
    assert result.exit_code == 5  # an OS error, told apart from a failing gate (1)
    assert result.output.strip().splitlines() == [
        f"error: No space left on device: {tmp_path / 'm.pt'}"
    ]
    assert not (tmp_path / "m.pt").exists()


ACROBOT_HIGH = "1,1,1,1,12.567,28.275"  # the observation box: cos, sin of two angles, two speeds


def test_train_any_bounded_box_environment(tmp_path):
    """Acrobot-v1 has no default grid; its bounds and cell counts on the command line do."""
    out = tmp_path / "acrobot.pt"
    low = ",".join(f"-{v}" for v in ACROBOT_HIGH.split(","))
    result = run(
        "train", "--env", "Acrobot-v1", "--algo", "dqn", f"--low={low}", "--high", ACROBOT_HIGH,
        "--cells", "4", *FAST, "--out", out, "-q",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    policy = load(out)
    assert policy.env_id == "Acrobot-v1" and policy.grid.shape == (4,) * 6
    assert policy.grid.high[5] == 28.275 and policy.grid.low[0] == -1.0
    assert "--cells 4" in policy.info["command"] and policy.info["config"]["cells"] == [4]


def test_train_plain_ddpg_writes_a_plain_policy_that_the_critic_attack_reads(tmp_path):
    """--plain: no abstraction layer; the checkpoint is a plain policy over the grid's box, its
    critic reads raw observations, and the recorded evaluation used the plain certifier."""
    from sarob_audit.attacks.qfunction import StateInput, from_extra

    out = tmp_path / "plain.pt"
    args = ["--env", "Pendulum-v1", "--algo", "ddpg", "--plain", "--hidden", "16,16"]
    result = run("train", *args, *FAST, "--out", out, "-q")
    assert result.exit_code == 0, result.output
    policy = load(out)
    assert policy.kind == "plain" and policy.arch["sizes"] == [3, 16, 16, 1]
    assert policy.observation.low == (-1.0, -1.0, -8.0)  # Pendulum's default grid box
    assert "--plain" in policy.info["command"] and policy.info["config"]["plain"] is True
    assert policy.info["evaluation"]["strategy"] == "plain"
    q = from_extra(policy)
    assert q.state_input is StateInput.RAW and policy.extras["critic"].arch["sizes"][0] == 4
