"""stable-baselines3 models of raw observations become plain policies, end to end.

The zips are built with sb3 itself and not trained (``learn`` is not needed for the layout);
the imported policy must act as ``model.predict(obs, deterministic=True)`` on random
observations, then go through ``certify --json``, ``attack`` and ``report``.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sarob_audit import PlainPolicy, load
from sarob_audit.cli.app import app
from sarob_audit.integrations.sb3 import import_sb3

sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed")

runner = CliRunner()


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def run(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output, result.output
    return result


def _zip(tmp_path, algo, env_id, name, **kwargs):
    model = algo("MlpPolicy", env_id, seed=0, device="cpu", **kwargs)
    if algo is sb3.PPO:
        with torch.no_grad():  # outputs well beyond the action bounds: the clip must bite
            model.policy.action_net.weight.mul_(30)
    path = tmp_path / name
    model.save(path)
    return model, path


CASES = [
    (sb3.DQN, "CartPole-v1", {}, "argmax of the Q values", None),
    (sb3.PPO, "CartPole-v1", {}, "argmax of the action logits", None),
    (sb3.PPO, "Pendulum-v1", {}, "clip(mean, low, high)", "clip"),
    (
        sb3.PPO,
        "MountainCarContinuous-v0",
        {"use_sde": True, "policy_kwargs": {"squash_output": True}},
        "low + (tanh(mean) + 1) / 2",
        "tanh",
    ),
]


@pytest.mark.parametrize(("algo", "env_id", "kwargs", "rule", "squash"), CASES)
def test_raw_models_import_as_plain_policies_acting_as_predict(
    tmp_path, algo, env_id, kwargs, rule, squash
):
    model, path = _zip(tmp_path, algo, env_id, "m.zip", **kwargs)
    policy = import_sb3(path, env_id)
    assert isinstance(policy, PlainPolicy) and policy.kind == "plain"
    assert policy.info["action_rule"].startswith(rule)
    assert policy.info["source_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    if squash is not None:
        assert policy.action.squash == squash
    n = model.observation_space.shape[0]
    obs = (np.random.default_rng(0).normal(size=(300, n)) * 3).astype(np.float32)
    theirs, _ = model.predict(obs, deterministic=True)
    ours = policy.act(obs.astype(np.float64))
    np.testing.assert_array_equal(np.asarray(ours).reshape(theirs.shape), theirs)


def test_a_grid_given_for_a_raw_model_is_refused(tmp_path):
    _, path = _zip(tmp_path, sb3.DQN, "CartPole-v1", "dqn.zip")
    result = run(
        "import", "sb3", path, "--env", "CartPole-v1", "--granularity", "0.1",
        "--low", "-1,-1,-1,-1", "--high", "1,1,1,1", "--out", tmp_path / "x.pt",
    )  # fmt: skip
    assert result.exit_code != 0
    assert "reads the 4 raw observation values" in result.output


def test_import_certify_attack_report_end_to_end(tmp_path):
    _, path = _zip(tmp_path, sb3.DQN, "CartPole-v1", "dqn.zip", policy_kwargs={"net_arch": [8]})
    out = tmp_path / "dqn.pt"
    assert run("import", "sb3", path, "--env", "CartPole-v1", "--out", out).exit_code == 0
    assert isinstance(load(out), PlainPolicy)
    card = json.loads(run("inspect", out, "--json").stdout)
    assert card["kind"] == "plain" and card["grid"] is None
    states = tmp_path / "states.npy"
    np.save(states, np.random.default_rng(0).normal(size=(3, 4)) * 0.05)
    result = run("certify", out, "--states", states, "--json", "--eps", "0.01,0.1", "-q")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    per = doc["per_state"]
    upper = [float(v) for v in per["upper"]]
    assert doc["strategy"] == "plain" and doc["kind"] == "plain" and doc["exact"] is False
    assert not any(per["exact"])
    assert all(lo <= up for lo, up in zip(per["lower"], upper))
    assert sum(per["tight"]) == doc["summary"]["tight"]
    assert "lower bound" in doc["summary"]["interval"]
    assert "upper bound" in doc["summary"]["interval"]
    assert [a["eps"] for a in doc["summary"]["acr"]["at"]] == [0.01, 0.1]
    for grid_option in (["--strategy", "global"], ["--strategy", "local"]):
        refused = run("certify", out, "--states", states, *grid_option, "-q")
        assert refused.exit_code == 3
        assert "needs a policy with an abstraction layer" in refused.output
    attack = run("attack", out, "--pgd", "eps=0.05,steps=5", "--episodes", "1", "--json", "-q")
    assert attack.exit_code == 0, attack.output
    att = json.loads(attack.stdout)
    assert att["bpda"]["used"] is False and att["bpda"]["attacks"] == []
    assert att["consistency"]["ok"] and att["consistency"]["certificate_strategy"] == "plain"
    cell = run("attack", out, "--cell", "eps=0.05", "--episodes", "1", "-q")
    assert cell.exit_code == 3 and "--cell (the exact cell attack) needs a policy" in cell.output
    dims = run("report", out, "--dims", "0,1", "-q", "--out", tmp_path / "d")
    assert dims.exit_code == 3 and "--dims (maps of grid cells) needs a policy" in dims.output
    report = run("report", out, "--episodes", "1", "--eps", "0.05", "-q", "--out", tmp_path / "r")
    assert report.exit_code == 0, report.output
    md = (tmp_path / "r" / "report.md").read_text()
    assert "lower bound" in md and "upper bound" in md and "ACR@eps" in md
    assert "Maps were not drawn" in md
    assert "## 6. Model card" in md and "## 3. Model card" not in md  # numbered as for layers
    assert "exactly" not in md.split("## 3. Certification")[1].split("## 4.")[0]
