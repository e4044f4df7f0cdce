"""One robust term for every algorithm: for DQN, PPO (discrete and continuous), DDPG and SAC,
the certificate-guided term changes the gradient of the trained network when k < 1, leaves the
nominal gradient bit for bit untouched when k = 1, and is ``robust.robust_loss`` itself."""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from sarob_audit.train import ddpg, dqn, ppo, robust, sac
from sarob_audit.train.robust import CertificateGuide

K = 0.5


@dataclass
class Case:
    """One trainer's loss on a fixed batch, with or without the robust pairs."""

    params: list[torch.nn.Parameter]
    """The parameters the robust term is meant to move (Q network or actor)."""
    loss: Callable
    """``loss(config, with_pairs) -> (loss, nominal, surrogate)``."""
    config: object
    n_pairs: int


def _rough(net: torch.nn.Sequential) -> None:
    with torch.no_grad():
        net[1].weight.mul_(8.0)  # many action boundaries, so neighbouring cells differ


def _states(grid, count, rng):
    return rng.uniform(grid.low_array, grid.high_array, size=(count, grid.n))


def _pairs(policy, config, states):
    guide = CertificateGuide(policy, config.robust)
    cells = policy.grid.cell_index(states)
    pairs = guide.targets(states, cells)
    return pairs, guide.cell_features(pairs.cells)


def _replay(buffer_cls, grid, states, rng, actions, *extra_args):
    buf = buffer_cls(len(states), grid.n, *extra_args)
    for s, a in zip(states, actions):
        cell = grid.cell_index(s)[0]
        nxt = grid.cell_index(_states(grid, 1, rng))
        buf.add(s, cell, grid.features(cell[None])[0], a, -1.0, grid.features(nxt)[0], False)
    return buf.batch(np.arange(len(states)))


def dqn_case(k: float) -> Case:
    config = dqn.DQNConfig(env_id="MountainCar-v0").with_robust(k=k, target_radius=0.02)
    policy = dqn.make_policy(config, seed=0)
    _rough(policy.net)
    target = policy.clone().net
    rng = np.random.default_rng(0)
    states = _states(policy.grid, 64, rng)
    batch = _replay(dqn.ReplayBuffer, policy.grid, states, rng, rng.integers(0, 3, 64))
    pairs, px = _pairs(policy, config, states)
    pa = torch.from_numpy(pairs.state_actions)

    def loss(cfg, with_pairs):
        args = (px, pa) if with_pairs else ()
        return dqn.dqn_loss(policy.net, target, batch, cfg, policy.action, *args)

    return Case(list(policy.net.parameters()), loss, config, len(pairs))


def _ppo_case(k: float, env_id: str, radius: float, **changes) -> Case:
    config = ppo.PPOConfig(env_id=env_id, **changes).with_robust(k=k, target_radius=radius)
    policy, nets = ppo.make_networks(config, seed=0)
    _rough(nets.actor)
    with torch.no_grad():
        nets.actor[-1].weight.mul_(100.0)  # undo PPO's small initial output layer
    rng = np.random.default_rng(1)
    states = _states(policy.grid, 64, rng)
    x = torch.from_numpy(policy.grid.features(policy.grid.cell_index(states)))
    with torch.no_grad():
        dist = nets.distribution(nets.actor(x))
        actions = dist.sample()
        logprobs = nets.log_prob(dist, actions) - 0.05  # ratios of about 1.05, some clipped
    batch = ppo.Batch(
        x=x,
        actions=actions,
        logprobs=logprobs,
        advantages=torch.from_numpy(rng.normal(size=64).astype(np.float32)),
        returns=torch.zeros(64),
    )
    pairs, px = _pairs(policy, config, states)
    pt = pairs.state_actions if policy.action.is_discrete else pairs.rows
    pt = torch.from_numpy(pt)

    def loss(cfg, with_pairs):
        args = (px, pt) if with_pairs else ()
        return ppo.actor_loss(nets, batch, cfg, *args)[:3]

    return Case(nets.actor_parameters(), loss, config, len(pairs))


def ppo_discrete_case(k: float) -> Case:
    return _ppo_case(k, "CartPole-v1", 0.05)


def ppo_continuous_case(k: float) -> Case:
    return _ppo_case(k, "sarob_audit/B1-v0", 0.15, action_tau=0.01)


def ddpg_case(k: float) -> Case:
    config = ddpg.DDPGConfig(env_id="sarob_audit/B1-v0", action_tau=0.05)
    config = config.with_robust(k=k, target_radius=0.15)
    policy, nets = ddpg.make_networks(config, seed=0)
    _rough(nets.actor)
    rng = np.random.default_rng(2)
    states = _states(policy.grid, 64, rng)
    batch = _replay(ddpg.ReplayBuffer, policy.grid, states, rng, rng.uniform(-1, 1, (64, 1)), 1)
    pairs, px = _pairs(policy, config, states)
    rows = torch.from_numpy(pairs.rows)

    def loss(cfg, with_pairs):
        return ddpg.actor_loss(nets, batch, cfg, *((px, rows) if with_pairs else ()))

    return Case(list(nets.actor.parameters()), loss, config, len(pairs))


def sac_case(k: float) -> Case:
    config = sac.SACConfig(env_id="sarob_audit/B1-v0", action_tau=0.05)
    config = config.with_robust(k=k, target_radius=0.15)
    policy, nets = sac.make_networks(config, seed=0)
    _rough(nets.actor)
    rng = np.random.default_rng(3)
    states = _states(policy.grid, 64, rng)
    batch = _replay(ddpg.ReplayBuffer, policy.grid, states, rng, rng.uniform(-1, 1, (64, 1)), 1)
    pairs, px = _pairs(policy, config, states)
    rows = torch.from_numpy(pairs.rows)

    def loss(cfg, with_pairs):
        noise = torch.Generator().manual_seed(7)  # the same action samples on every call
        args = (px, rows) if with_pairs else ()
        return sac.actor_loss(nets, batch, cfg, noise, *args)[:3]

    return Case(list(nets.actor.parameters()), loss, config, len(pairs))


CASES = {
    "dqn": dqn_case,
    "ppo-discrete": ppo_discrete_case,
    "ppo-continuous": ppo_continuous_case,
    "ddpg": ddpg_case,
    "sac": sac_case,
}


def _grads(params, loss) -> torch.Tensor:
    for p in params:
        p.grad = None
    loss.backward()
    return torch.cat(
        [
            (p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1).clone()
            for p in params
        ]
    )


@pytest.mark.parametrize("name", CASES)
def test_robust_term_changes_the_gradient_when_k_below_one(name):
    case = CASES[name](K)
    assert case.n_pairs > 0, "the rough network should have differing neighbours"
    loss, nominal, surrogate = case.loss(case.config, True)
    assert surrogate is not None and surrogate.item() > 0
    g = _grads(case.params, loss)
    g_nominal = _grads(case.params, case.loss(case.config, False)[0])  # no pairs: nominal alone
    g_surrogate = _grads(case.params, case.loss(case.config, True)[2])
    assert g_surrogate.abs().max() > 0
    assert not torch.allclose(g, K * g_nominal)
    # Eq. 5 exactly: k * nominal + (1 - k) * surrogate.
    torch.testing.assert_close(g, K * g_nominal + (1 - K) * g_surrogate, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", CASES)
def test_k_one_leaves_the_nominal_gradient_untouched(name):
    case = CASES[name](1.0)
    assert case.n_pairs > 0
    loss, nominal, surrogate = case.loss(case.config, True)  # pairs offered, but k = 1
    assert surrogate is None and loss is nominal
    plain = case.loss(case.config, False)[0]
    assert torch.equal(loss.detach(), plain.detach())
    assert torch.equal(_grads(case.params, loss), _grads(case.params, plain))


TINY = {
    "dqn": (
        dqn,
        dqn.DQNConfig(
            env_id="MountainCar-v0", steps=120, learning_starts=40, batch_size=16, log_every=120
        ),
    ),
    "ppo": (ppo, ppo.PPOConfig(env_id="CartPole-v1", steps=128, num_steps=64, log_every=128)),
    "ddpg": (
        ddpg,
        ddpg.DDPGConfig(
            env_id="sarob_audit/B1-v0", steps=100, learning_starts=40, batch_size=16, log_every=100
        ),
    ),
    "sac": (
        sac,
        sac.SACConfig(
            env_id="sarob_audit/B1-v0", steps=100, learning_starts=40, batch_size=16, log_every=100
        ),
    ),
}


@pytest.mark.parametrize("name", TINY)
def test_every_trainer_calls_the_one_robust_loss(name, monkeypatch):
    module, config = TINY[name]
    assert module.robust_loss is robust.robust_loss  # the shared function, not a copy
    calls = []

    def counting(*args, **kwargs):
        calls.append(1)
        return robust.robust_loss(*args, **kwargs)

    monkeypatch.setattr(module, "robust_loss", counting)
    module.train(config, seed=0)  # nominal: never called
    assert calls == []
    module.train(config.with_robust(k=0.5, target_radius=0.05), seed=0)
    assert len(calls) > 0
