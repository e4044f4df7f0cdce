"""What a trained checkpoint records about how it was made, and a standard evaluation.

:func:`provenance` builds the JSON-safe dict stored as ``policy.info``: the command, seed,
algorithm, step budget, robust settings, the full resolved config, library versions and the
final training metrics. :func:`evaluate` measures a policy the way the bundled models are
judged: mean return over seeded greedy episodes and the median exact l_inf certificate over
the states those episodes visit.
"""

from __future__ import annotations

import dataclasses
import enum
import platform

import numpy as np
import torch

from sarob_audit.certify.certificate import certify, resolve_strategy
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.core.policy import is_plain
from sarob_audit.core.threat import Norm, ThreatModel
from sarob_audit.serialize import library_versions
from sarob_audit.train.common import TrainResult


def _jsonable(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)
    return value


#: Where a grid is too large to sweep, the evaluation certifies at most this many of the
#: visited states (evenly spaced, the first and the last included) with the local strategy;
#: otherwise it certifies every visited state.
EVALUATED_STATES = 100


def evaluated_states(states: np.ndarray, sweepable: bool) -> np.ndarray:
    """The visited states an evaluation certifies: all of them, or an even sample."""
    if sweepable or len(states) <= EVALUATED_STATES:
        return states
    return states[np.linspace(0, len(states) - 1, EVALUATED_STATES).round().astype(int)]


def evaluation_strategy(policy) -> Strategy:
    """``auto`` where the grid sweeps, ``local`` where it does not, ``plain`` without a layer:
    fixed here, so that a recorded evaluation does not move with what ``auto`` picks."""
    if is_plain(policy):
        return Strategy.PLAIN
    return (
        Strategy.AUTO
        if resolve_strategy(policy.grid, Strategy.AUTO) is Strategy.GLOBAL
        else (Strategy.LOCAL)
    )


def evaluate(policy, env_id: str, *, episodes: int = 20, seed: int = 0) -> dict:
    """Mean return over seeded greedy episodes and certificates of the visited states.

    Episode ``i`` is reset with ``seed + i``; certificates are l_inf with unit weights, exact
    where the grid sweeps; elsewhere (and for a policy without a layer) they are lower bounds
    of :data:`EVALUATED_STATES` evenly spaced states, and ``exact_share`` says how many are exact.
    """
    from sarob_audit.envs.rollout import collect_states

    roll = collect_states(policy, env_id, episodes=episodes, seed=seed)
    strategy = evaluation_strategy(policy)
    states = evaluated_states(roll.states, strategy is Strategy.AUTO)
    threat = ThreatModel.for_policy(policy, Norm.INF)
    certs = certify(policy, states, threat, CertifyOptions(strategy))
    radius = certs.radius
    record = {
        "episodes": episodes,
        "seed": seed,
        "mean_return": roll.mean_return,
        "std_return": roll.std_return,
        "states": int(len(roll.states)),
        "norm": Norm.INF.value,
        "weights": "unit",
        "median_certificate": _jsonable(float(np.median(radius))),
        "mean_certificate": _jsonable(float(np.mean(radius))),
    }
    if strategy is not Strategy.AUTO:
        record |= {
            "strategy": strategy.value,
            "certified_states": int(len(states)),
            "exact_share": float(np.mean(certs.exact)),
            "certified_radius": [_jsonable(float(r)) for r in radius],
        }
    return record


def provenance(
    *,
    command: str,
    config,
    result: TrainResult,
    evaluation: dict | None = None,
) -> dict:
    """The ``policy.info`` dict of a freshly trained checkpoint."""
    info = {
        "trained_by": "sarob-audit train",
        "command": command,
        "algo": result.algo,
        "env_id": config.env_id,
        "seed": result.seed,
        "steps": result.steps,
        "robust_k": config.robust.k,
        "robust": _jsonable(config.robust),
        "config": _jsonable(config),
        "versions": library_versions(),
        # A seeded run repeats to the bit only where float kernels round alike: same CPU kind.
        "cpu": {
            "machine": platform.machine(),
            "torch_capability": torch.backends.cpu.get_cpu_capability(),
        },
        "training_seconds": round(result.seconds, 2),
        "final_metrics": result.final,
        "selected_step": result.selected_step,
        "validation_returns": [[step, value] for step, value in result.validation],
    }
    if result.state_std is not None:
        info["state_std"] = state_std_entry(
            result.state_std,
            result.state_count,
            "training rollouts: every state the training episodes visited, exploration included",
        )
    if evaluation is not None:
        info["evaluation"] = evaluation
    return info


def state_std_entry(std, count: int, source: str) -> dict:
    """The ``policy.info["state_std"]`` entry that ``--weights std`` reads."""
    return {"values": [float(v) for v in std], "states": int(count), "source": source}
