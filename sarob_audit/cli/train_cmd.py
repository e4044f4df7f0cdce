"""``sarob-audit train``: train a nominal or certificate-guided policy and save a checkpoint."""

from __future__ import annotations

import shlex
from pathlib import Path

import typer
from rich.table import Table

from sarob_audit.certify.norms import Norm
from sarob_audit.cli.common import (
    at_least,
    check_output_file,
    err,
    handle_errors,
    out,
    parse_floats,
    parse_weights,
    quiet_option,
)
from sarob_audit.cli.models_cmd import evaluation_certificate
from sarob_audit.errors import ConfigError, UsageError
from sarob_audit.numbers import number
from sarob_audit.progress import cli_progress
from sarob_audit.serialize import dumps
from sarob_audit.train.settings import Algorithm, RobustConfig

#: Options in the order the recorded command lists them.
_RECORDED = (
    ("env", "--env"),
    ("algo", "--algo"),
    ("robust_k", "--robust-k"),
    ("target_radius", "--target-radius"),
    ("margin", "--margin"),
    ("cells_per_state", "--cells-per-state"),
    ("pair_states", "--pair-states"),
    ("ramp", "--ramp"),
    ("norm", "--norm"),
    ("weights", "--weights"),
    ("action_tau", "--action-tau"),
    ("granularity", "--granularity"),
    ("cells", "--cells"),
    ("low", "--low"),
    ("high", "--high"),
    ("hidden", "--hidden"),
    ("lr", "--lr"),
    ("exploring_starts", "--exploring-starts"),
    ("exploration", "--exploration"),
    ("n_step", "--n-step"),
    ("td3", "--td3"),
    ("plain", "--plain"),
    ("steps", "--steps"),
    ("seed", "--seed"),
    ("out_path", "--out"),
    ("eval_episodes", "--eval-episodes"),
    ("eval_seed", "--eval-seed"),
)

_DEFAULTS = RobustConfig()


def recorded_command(ctx: typer.Context) -> str:
    """The command line as given: every option the user set, in a fixed order."""
    words = ["sarob-audit", "train"]
    for name, flag in _RECORDED:
        source = ctx.get_parameter_source(name)
        if source is not None and source.name == "COMMANDLINE":
            value = ctx.params[name]
            if isinstance(value, bool):  # a flag: recorded when given
                words += [flag] if value else []
                continue
            words += [flag, str(getattr(value, "value", value))]
    return shlex.join(words)


def _check_trainable(env_id: str, bounded: bool) -> None:
    """Training needs a grid: the environment's default one, or explicit bounds."""
    from sarob_audit.envs.defaults import DEFAULTS, has_defaults
    from sarob_audit.train.dqn_image import is_image_env

    if is_image_env(env_id):  # Atari (the atari extra) and the tiny image game
        return
    if bounded or has_defaults(env_id):  # an unknown id raises its own error, with a suggestion
        return
    known = ", ".join(sorted(DEFAULTS))
    raise ConfigError(
        f"{env_id!r} has no default grid (defaults exist for {known}): give its grid with "
        "--low, --high and --granularity (or --cells), and --algo"
    )


def _default_algo(env_id: str) -> Algorithm:
    from sarob_audit.envs.defaults import DEFAULTS, env_defaults
    from sarob_audit.train.dqn_image import is_image_env

    if is_image_env(env_id):
        return Algorithm.DQN

    known = ", ".join(a.value for a in Algorithm)
    if env_id not in DEFAULTS:
        raise UsageError(f"{env_id!r} has no default algorithm: pass --algo ({known})")
    name = env_defaults(env_id).algorithm
    try:
        return Algorithm(name)
    except ValueError:
        raise ConfigError(
            f"{env_id!r} defaults to {name!r}, which this version cannot train: pass --algo ({known})"
        ) from None


def _ints(text: str, name: str) -> tuple[int, ...]:
    values = parse_floats(text, name)
    if any(v != int(v) or v < 1 for v in values):
        raise UsageError(f"{name} expects positive whole numbers, got {text!r}")
    return tuple(int(v) for v in values)


def _ramp(text: str | None) -> tuple[float, float]:
    if text is None:
        return 0.0, 0.0
    values = parse_floats(text, "--ramp")
    if len(values) != 2:
        raise UsageError(f"--ramp expects START,END (two shares of the steps), got {text!r}")
    return values[0], values[1]


def _check_options(
    env: str, weights: str | None, bounded: bool, granularity: str | None, cells: str | None
) -> None:
    """Usage errors that need no work, before any: malformed weights, an environment without a
    grid, both grid options, weights training cannot know."""
    parse_weights(weights)
    _check_trainable(env, bounded)
    if granularity is not None and cells is not None:
        raise UsageError("give --granularity or --cells, not both")
    if weights is not None and weights.strip().lower() == "std":
        raise UsageError(
            "--weights std needs the state std of the policy's visited states, which training "
            "records only when it ends: give the robust term unit, range or numeric weights"
        )


def _robust_config(
    k: float,
    target_radius: float,
    margin: float,
    norm: Norm,
    weights: str | None,
    cells_per_state: int,
    pair_states: int,
    ramp: str | None,
) -> RobustConfig:
    """The robust term's options as a validated :class:`RobustConfig`."""
    start, end = _ramp(ramp)
    if weights is not None and weights != "range":
        weights = tuple(parse_floats(weights, "--weights"))
    return RobustConfig(
        k=k,
        target_radius=target_radius,
        margin=margin,
        norm=norm,
        weights=weights,
        cells_per_state=cells_per_state,
        pair_states=pair_states,
        ramp_start=start,
        ramp_end=end,
    ).validate()


def _evaluate(policy, env: str, episodes: int, seed: int):
    """The trained policy's seeded evaluation (None when ``episodes`` is 0)."""
    from sarob_audit.train.dqn_image import evaluate_images, is_image_env
    from sarob_audit.train.provenance import evaluate

    if not episodes:
        return None
    judge = evaluate_images if is_image_env(env) else evaluate
    return judge(policy, env, episodes=episodes, seed=seed)


@handle_errors
def train(
    ctx: typer.Context,
    env: str = typer.Option(..., "--env", help="Gymnasium id, e.g. MountainCar-v0."),
    algo: Algorithm = typer.Option(
        None, "--algo", help="Training algorithm (default: the environment's)."
    ),
    out_path: Path = typer.Option(..., "--out", help="Where to write the checkpoint (.pt)."),
    robust_k: float = typer.Option(
        1.0,
        "--robust-k",
        help="Weight k of the nominal loss; 1 = nominal, < 1 adds the robust term.",
    ),
    target_radius: float = typer.Option(
        _DEFAULTS.target_radius,
        "--target-radius",
        help="Robust term: certificate each batch state should reach.",
    ),
    margin: float = typer.Option(
        _DEFAULTS.margin,
        "--margin",
        help="Robust term (discrete): Q-value gap neighbours should give the state's action.",
    ),
    cells_per_state: int = typer.Option(
        _DEFAULTS.cells_per_state,
        "--cells-per-state",
        help="Robust term: nearest differing cells per state.",
    ),
    pair_states: int = typer.Option(
        _DEFAULTS.pair_states,
        "--pair-states",
        help="Robust term (dqn, ddpg, sac): states of each batch searched for pairs (0: all).",
    ),
    ramp: str = typer.Option(
        None,
        "--ramp",
        help="Robust term: START,END shares of the steps over which the target radius grows from 0.",
    ),
    norm: Norm = typer.Option(
        _DEFAULTS.norm, "--norm", help="Robust term: norm of the target radius."
    ),
    weights: str = typer.Option(
        None, "--weights", help="Robust term: norm weights, 'range' or comma-separated numbers."
    ),
    action_tau: float = typer.Option(
        None,
        "--action-tau",
        help="Continuous actions: certificates count actions within this l_inf distance as the same (default: the preset).",
    ),
    granularity: str = typer.Option(
        None,
        "--granularity",
        help="Grid cell widths: one number or one per dimension (default: the env's grid).",
    ),
    cells: str = typer.Option(
        None,
        "--cells",
        help="Cells per dimension instead of --granularity: one count or one per dimension.",
    ),
    low: str = typer.Option(
        None, "--low", help="Grid lower bounds, comma-separated (default: the env's)."
    ),
    high: str = typer.Option(
        None, "--high", help="Grid upper bounds, comma-separated (default: the env's)."
    ),
    hidden: str = typer.Option(None, "--hidden", help="Hidden layer widths, e.g. 64,64."),
    lr: float = typer.Option(None, "--lr", help="Learning rate (default: the preset)."),
    exploring_starts: float = typer.Option(
        None,
        "--exploring-starts",
        help="DDPG/SAC: share of training episodes that start anywhere in the observation box (needs reset(options={'state': ...})).",
    ),
    exploration: float = typer.Option(
        None,
        "--exploration",
        help="dqn: share of the steps over which epsilon decays from 1 to its final value (default: the preset, 0.1 for images).",
    ),
    n_step: int = typer.Option(
        None,
        "--n-step",
        help="image dqn: rewards summed in each TD target before bootstrapping (default 1).",
    ),
    td3: bool = typer.Option(
        False,
        "--td3",
        help="ddpg: TD3's twin critics, delayed actor updates (every 2) and target policy smoothing (noise 0.2, clip 0.5).",
    ),
    plain: bool = typer.Option(
        False,
        "--plain",
        help="ddpg: no abstraction layer; the networks read the raw observation (a plain "
        "policy, certified by bounds).",
    ),
    steps: int = typer.Option(None, "--steps", help="Environment steps (default: the preset)."),
    seed: int = typer.Option(
        0, "--seed", help="Seeds the network, exploration, replay and environment."
    ),
    eval_episodes: int = typer.Option(
        20, "--eval-episodes", help="Seeded episodes to evaluate after training (0: skip)."
    ),
    eval_seed: int = typer.Option(
        0, "--eval-seed", help="Evaluation episode i is reset with this seed + i."
    ),
    json: bool = typer.Option(
        False, "--json", help="Print the recorded provenance as JSON on stdout."
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --out file."),
    quiet: bool = quiet_option(),
) -> None:
    """Train a policy with an abstraction layer (nominal, or certificate-guided with --robust-k < 1), or without one (--plain)."""
    # The trainers need torch; loaded here so that --help stays quick.
    from sarob_audit.core.checkpoint import save
    from sarob_audit.train.algorithms import TrainRequest, build_config, run
    from sarob_audit.train.provenance import provenance

    check_output_file(out_path, force=force)
    at_least(steps, "--steps")
    _check_options(env, weights, low is not None and high is not None, granularity, cells)
    if eval_episodes < 0:
        raise UsageError(f"--eval-episodes must be >= 0, got {eval_episodes}")
    robust = _robust_config(
        robust_k, target_radius, margin, norm, weights, cells_per_state, pair_states, ramp
    )
    request = TrainRequest(
        env_id=env,
        algo=algo or _default_algo(env),
        steps=steps,
        granularity=tuple(parse_floats(granularity, "--granularity")) if granularity else None,
        low=tuple(parse_floats(low, "--low")) if low else None,
        high=tuple(parse_floats(high, "--high")) if high else None,
        cells=_ints(cells, "--cells") if cells else None,
        hidden=_ints(hidden, "--hidden") if hidden else None,
        learning_rate=lr,
        action_tau=action_tau,
        exploring_starts=exploring_starts,
        exploration=exploration,
        n_step=n_step,
        td3=td3,
        plain=plain,
        robust=robust,
    )
    config = build_config(request)
    result = run(config, seed=seed, progress=cli_progress(quiet))
    policy = result.policy
    evaluation = _evaluate(policy, env, eval_episodes, eval_seed)
    policy.env_id = env
    policy.info = provenance(
        command=recorded_command(ctx), config=config, result=result, evaluation=evaluation
    )
    out_path.parent.mkdir(parents=True, exist_ok=True)
    save(policy, out_path)
    if json:
        out.print(dumps(policy.info), markup=False, highlight=False)
        return
    _print_summary(out_path, policy.info)
    err.print(f"wrote {out_path}")


def _shown(value) -> str:
    """A logged number without float noise (``None`` when nothing was logged)."""
    return "-" if value is None else number(value)


def _print_summary(path: Path, info: dict) -> None:
    table = Table(title=f"trained {info['algo']} on {info['env_id']}", show_header=False)
    table.add_column("field", style="bold")
    table.add_column("value")
    table.add_row("checkpoint", str(path))
    table.add_row("seed / steps", f"{info['seed']} / {info['steps']:,}")
    table.add_row(
        "robust k", f"{info['robust_k']:g}" + ("  (nominal)" if info["robust_k"] >= 1 else "")
    )
    table.add_row("training time", f"{info['training_seconds']:.1f} s")
    final = info["final_metrics"]
    if final:
        table.add_row("recent return", _shown(final["recent_return"]))
        table.add_row("eq. 6 (last batch, logged)", _shown(final["eq6"]))
        table.add_row("surrogate (last update, trained)", _shown(final["loss_surrogate"]))
    ev = info.get("evaluation")
    if ev:
        table.add_row(
            "eval return",
            f"{ev['mean_return']:.1f} ± {ev['std_return']:.1f} ({ev['episodes']} episodes)",
        )
        table.add_row(*evaluation_certificate(ev))
    out.print(table)
