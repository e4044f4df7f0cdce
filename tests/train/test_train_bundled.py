"""Bundled trained checkpoints: each loads safely, records the exact command in
scripts/train_bundled.sh that made it, with its seed and step budget, and records the
evaluation that the current code measures."""

import shlex
from pathlib import Path

import numpy as np
import pytest

from sarob_audit import load
from sarob_audit.core.policy import is_image
from sarob_audit.core.threat import ThreatModel
from sarob_audit.models import DEFAULT_MODEL, bundled_models

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "train_bundled.sh"


def script_commands() -> dict[str, str]:
    """``{model name: command line}`` for every ``sarob-audit train`` line of the script."""
    out = {}
    for line in SCRIPT.read_text().splitlines():
        line = line.strip()
        if line.startswith("sarob-audit train "):
            words = shlex.split(line)
            path = Path(words[words.index("--out") + 1])
            out[path.stem] = shlex.join(words)
    return out


def test_script_builds_the_default_model_and_pairs_share_seed_and_budget():
    commands = script_commands()
    assert DEFAULT_MODEL in commands
    for name, line in commands.items():
        if name.endswith("-robust"):
            twin = commands[name.removesuffix("-robust") + "-nominal"]

            def option(cmd, flag):
                words = shlex.split(cmd)
                return words[words.index(flag) + 1] if flag in words else None

            for flag in ("--env", "--algo", "--seed", "--steps", "--granularity", "--cells"):
                assert option(line, flag) == option(twin, flag), (name, flag)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(script_commands()))
def test_bundled_model_records_its_command(name):
    models = bundled_models()
    assert name in models, f"{name}.pt is missing: run scripts/train_bundled.sh"
    policy = load(models[name])
    info = policy.info
    command = script_commands()[name]
    assert info["command"] == command
    words = shlex.split(command)
    assert info["seed"] == int(words[words.index("--seed") + 1])
    assert info["steps"] == int(words[words.index("--steps") + 1])
    assert policy.env_id == words[words.index("--env") + 1]
    assert {"torch", "gymnasium", "numpy", "sarob-audit"} <= set(info["versions"])
    # a Nature CNN (1.7M float32 weights) is 6.7 MB; the MLPs stay under 1 MB
    limit = 8_000_000 if is_image(policy) else 1_000_000
    assert models[name].stat().st_size < limit


#: How far a continuous-action model's evaluation may move between machines. torch's float32
#: kernels differ in the last bits between CPUs (AVX2 against AVX-512), and a rollout carries
#: such differences forward: the Pendulum swing-up amplifies them most (on an AVX2 machine the
#: nominal model's recorded -139.111 / 0.02973 measured -139.068 / 0.03227). Discrete-action
#: models act on argmax, which the last bits do not move, and must match to the digit.
CROSS_MACHINE = {"return": 1e-2, "certificate": 0.15}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(script_commands()))
def test_recorded_evaluation_is_what_the_current_code_measures(name):
    """The evaluation a checkpoint records (sarob-audit inspect) is today's greedy episodes."""
    from sarob_audit.certify.certificate import action_table, certify
    from sarob_audit.certify.strategy import CertifyOptions
    from sarob_audit.envs.rollout import collect_states
    from sarob_audit.train.provenance import evaluated_states

    policy = load(bundled_models()[name])
    recorded = policy.info["evaluation"]
    if is_image(policy):  # an Atari model
        _check_image_evaluation(policy, recorded)
        return
    strategy = recorded.get("strategy")  # recorded where the grid does not sweep
    table = action_table(policy) if strategy is None else None
    roll = collect_states(
        policy, policy.env_id, episodes=recorded["episodes"], seed=recorded["seed"], table=table
    )
    # The evaluation was measured with the weights it records (unit), not the checkpoint's
    # default threat model (range weights), which only the commands fall back on.
    assert recorded["weights"] == "unit"
    threat = ThreatModel.for_policy(policy, recorded["norm"], recorded["weights"])
    exact = policy.action.is_discrete
    rel_return = 1e-12 if exact else CROSS_MACHINE["return"]
    rel_cert = 1e-12 if exact else CROSS_MACHINE["certificate"]
    if strategy is None:
        radius = certify(policy, roll.states, threat, table=table).radius
    else:  # a search per state: the first few of the recorded sample are recomputed
        states = evaluated_states(roll.states, sweepable=False)
        assert recorded["certified_states"] == len(states)
        few = certify(policy, states[:5], threat, CertifyOptions(strategy)).radius
        assert recorded["certified_radius"][:5] == pytest.approx(list(few), rel=rel_cert)
        radius = np.asarray(recorded["certified_radius"], dtype=float)
    assert recorded["states"] == len(roll.states)
    assert recorded["mean_return"] == pytest.approx(roll.mean_return, rel=rel_return)
    assert recorded["median_certificate"] == pytest.approx(float(np.median(radius)), rel=rel_cert)


def test_training_b1_with_defaults_is_the_bundled_nominal_run():
    """B1's default algorithm and preset are the bundled pair's: `train --env sarob_audit/B1-v0`
    with nothing else trains what `b1-ppo-nominal` records."""
    from sarob_audit.cli.train_cmd import _default_algo
    from sarob_audit.train.algorithms import TrainRequest, build_config
    from sarob_audit.train.provenance import _jsonable

    env = "sarob_audit/B1-v0"
    config = build_config(TrainRequest(env, _default_algo(env)))
    recorded = load(bundled_models()["b1-ppo-nominal"]).info["config"]
    # The bundled runs predate the explicit-bounds fields (low, high, cells), all None here,
    fresh = _jsonable(config)
    assert all(fresh.pop(k) is None for k in ("low", "high", "cells"))
    assert fresh["robust"].pop("pair_states") == 0  # and the robust term's pair_states (0: all)
    assert fresh == recorded


@pytest.mark.parametrize("name", sorted(script_commands()))
def test_bundled_models_default_to_range_weights(name):
    threat = load(bundled_models()[name]).default_threat
    assert threat is not None and threat.to_dict() == {"norm": "inf", "weights": "range"}


def _check_image_evaluation(policy, recorded):
    """An Atari model's evaluation: 20 whole games take minutes, so the first game is replayed
    and the first of the certified frames (that game's first frame) certified again."""
    from sarob_audit.certify.image import certify_frames
    from sarob_audit.envs.atari import make_image_env

    assert recorded["weights"] == "pixel units" and len(recorded["returns"]) == recorded["episodes"]
    assert recorded["mean_return"] == pytest.approx(float(np.mean(recorded["returns"])), rel=1e-12)
    assert recorded["median_certificate"] == float(np.median(recorded["frame_lower"]))
    env = make_image_env(policy.env_id)
    obs, _ = env.reset(seed=recorded["seed"])
    first, total, done = np.asarray(obs), 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(int(policy.act(np.asarray(obs)[None])[0]))
        total, done = total + float(r), term or trunc
    env.close()
    assert total == recorded["returns"][0]
    lower = certify_frames(policy, first[None].astype(np.float64), attack=False).lower[0]
    assert lower == recorded["frame_lower"][0]
