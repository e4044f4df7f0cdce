"""Returns of constant policies on an image game: what a learned policy must beat.

Each action is played on every step of the same seeded whole games that a model's recorded
evaluation plays (game ``i`` reset with ``seed + i``, the evaluation protocol of
``sarob-audit train``: no life-loss terminal, rewards unclipped)::

    python scripts/constant_baseline.py --env ALE/Freeway-v5 --episodes 20 --seed 0

``--action N`` (repeatable) plays only those actions. On Freeway, action 1 (UP) scores
21.7 ± 1.5 over seeds 0-19, which is what the bundled pair's evaluations are compared with in
docs/images.md.
"""

from __future__ import annotations

import argparse

import numpy as np

from sarob_audit.envs.atari import is_image_env, make_image_env
from sarob_audit.errors import SarobError
from sarob_audit.train.dqn_image import greedy_games


class ConstantPolicy:
    """Takes one action whatever it sees (the interface ``greedy_games`` plays)."""

    def __init__(self, action: int) -> None:
        self.action = action

    def act(self, frames) -> np.ndarray:
        return np.full(len(frames), self.action, dtype=np.int64)


def n_actions(env_id: str) -> int:
    env = make_image_env(env_id)
    try:
        return int(env.action_space.n)
    finally:
        env.close()


def baseline(env_id: str, actions, episodes: int, seed: int) -> list[dict]:
    """One row per action: its returns over the seeded games, with their summary."""
    rows = []
    for action in actions:
        returns, _ = greedy_games(ConstantPolicy(action), env_id, episodes, seed)
        rows.append(
            {
                "action": action,
                "returns": returns,
                "mean": float(np.mean(returns)),
                "std": float(np.std(returns)),
            }
        )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", required=True, help="image game id, e.g. ALE/Freeway-v5")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--action", type=int, action="append", help="only these actions")
    args = parser.parse_args(argv)
    try:
        if args.episodes < 1:
            raise SarobError(f"--episodes must be at least 1, got {args.episodes}")
        if not is_image_env(args.env):
            raise SarobError(
                f"{args.env!r} is not an image game: give an ALE id such as 'ALE/Freeway-v5'"
            )
        count = n_actions(args.env)
        actions = args.action if args.action else list(range(count))
        bad = [a for a in actions if not 0 <= a < count]
        if bad:
            raise SarobError(f"{args.env} has actions 0 to {count - 1}, got {bad[0]}")
        rows = baseline(args.env, actions, args.episodes, args.seed)
    except SarobError as exc:
        parser.exit(2, f"error: {exc}\n")
    seeds = f"seeds {args.seed}-{args.seed + args.episodes - 1}"
    for row in rows:
        low, high = min(row["returns"]), max(row["returns"])
        print(
            f"{args.env}, always action {row['action']}, {args.episodes} games ({seeds}): "
            f"{row['mean']:.1f} ± {row['std']:.1f} ({low:g} to {high:g})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
