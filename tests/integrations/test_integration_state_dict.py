"""``import cleanrl``: torch state dicts of CleanRL's DQN and PPO networks, and their refusals.

The modules below have CleanRL's layout (``QNetwork.network`` of dqn.py, ``Agent.actor`` and
``Agent.critic`` of ppo.py), built here with torch; their state dicts are saved the way those
scripts save them and must import to policies that act exactly as the modules do.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import torch
from integrations.probe_states import boundary_states
from integrations.sb3_layout import FileMaker
from torch import nn
from typer.testing import CliRunner

from sarob_audit import load
from sarob_audit.cli.app import app
from sarob_audit.envs.defaults import default_grid
from sarob_audit.errors import CheckpointError, ConfigError
from sarob_audit.integrations.state_dict import import_state_dict

MC = "MountainCar-v0"
GRID = default_grid(MC)
runner = CliRunner()


class QNetwork(nn.Module):
    """CleanRL dqn.py's network, on the wrapper's 2n observations."""

    def __init__(self, n_in: int, n_actions: int) -> None:
        super().__init__()
        self.network = nn.Sequential(
            nn.Linear(n_in, 120), nn.ReLU(), nn.Linear(120, 84), nn.ReLU(), nn.Linear(84, n_actions)
        )

    def forward(self, x):
        return self.network(x)


class Actor(nn.Module):
    """CleanRL ddpg/td3_continuous_action.py's actor (narrower), with its two buffers."""

    def __init__(self, n_in: int, low, high) -> None:
        super().__init__()
        self.fc1 = nn.Linear(n_in, 32)
        self.fc2 = nn.Linear(32, 32)
        self.fc_mu = nn.Linear(32, len(low))
        low, high = np.asarray(low), np.asarray(high)
        self.register_buffer("action_scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, x):
        x = torch.relu(self.fc2(torch.relu(self.fc1(x))))
        return torch.tanh(self.fc_mu(x)) * self.action_scale + self.action_bias


class Agent(nn.Module):
    """CleanRL ppo.py's agent: a Tanh critic and a Tanh actor of 64 units."""

    def __init__(self, n_in: int, n_actions: int) -> None:
        super().__init__()
        self.critic = nn.Sequential(
            nn.Linear(n_in, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, 1)
        )
        self.actor = nn.Sequential(
            nn.Linear(n_in, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, n_actions)
        )


def run(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


def saved(module: nn.Module, path, scale: float = 3.0):
    torch.manual_seed(0)
    with torch.no_grad():  # spread the outputs so that every action occurs
        for p in module.parameters():
            p.normal_(0.0, scale)
    torch.save(module.state_dict(), path)
    return path


def probes(seed: int) -> np.ndarray:
    return boundary_states(GRID, np.random.default_rng(seed), 500)


def module_actions(net: nn.Module, states: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return net(torch.as_tensor(GRID.features(GRID.cell_index(states)))).argmax(1).numpy()


def test_cleanrl_dqn_state_dict_in_one_command(tmp_path):
    q = QNetwork(4, 3)
    path = saved(q, tmp_path / "dqn.cleanrl_model")
    out = tmp_path / "dqn.pt"
    result = run("import", "cleanrl", path, "--env", MC, "--hidden", "120,84", "--out", out)
    assert result.exit_code == 0, result.output
    assert "state dict (CleanRL dqn.py (QNetwork.network)) from" in result.stdout
    assert "network.{0,2,4}.* -> net.{0,2,4}.*" in result.stdout
    policy = load(out)
    states = probes(0)
    want = module_actions(q.network, states)
    assert len(np.unique(want)) >= 2  # the comparison sees more than one action
    assert np.array_equal(policy.act(states), want)
    assert policy.arch == {"type": "mlp", "sizes": [4, 120, 84, 3], "activation": "relu"}
    info = policy.info
    assert info["source_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert info["key_mapping"]["network.4.bias"] == "net.4.bias" and info["ignored_keys"] == []
    assert (
        "--hidden 120,84" in info["command"]
        and "relu of CleanRL dqn.py" in (info["activation_source"])
    )
    assert "note: observation bounds not checked" in result.stderr


def test_cleanrl_ppo_agent_takes_the_actor_and_ignores_the_critic(tmp_path):
    agent = Agent(4, 3)
    path = saved(agent, tmp_path / "ppo.cleanrl_model")
    policy = import_state_dict(path, MC)
    states = probes(1)
    want = module_actions(agent.actor, states)
    assert len(np.unique(want)) >= 2 and np.array_equal(policy.act(states), want)
    assert policy.arch["activation"] == "tanh" and policy.arch["sizes"] == [4, 64, 64, 3]
    assert policy.info["ignored_keys"][0] == "critic.0.bias"


def test_a_bare_sequential_needs_its_activation(tmp_path):
    seq = nn.Sequential(nn.Linear(4, 16), nn.ELU(), nn.Linear(16, 3))
    path = saved(seq, tmp_path / "seq.pt")
    with pytest.raises(ConfigError, match="does not record its activation .* pass --activation"):
        import_state_dict(path, MC)
    out = tmp_path / "seq_out.pt"
    result = run("import", "cleanrl", path, "--env", MC, "--activation", "elu", "--out", out)
    assert result.exit_code == 0, result.output
    states = probes(2)
    assert np.array_equal(load(out).act(states), module_actions(seq, states))


def test_state_dict_refusals(tmp_path):
    def refused(path, match, error=ConfigError, **kwargs):
        with pytest.raises(error, match=match) as info:
            import_state_dict(path, kwargs.pop("env", MC), **kwargs)
        assert "\n" not in str(info.value)

    q = saved(QNetwork(4, 3), tmp_path / "q.pt")
    refused(
        q, r"--hidden is \[64, 64\] but the tensors have hidden widths \[120, 84\]", hidden=[64, 64]
    )
    refused(
        q,
        "a Sequential network cannot act in MountainCarContinuous-v0's Box action space",
        env="MountainCarContinuous-v0",
    )
    refused(q, "has no linear layers under the prefix 'actor.'", prefix="actor")
    refused(q, "unknown activation 'swish'", activation="swish")
    raw = saved(QNetwork(2, 3), tmp_path / "raw.pt")
    refused(
        raw,
        "reads the 2 raw observation values, so it is imported as a plain policy",
        grid=default_grid(MC),
    )
    assert import_state_dict(raw, MC).kind == "plain"  # no grid: a plain policy
    two = tmp_path / "two.pt"
    torch.save({"a.0.weight": torch.zeros(3, 4), "a.0.bias": torch.zeros(3),
                "b.0.weight": torch.zeros(3, 4), "b.0.bias": torch.zeros(3)}, two)  # fmt: skip
    refused(two, r"cannot tell which network is the policy \(linear layers under 'a', 'b'\)")
    marker = tmp_path / "unpickled"
    evil = tmp_path / "evil.pt"
    torch.save({"network.0.weight": torch.zeros(3, 4), "x": FileMaker(marker)}, evil)
    refused(evil, r"holds pickled Python objects \(exec\)", error=CheckpointError)
    assert not marker.exists()
    refused(tmp_path / "absent.pt", "state dict not found", error=CheckpointError)
    listed = tmp_path / "listed.pt"
    torch.save([1, 2], listed)
    refused(listed, "not a state dict of named tensors .nor a tuple of them", error=CheckpointError)


def test_cleanrl_options_are_refused_for_sb3(tmp_path):
    result = run(
        "import",
        "sb3",
        tmp_path / "m.zip",
        "--env",
        MC,
        "--hidden",
        "64",
        "--out",
        tmp_path / "x.pt",
    )
    assert result.exit_code == 2 and "--hidden is for import cleanrl" in result.output


def test_cleanrl_ddpg_actor_from_the_saved_tuple(tmp_path):
    grid = default_grid("Pendulum-v1")
    actor = Actor(2 * grid.n, [-2.0], [2.0])
    torch.manual_seed(1)
    with torch.no_grad():
        for p in (actor.fc1.weight, actor.fc2.weight, actor.fc_mu.weight):
            p.normal_(0.0, 1.0)
    qf1 = nn.Sequential(nn.Linear(2 * grid.n + 1, 8), nn.ReLU(), nn.Linear(8, 1))
    path = tmp_path / "ddpg.cleanrl_model"
    torch.save((actor.state_dict(), qf1.state_dict()), path)  # as ddpg_continuous_action.py
    out = tmp_path / "ddpg.pt"
    result = run("import", "cleanrl", path, "--env", "Pendulum-v1", "--out", out)
    assert result.exit_code == 0, result.output
    assert "fc1.*, fc2.*, fc_mu.* -> net.{0,2,4}.*" in result.stdout
    policy = load(out)
    states = boundary_states(grid, np.random.default_rng(4), 500)
    with torch.no_grad():
        want = actor(torch.as_tensor(grid.features(grid.cell_index(states)))).numpy()
    assert want.min() < -1.0 and want.max() > 1.0  # the comparison spans the action range
    np.testing.assert_allclose(policy.act(states), want, rtol=0, atol=1e-6)
    info = policy.info
    assert info["read"] == "the first of 2 state dicts (the actor; critics left out)"
    assert (
        info["key_mapping"]["fc_mu.weight"] == "net.4.weight"
        and policy.arch["activation"] == "relu"
    )
    assert not policy.action.is_discrete and policy.action.low == (-2.0,)


def test_cleanrl_actor_refusals(tmp_path):
    grid = default_grid("Pendulum-v1")
    wrong = tmp_path / "wrong.pt"
    torch.save(Actor(2 * grid.n, [-1.0], [1.0]).state_dict(), wrong)
    with pytest.raises(
        ConfigError, match=r"the actor's action_scale is \[1\.0\] but .* give \[2\.0\]"
    ):
        import_state_dict(wrong, "Pendulum-v1")
    with pytest.raises(ConfigError, match="cannot act in MountainCar-v0's Discrete action space"):
        import_state_dict(saved(Actor(4, [-1.0], [1.0]), tmp_path / "a.pt"), MC)
