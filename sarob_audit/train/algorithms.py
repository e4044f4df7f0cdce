"""The training algorithms by name, their per-environment presets, and one entry point.

:class:`Algorithm` is the closed set the ``train`` command offers; :func:`build_config` turns a
:class:`TrainRequest` (the options every algorithm shares) into that algorithm's own config,
starting from a preset tuned for the environment where one exists; :func:`run` trains.

>>> cfg = build_config(TrainRequest("MountainCar-v0", Algorithm.DQN, steps=500))
>>> type(cfg).__name__, cfg.steps, cfg.robust.k
('DQNConfig', 500, 1.0)
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from sarob_audit.errors import ConfigError
from sarob_audit.progress import Progress
from sarob_audit.train import ddpg, dqn, dqn_image, ppo, sac
from sarob_audit.train.common import TrainResult
from sarob_audit.train.settings import Algorithm, RobustConfig

#: Hyperparameters tuned per environment (fields of the algorithm's config).
PRESETS: dict[Algorithm, dict[str, dict]] = {
    Algorithm.DQN: {
        "MountainCar-v0": dict(
            steps=120_000,
            learning_rate=4e-3,
            buffer_size=10_000,
            gamma=0.99,
            target_update=600,
            train_frequency=16,
            gradient_steps=8,
            exploration_fraction=0.2,
            exploration_repeat=20,
            epsilon_end=0.07,
            eval_every=5_000,
        ),
    },
    Algorithm.DDPG: {
        # InvertedPendulum: validation every 2,000 steps keeps the best actor (a balancing
        # policy can be unlearnt again between checks).
        "InvertedPendulum-v5": dict(
            steps=20_000, eval_every=2_000, eval_episodes=5, log_every=5_000, action_tau=0.5
        ),
        # Reacher, Hopper and Ant: TD3's published settings (learning rates 3e-4, batch 256,
        # a 1M replay buffer, 10k random steps first); actions within a tenth of their +-1
        # range of each other count as the same.
        **{
            env_id: dict(
                steps=steps,
                learning_rate=3e-4,
                critic_learning_rate=3e-4,
                batch_size=256,
                buffer_size=1_000_000,
                learning_starts=10_000,
                eval_every=every,
                eval_episodes=5,
                log_every=10_000,
                action_tau=0.2,
            )
            for env_id, steps, every in (
                ("Reacher-v5", 200_000, 10_000),
                ("Hopper-v5", 1_000_000, 20_000),
                ("Ant-v5", 1_000_000, 20_000),
            )
        },
    },
    Algorithm.PPO: {
        # PPOConfig's defaults are tuned on CartPole; 50k steps is enough for it.
        "CartPole-v1": dict(steps=50_000),
        "Pendulum-v1": dict(
            steps=60_000,
            num_steps=2_048,
            num_minibatches=32,
            update_epochs=10,
            learning_rate=1e-3,
            reward_scale=0.1,
            log_every=10_000,
        ),
        # The settings of the bundled B1 pair: DDPG and SAC stay safe but never reach the goal.
        "sarob_audit/B1-v0": dict(steps=200_000, learning_rate=1e-3, action_tau=0.1),
    },
}

_CONFIGS = {
    Algorithm.DQN: dqn.DQNConfig,
    Algorithm.PPO: ppo.PPOConfig,
    Algorithm.DDPG: ddpg.DDPGConfig,
    Algorithm.SAC: sac.SACConfig,
}
_TRAINERS = {
    Algorithm.DQN: dqn.train,
    Algorithm.PPO: ppo.train,
    Algorithm.DDPG: ddpg.train,
    Algorithm.SAC: sac.train,
}


@dataclass(frozen=True)
class TrainRequest:
    """The options every algorithm shares; ``None`` keeps the preset or default."""

    env_id: str
    """The gymnasium id to train on."""
    algo: Algorithm
    """Which algorithm trains."""
    steps: int | None = None
    """Environment steps."""
    granularity: tuple[float, ...] | None = None
    """Grid cell widths (one per dimension, or one for all)."""
    low: tuple[float, ...] | None = None
    """Grid lower bounds (with ``high``: any registered ``Box`` environment)."""
    high: tuple[float, ...] | None = None
    """Grid upper bounds."""
    cells: tuple[int, ...] | None = None
    """Cells per dimension instead of ``granularity``."""
    hidden: tuple[int, ...] | None = None
    """Hidden layer widths."""
    learning_rate: float | None = None
    """Optimiser step size."""
    action_tau: float | None = None
    """Continuous actions: certificates treat actions within this l_inf distance as the same."""
    exploring_starts: float | None = None
    """DDPG and SAC: share of training episodes that start anywhere in the observation box."""
    exploration: float | None = None
    """DQN: share of the steps over which epsilon decays from 1 to its final value."""
    n_step: int | None = None
    """Image DQN: rewards summed in each TD target before bootstrapping."""
    robust: RobustConfig = field(default_factory=RobustConfig)
    """The certificate-guided term (``k = 1``: nominal)."""
    td3: bool = False
    """DDPG: TD3's twin critics, delayed actor updates and target policy smoothing."""
    plain: bool = False
    """DDPG: no abstraction layer; the networks read the raw observation."""


def preset(algo: Algorithm, env_id: str) -> dict:
    """The tuned hyperparameters of ``algo`` on ``env_id`` (empty when there are none)."""
    return dict(PRESETS.get(algo, {}).get(env_id, {}))


def build_config(request: TrainRequest):
    """The algorithm's config: defaults, then the environment preset, then the request."""
    algo = Algorithm(request.algo)
    if dqn_image.is_image_env(request.env_id):
        return _image_config(request, algo)
    fields = {"env_id": request.env_id, **preset(algo, request.env_id)}
    for name in (
        "steps",
        "granularity",
        "low",
        "high",
        "cells",
        "hidden",
        "learning_rate",
        "action_tau",
        "exploring_starts",
    ):
        value = getattr(request, name)
        if value is not None:
            fields[name] = value
    if "action_tau" in fields and "action_tau" not in _CONFIGS[algo].__dataclass_fields__:
        raise ConfigError(
            f"--action-tau applies to continuous actions, but {algo.value} has discrete actions"
        )
    if (
        "exploring_starts" in fields
        and "exploring_starts" not in _CONFIGS[algo].__dataclass_fields__
    ):
        raise ConfigError(f"--exploring-starts applies to ddpg and sac, not to {algo.value}")
    if request.n_step is not None:
        raise ConfigError("--n-step applies to image environments (the CNN DQN)")
    if request.exploration is not None:
        if "exploration_fraction" not in _CONFIGS[algo].__dataclass_fields__:
            raise ConfigError(f"--exploration applies to dqn, not to {algo.value}")
        fields["exploration_fraction"] = request.exploration
    if request.granularity is not None and len(request.granularity) == 1:
        fields["granularity"] = request.granularity[0]  # one width for every dimension
    for flag, given in (("--td3", request.td3), ("--plain", request.plain)):
        if given and algo is not Algorithm.DDPG:
            raise ConfigError(f"{flag} applies to ddpg, not to {algo.value}")
    if request.plain:
        fields["plain"] = True
    try:
        config = _CONFIGS[algo](**fields)
    except TypeError as exc:
        raise ConfigError(f"invalid {algo.value} options: {exc}") from None
    if request.td3:
        config = config.as_td3()
    config = replace(config, robust=request.robust).validate()
    config.grid  # noqa: B018 -- a grid that cannot be built is refused before training
    return config


def _image_config(request: TrainRequest, algo: Algorithm) -> dqn_image.ImageDQNConfig:
    """Image environments train a CNN DQN (:mod:`sarob_audit.train.dqn_image`)."""
    if algo is not Algorithm.DQN:
        raise ConfigError(f"image environments train with dqn, not {algo.value}")
    for name, flag in (
        ("hidden", "--hidden"),
        ("action_tau", "--action-tau"),
        ("exploring_starts", "--exploring-starts"),
    ):
        if getattr(request, name) is not None:
            raise ConfigError(f"{flag} does not apply to image environments (a CNN DQN)")
    fields: dict = {"env_id": request.env_id}
    if request.steps is not None:
        fields["steps"] = request.steps
    if request.learning_rate is not None:
        fields["learning_rate"] = request.learning_rate
    if request.exploration is not None:
        fields["exploration_fraction"] = request.exploration
    if request.n_step is not None:
        fields["n_step"] = request.n_step
    if request.granularity is not None:
        if len(set(request.granularity)) != 1:
            raise ConfigError("image environments take one granularity (pixel levels per cell)")
        fields["granularity"] = float(request.granularity[0])
    return replace(dqn_image.ImageDQNConfig(**fields), robust=request.robust).validate()


def run(config, *, seed: int, progress: Progress | None = None) -> TrainResult:
    """Train with the algorithm that ``config`` belongs to."""
    if isinstance(config, dqn_image.ImageDQNConfig):
        return dqn_image.train(config, seed=seed, progress=progress)
    for algo, cls in _CONFIGS.items():
        if isinstance(config, cls):
            return _TRAINERS[algo](config, seed=seed, progress=progress)
    raise ConfigError(f"no trainer for a {type(config).__name__}")
