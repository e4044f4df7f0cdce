"""Training overhead of the certificate-guided robust term, measured side by side in one run.

Trains nominal DQN (``k = 1``) and certificate-guided DQN (``k < 1``) on the same environment,
seed and step budget, alternating the two in every repetition so that machine load affects
both alike, and prints the median of the per-repetition wall-time ratios robust / nominal.
Target: <= 1.10 (aim 1.05).

Each run's logging (which computes exact certificates of the last batch) and its validation
episodes are switched off, so the ratio measures the training loop itself, and one short
untimed run of each configuration comes first, so that the process's start-up costs land on
neither. The robust settings
(k, target radius, margin, ramp) are those the default model recorded in its
checkpoint, so the benchmark follows the bundled model when it is retrained.

``--hidden`` and ``--batch-size`` change the network and batch of *both* runs (default: the
preset's 64x64 MLP and batch 128). The robust term's cost has two parts: a fixed amount of
work per update (the hinge, its backward, the round's neighbour search), which dominates on
the small default network, and the pairs' rows in the forward and backward pass, which grow
with the batch (the benchmark prints how many pairs per batch state the robust run carried)
and dominate on large ones.

``--breakdown`` then runs one more nominal / robust pair with timers around the DQN loss's
forward pass (and, inside it, the surrogate), every backward pass and the once-per-round pair
search (table re-sweeps included), and prints where the robust run's extra time goes.

``--floor`` asks what the ratio would be if the pair search cost nothing. It records every 25th
robust update's inputs (batch and pairs) during one more robust run, then times the same
update two ways on a copy of the trained network, interleaved: nominal (the TD loss on the
batch) and robust (the pairs' rows in the forward pass, the surrogate, Eq. 5). The extra time
per update times the run's number of robust updates, over the nominal runs' median wall time,
gives the ratio the loss and its backward pass alone impose.

Run: ``python benchmarks/bench_train_overhead.py [--env MountainCar-v0] [--steps 20000]
[--repeats 3] [--hidden 256,256] [--batch-size 512] [--breakdown] [--floor]``.
"""

from __future__ import annotations

import argparse
import collections
import copy
import statistics
import time
from dataclasses import replace

import torch

from sarob_audit.core.checkpoint import load
from sarob_audit.errors import SarobError
from sarob_audit.models import DEFAULT_MODEL, bundled_models
from sarob_audit.train.algorithms import Algorithm, TrainRequest, build_config, run
from sarob_audit.train.robust import RobustConfig

#: Steps of the untimed warm-up run of each configuration.
WARM_UP_STEPS = 3_000


def bundled_robust() -> RobustConfig:
    """The robust settings the default model was trained with (its recorded provenance)."""
    return RobustConfig.from_record(load(bundled_models()[DEFAULT_MODEL]).info["robust"])


def breakdown(nominal, robust, seed: int) -> None:
    """One nominal and one robust run with timers around the pieces the robust term touches."""
    from sarob_audit.train import dqn
    from sarob_audit.train.robust import CertificateGuide

    pieces = [
        (dqn, "dqn_loss", "loss forward pass"),
        (dqn, "robust_loss", "  of which the surrogate"),
        (torch.Tensor, "backward", "backward passes"),
        (CertificateGuide, "round_blocks", "pair search per round"),
    ]
    spent: collections.Counter = collections.Counter()
    originals = [(owner, name, getattr(owner, name)) for owner, name, _ in pieces]

    def timed(original, key):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - t0

        return wrapper

    rows = {}
    try:
        for (owner, name, key), (_, _, original) in zip(pieces, originals):
            setattr(owner, name, timed(original, key))
        for label, cfg in (("nominal", nominal), ("robust", robust)):
            spent.clear()
            seconds = run(cfg, seed=seed).seconds
            rows[label] = {"whole run": seconds, **spent}
    finally:
        for owner, name, original in originals:
            setattr(owner, name, original)
    print("breakdown (seconds; one run each, timers on):")
    print(f"  {'piece':26s} {'nominal':>8s} {'robust':>8s} {'extra':>8s}")
    for key in ["whole run", *(key for _, _, key in pieces)]:
        a, b = rows["nominal"].get(key, 0.0), rows["robust"].get(key, 0.0)
        print(f"  {key:26s} {a:8.2f} {b:8.2f} {b - a:8.2f}")


def floor(nominal, robust, seed: int, nominal_seconds: float, rounds: int = 15) -> None:
    """The ratio the robust loss and its backward pass impose with the pair search taken as free."""
    from sarob_audit.train import dqn

    samples, nets, count = [], {}, collections.Counter()
    original = dqn.dqn_loss

    def recording(q_net, target_net, batch, config, action, pair_x=None, pair_actions=None):
        if pair_x is not None and config.robust.enabled:
            count["robust updates"] += 1
            if count["robust updates"] % 25 == 0:
                samples.append((batch, pair_x, pair_actions))
                nets.update(q=q_net, target=target_net, action=action)
        return original(q_net, target_net, batch, config, action, pair_x, pair_actions)

    dqn.dqn_loss = recording
    try:
        run(robust, seed=seed)
    finally:
        dqn.dqn_loss = original
    q_net, target_net = copy.deepcopy(nets["q"]), copy.deepcopy(nets["target"])
    optimizer = torch.optim.Adam(q_net.parameters(), lr=robust.learning_rate)

    def updates(cfg, with_pairs: bool) -> float:
        t0 = time.perf_counter()
        for batch, pair_x, pair_actions in samples:
            pairs = (pair_x, pair_actions) if with_pairs else (None, None)
            loss, _, _ = original(q_net, target_net, batch, cfg, nets["action"], *pairs)
            optimizer.zero_grad()
            loss.backward()
            if cfg.max_grad_norm is not None:
                torch.nn.utils.clip_grad_norm_(q_net.parameters(), cfg.max_grad_norm)
            optimizer.step()
        return (time.perf_counter() - t0) / len(samples)

    per_update = {"nominal": [], "robust": []}
    for _ in range(rounds):  # interleaved, so that machine load affects both alike
        per_update["nominal"].append(updates(nominal, False))
        per_update["robust"].append(updates(robust, True))
    a, b = (statistics.median(per_update[key]) for key in ("nominal", "robust"))
    pairs = statistics.mean(len(pair_x) for _, pair_x, _ in samples)
    ratio = 1.0 + count["robust updates"] * (b - a) / nominal_seconds
    print(
        f"floor ({len(samples)} recorded robust updates of {count['robust updates']:,}, "
        f"{pairs:.1f} pairs each on average, median of {rounds} interleaved rounds):"
    )
    print(
        f"  per update: nominal {a * 1e6:.0f} us, robust {b * 1e6:.0f} us, "
        f"extra {(b - a) * 1e6:.0f} us ({b / a:.2f}x)"
    )
    print(
        f"  ratio with a free pair search: 1 + {count['robust updates']:,} x {(b - a) * 1e6:.0f} us"
        f" / {nominal_seconds:.2f} s = {ratio:.3f} (target <= 1.10)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="MountainCar-v0")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hidden", default=None, help="hidden widths, e.g. 256,256 (both runs)")
    parser.add_argument("--batch-size", type=int, default=None, help="batch size (both runs)")
    parser.add_argument("--breakdown", action="store_true", help="time the robust term's pieces")
    parser.add_argument("--floor", action="store_true", help="the ratio with a free pair search")
    args = parser.parse_args()
    hidden = None if args.hidden is None else tuple(int(w) for w in args.hidden.split(","))
    torch.set_num_threads(1)
    settings = bundled_robust()

    def config(robust: RobustConfig):
        request = TrainRequest(
            args.env, Algorithm.DQN, steps=args.steps, hidden=hidden, robust=robust
        )
        cfg = build_config(request)
        if args.batch_size is not None:
            cfg = replace(cfg, batch_size=args.batch_size)
        # only the final row logs; no validation episodes
        return replace(cfg, log_every=10**12, eval_every=0)

    try:
        nominal, robust = config(replace(settings, k=1.0)), config(settings)
        # One short untimed run of each first: the first run in a process pays one-off start-up
        # costs (imports, first calls, allocator growth) that would otherwise land on whichever
        # configuration happens to run first.
        for cfg in (nominal, robust):
            run(replace(cfg, steps=min(args.steps, WARM_UP_STEPS)), seed=args.seed)
    except SarobError as exc:
        parser.error(str(exc))
    ratios, nominal_seconds = [], []
    print(
        f"{args.env}, DQN, {args.steps:,} steps, seed {args.seed}, hidden {nominal.hidden}, "
        f"batch {nominal.batch_size}, robust settings of {DEFAULT_MODEL}: {settings}"
    )
    for rep in range(args.repeats):
        order = [("nominal", nominal), ("robust", robust)]
        if rep % 2:
            order.reverse()  # alternate who runs first
        results = {name: run(cfg, seed=args.seed) for name, cfg in order}
        seconds = {name: result.seconds for name, result in results.items()}
        ratios.append(seconds["robust"] / seconds["nominal"])
        nominal_seconds.append(seconds["nominal"])
        # The robust run's one log row: mean pairs per update over all updates (0 before the ramp).
        pairs = results["robust"].history[-1].robust_pairs / robust.batch_size
        print(
            f"  repetition {rep + 1}: nominal {seconds['nominal']:.2f} s, "
            f"robust {seconds['robust']:.2f} s, ratio {ratios[-1]:.3f}, "
            f"{pairs:.2f} pairs per batch state"
        )
    print(
        f"median robust/nominal wall-time ratio: {statistics.median(ratios):.3f} (target <= 1.10)"
    )
    if args.breakdown:
        breakdown(nominal, robust, args.seed)
    if args.floor:
        floor(nominal, robust, args.seed, statistics.median(nominal_seconds))


if __name__ == "__main__":
    main()
