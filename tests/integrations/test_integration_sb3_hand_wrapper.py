"""An sb3 model trained through a hand-written abstraction wrapper, imported in one command.

The wrapper here is written the way a user writes one from the documentation, without any
sarob-audit code: cells counted as the float64 edges ``L + j g`` that are ``<= s``, features as
all lower bounds then all upper bounds, and a declared observation box of ``[L, U]`` for both
halves (looser than :class:`AbstractionWrapper`'s). The import must accept it and act exactly as
``model.predict`` does.
"""

from __future__ import annotations

import hashlib

import gymnasium
import numpy as np
import pytest
import torch
from integrations.probe_states import boundary_states
from typer.testing import CliRunner

from sarob_audit import load
from sarob_audit.cli.app import app
from sarob_audit.integrations import grid_from_cells
from sarob_audit.integrations.conformance import compare_observations

sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed")

runner = CliRunner()
LOW, HIGH, CELLS = np.array([-1.2, -0.07]), np.array([0.6, 0.07]), np.array([16, 16])


class HandWrapper(gymnasium.ObservationWrapper):
    """A user's own abstraction: the documented rule, written from scratch."""

    def __init__(self, env, low, high, cells, order="lowers-then-uppers"):
        super().__init__(env)
        self.low, self.g, self.cells = low, (high - low) / cells, cells
        self.order = order
        # the natural declaration: every feature lies in its dimension's [L, U]
        self.observation_space = gymnasium.spaces.Box(
            np.concatenate([low, low]).astype(np.float32),
            np.concatenate([high, high]).astype(np.float32),
            dtype=np.float32,
        )

    def observation(self, s):
        lows, highs = [], []
        for i, x in enumerate(np.asarray(s, dtype=np.float64)):
            edges = self.low[i] + np.arange(self.cells[i] + 1) * self.g[i]
            k = int(np.sum(edges[1:-1] <= x))  # interior edges at or below x
            lows.append(edges[k])
            highs.append(edges[k + 1])
        if self.order == "interleaved":
            return np.asarray([v for pair in zip(lows, highs) for v in pair], dtype=np.float32)
        return np.asarray(lows + highs, dtype=np.float32)


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def run(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


def train_dqn(env, path):
    model = sb3.DQN(
        "MlpPolicy",
        env,
        learning_starts=100,
        buffer_size=1000,
        seed=0,
        policy_kwargs=dict(net_arch=[32, 32]),
    )
    model.learn(300)
    model.save(path)
    return model


def test_hand_wrapper_with_a_looser_box_imports_in_one_command(tmp_path):
    env = HandWrapper(gymnasium.make("MountainCar-v0"), LOW, HIGH, CELLS)
    model = train_dqn(env, tmp_path / "hand.zip")
    out = tmp_path / "hand.pt"
    result = run(
        "import", "sb3", tmp_path / "hand.zip", "--env", "MountainCar-v0", "--cells", "16,16",
        "--out", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "note: observation bounds contain the grid's feature range" in result.stderr
    policy = load(out)
    assert policy.grid == grid_from_cells(LOW, HIGH, CELLS)

    rng = np.random.default_rng(0)
    span = HIGH - LOW
    states = np.concatenate(
        [
            boundary_states(policy.grid, rng, 400),
            rng.uniform(LOW - 0.05 * span, HIGH + 0.05 * span, (300, 2)),
        ]
    )
    assert compare_observations(env.observation, policy.grid).edges_disagreeing == 0
    feats = np.stack([env.observation(s) for s in states])
    assert np.array_equal(feats, policy.grid.features(policy.grid.cell_index(states)))
    want, _ = model.predict(feats, deterministic=True)
    assert len(np.unique(want)) >= 2  # the comparison sees more than one action
    assert np.array_equal(policy.act(states), want)

    digest = hashlib.sha256((tmp_path / "hand.zip").read_bytes()).hexdigest()
    assert policy.info["source_sha256"] == digest
    assert policy.info["observation_bounds"].startswith("contain")


def test_hand_wrapper_with_interleaved_features_is_refused(tmp_path):
    env = HandWrapper(gymnasium.make("MountainCar-v0"), LOW, HIGH, CELLS, order="interleaved")
    env.observation_space = gymnasium.spaces.Box(
        np.repeat(LOW, 2).astype(np.float32), np.repeat(HIGH, 2).astype(np.float32)
    )  # (lo_0, hi_0, lo_1, hi_1), each over its own dimension's bounds
    train_dqn(env, tmp_path / "mixed.zip")
    result = run(
        "import", "sb3", tmp_path / "mixed.zip", "--env", "MountainCar-v0", "--cells", "16",
        "--out", tmp_path / "x.pt",
    )  # fmt: skip
    assert result.exit_code == 3
    assert "observation 2 (the upper bound of grid dimension 0) is declared in [-0.07, 0.07]" in (
        result.output
    )
    assert "all lower bounds, then all upper bounds" in result.output
    assert not (tmp_path / "x.pt").exists()
