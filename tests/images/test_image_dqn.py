"""The CNN DQN: the frame-once replay buffer reproduces every observation; training runs."""

import dataclasses

import gymnasium
import numpy as np
import pytest
from gymnasium.wrappers import FrameStackObservation

from sarob_audit.core.image import ImageGrid
from sarob_audit.errors import ConfigError
from sarob_audit.train.algorithms import Algorithm, TrainRequest, build_config
from sarob_audit.train.dqn_image import FrameReplay, ImageDQNConfig, edge_pairs, train
from sarob_audit.train.settings import RobustConfig


class Flicker(gymnasium.Env):
    """Random 6x5 frames, episodes of 2 to 6 steps (short episodes stress the pointers)."""

    observation_space = gymnasium.spaces.Box(0, 255, (6, 5), dtype=np.uint8)
    action_space = gymnasium.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.n = 0, int(self.np_random.integers(2, 7))
        return self.np_random.integers(0, 256, (6, 5), dtype=np.uint8), {}

    def step(self, action):
        self.t += 1
        obs = self.np_random.integers(0, 256, (6, 5), dtype=np.uint8)
        return obs, float(action), self.t >= self.n, False, {}


def test_frames_stored_once_reproduce_every_transition():
    env = FrameStackObservation(Flicker(), stack_size=4)
    buf = FrameReplay(50, (4, 6, 5))
    truth = []
    obs, _ = env.reset(seed=0)
    buf.start(obs)
    for t in range(200):
        nxt, r, term, trunc, _ = env.step(t % 2)
        buf.add(t % 2, r, nxt, term)
        truth.append((obs.copy(), t % 2, nxt.copy(), term))
        obs = nxt
        if term:
            obs, _ = env.reset()
            buf.start(obs)
    live = truth[-50:]
    for j in range(50):
        i = (buf.pos + j) % 50  # oldest first
        o, a, o2, d = live[j]
        if buf.obs_ptr[i].min() < buf.pushed - buf.n_frames:
            continue  # overwritten: sample() never returns it
        assert (buf._gather(buf.obs_ptr[i][None])[0] == o).all()
        assert (buf._gather(buf.next_ptr[i][None])[0] == o2).all()
        assert buf.actions[i] == a and buf.dones[i] == d
    o, a, r, o2, d, disc = buf.sample(64, np.random.default_rng(0))
    assert (disc == 1.0).all()  # one step, gamma 1
    assert o.shape == (64, 4, 6, 5) and o.dtype == np.uint8
    # one frame per step (plus resets), not 2 x 4 per transition
    assert buf.frames.shape[0] < 2 * buf.capacity


class Truncating(Flicker):
    """Flicker whose episodes are sometimes truncated instead of done."""

    def step(self, action):
        obs, reward, done, _, info = super().step(action)
        cut = done and self.n % 2 == 0
        return obs, reward + self.t, done and not cut, cut, info


@pytest.mark.parametrize("n_step", [1, 3, 7])
def test_n_step_returns_match_a_direct_sum_over_the_stored_episodes(n_step):
    gamma, cap = 0.9, 40
    env = FrameStackObservation(Truncating(), stack_size=2)
    buf = FrameReplay(cap, (2, 6, 5))
    steps = []  # (obs, reward, next_obs, done, truncated) in time order
    obs, _ = env.reset(seed=1)
    buf.start(obs)
    for t in range(cap + 17):  # the ring wraps
        nxt, r, term, trunc, _ = env.step(t % 2)
        buf.add(t % 2, r, nxt, term, end=trunc)
        steps.append((obs.copy(), r, nxt.copy(), term, trunc))
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
            buf.start(obs)
    live = steps[-cap:]
    rng = np.random.default_rng(2)
    idx = np.random.default_rng(2).integers(0, buf.size, size=200)
    o, _, ret, o2, d, disc = buf.sample(200, rng, n_step, gamma)
    checked = 0
    for row, i in enumerate(idx):
        if buf.obs_ptr[i].min() < buf.pushed - buf.n_frames:
            continue  # resampled
        t = (i - buf.pos) % cap  # position in time order among the live transitions
        want, m = 0.0, 0
        for s in live[t : t + n_step]:
            want += gamma**m * s[1]
            m += 1
            if s[3] or s[4]:
                break
        last = live[t + m - 1]
        assert (o[row] == live[t][0]).all()
        assert ret[row] == pytest.approx(want, rel=1e-6)
        assert disc[row] == pytest.approx(gamma**m)
        assert (o2[row] == last[2]).all() and d[row] == float(last[3])
        checked += 1
    assert checked > 100


def test_image_dqn_config_defaults_to_huber_and_refuses_bad_n_step():
    from sarob_audit.train.dqn import TDLoss

    assert ImageDQNConfig().td_loss is TDLoss.HUBER
    with pytest.raises(ConfigError, match="n_step must be at least 1"):
        ImageDQNConfig(n_step=0).validate()
    cfg = build_config(TrainRequest("sarob_audit/Pixels-v0", Algorithm.DQN, n_step=3))
    assert cfg.n_step == 3
    with pytest.raises(ConfigError, match="--n-step applies to image environments"):
        build_config(TrainRequest("MountainCar-v0", Algorithm.DQN, n_step=3))


def test_edge_pairs_move_only_near_pixels_by_one_cell():
    grid = ImageGrid((1, 2, 2), 0, 256, 8)
    frames = np.array([[[[9.0, 13.0], [15.5, 0.0]]]])
    cells = edge_pairs(grid, frames, 2.0, np.random.default_rng(0))
    k = grid.cell_index(frames)
    assert cells[0].tolist() == [[[0, 1], [2, 0]]]  # 9 -> cell 0, 13 stays, 15.5 -> 2, 0 stays
    assert (np.abs(cells - k) <= 1).all()


@pytest.mark.parametrize("k", [1.0, 0.5])
def test_training_runs_nominal_and_robust(k):
    cfg = ImageDQNConfig(
        steps=160,
        learning_starts=60,
        buffer_size=200,
        log_every=80,
        robust_pixels=5.0,
        robust=RobustConfig(k=k),
    )
    result = train(cfg, seed=0)
    assert result.policy.grid.is_image and len(result.history) == 2
    assert np.isfinite(result.history[-1].loss_nominal)
    assert (result.history[-1].robust_pairs > 0) == (k < 1)


def test_build_config_picks_the_cnn_dqn():
    cfg = build_config(TrainRequest("sarob_audit/Pixels-v0", Algorithm.DQN, steps=10))
    assert isinstance(cfg, ImageDQNConfig)
    from sarob_audit.errors import ConfigError

    with pytest.raises(ConfigError, match="--hidden"):
        build_config(TrainRequest("sarob_audit/Pixels-v0", Algorithm.DQN, hidden=(4,)))


def test_exploration_option_sets_the_epsilon_decay_share_and_only_for_dqn():
    config = build_config(TrainRequest("sarob_audit/Pixels-v0", Algorithm.DQN, exploration=0.5))
    assert config.exploration_fraction == 0.5
    vector = build_config(TrainRequest("MountainCar-v0", Algorithm.DQN, exploration=0.4))
    assert vector.exploration_fraction == 0.4
    with pytest.raises(ConfigError, match="--exploration applies to dqn, not to ddpg"):
        build_config(TrainRequest("Pendulum-v1", Algorithm.DDPG, exploration=0.4))


def test_validation_games_keep_the_best_weights():
    cfg = ImageDQNConfig(
        steps=160, learning_starts=40, buffer_size=200, log_every=80, eval_every=80, eval_episodes=1
    )
    result = train(cfg, seed=0)
    assert [step for step, _ in result.validation] == [80, 160]
    assert result.selected_step in (80, 160)
    late = train(dataclasses.replace(cfg, learning_starts=100), seed=0)
    assert [step for step, _ in late.validation] == [160]  # not the untrained network at 80
    # the kept weights score what validation recorded for their step
    from sarob_audit.train.common import validation_return

    kept = dict(result.validation)[result.selected_step]
    assert validation_return(result.policy, cfg) == kept
