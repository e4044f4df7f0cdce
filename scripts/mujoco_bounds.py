"""Observed state ranges of the MuJoCo systems: where their default grid bounds come from.

For each environment, seeded episodes of a few simple policies are run (episode ``i`` of a
policy reset with seed ``i``): uniform random actions; zero actions with small Gaussian noise
(std 0.1 of the action range); and random actions held for 10 steps (wider swings). For
InvertedPendulum a proportional-derivative balancer and the same balancer with a random action
30% of the time are added; for Reacher a "move the fingertip towards the target" controller and
its noisy twin; for Hopper a trained hopping policy, the bundled ``hopper-ddpg-plain`` (no
abstraction layer, so no grid limits what it sees), and its noisy twin. For every dimension
the 0.1th and 99.9th percentiles of each policy's states are taken, and the smallest low and
the largest high over the policies are printed::

    python scripts/mujoco_bounds.py --episodes 30

``--pd-on-grid`` instead runs the InvertedPendulum PD balancer on the cell-centre values of the
default grid (what a policy behind the abstraction layer sees) for 5 seeded episodes, and
prints their returns: the grid is fine enough to balance on.

A trained policy can reach states no simple policy does (a hopping Hopper moves faster than a
random one, which is why Hopper's bounds also come from a trained model; Ant has none): such
states are clamped into the edge cells by the abstraction layer.
"""

from __future__ import annotations

import argparse

import numpy as np

from sarob_audit.envs.defaults import env_defaults, make_env

ENVS = ("InvertedPendulum-v5", "Reacher-v5", "Hopper-v5", "Ant-v5")


def _random(env, rng, obs, t, state):
    return rng.uniform(env.action_space.low, env.action_space.high)


def _small_noise(env, rng, obs, t, state):
    span = env.action_space.high - env.action_space.low
    return np.clip(rng.normal(0, 0.1 * span / 2), env.action_space.low, env.action_space.high)


def _held(env, rng, obs, t, state):
    if t % 10 == 0:
        state["a"] = rng.uniform(env.action_space.low, env.action_space.high)
    return state["a"]


def _pendulum_pd(env, rng, obs, t, state):
    x, theta, x_dot, theta_dot = obs
    return np.clip([1.0 * x + 20.0 * theta + 1.0 * x_dot + 3.0 * theta_dot], -3, 3)


def _reacher_greedy(env, rng, obs, t, state):
    # obs: cos q (2), sin q (2), target (2), q_dot (2), fingertip - target (2)
    cos, sin, q_dot, diff = obs[0:2], obs[2:4], obs[6:8], obs[8:10]
    q1, q12 = np.arctan2(sin[0], cos[0]), np.arctan2(sin[0], cos[0]) + np.arctan2(sin[1], cos[1])
    # Jacobian transpose of the two-link arm (link lengths 0.1 and 0.11).
    jac = np.array(
        [
            [-0.1 * np.sin(q1) - 0.11 * np.sin(q12), -0.11 * np.sin(q12)],
            [0.1 * np.cos(q1) + 0.11 * np.cos(q12), 0.11 * np.cos(q12)],
        ]
    )
    return np.clip(-jac.T @ diff * 20.0 - 0.1 * q_dot, -1, 1)


def _trained(name: str):
    """The greedy actions of the bundled model ``name``, loaded on first use."""
    loaded: dict = {}

    def act(env, rng, obs, t, state):
        if "policy" not in loaded:
            from sarob_audit import load
            from sarob_audit.models import resolve_model

            loaded["policy"] = load(resolve_model(name))
        return loaded["policy"].act(np.asarray(obs, dtype=np.float64)[None])[0]

    return act


def _noisy(policy):
    """``policy``, with a uniform random action 30% of the time."""

    def act(env, rng, obs, t, state):
        if rng.random() < 0.3:
            return _random(env, rng, obs, t, state)
        return policy(env, rng, obs, t, state)

    return act


POLICIES = {"random": _random, "small-noise": _small_noise, "held-random": _held}
_HOPPING = _trained("hopper-ddpg-plain")  # no layer: it sees states beyond any grid
EXTRA = {
    "InvertedPendulum-v5": {"pd": _pendulum_pd, "pd-noisy": _noisy(_pendulum_pd)},
    "Reacher-v5": {"greedy": _reacher_greedy, "greedy-noisy": _noisy(_reacher_greedy)},
    "Hopper-v5": {"trained-plain": _HOPPING, "trained-plain-noisy": _noisy(_HOPPING)},
}


def observed(env_id: str, policy, episodes: int, max_steps: int) -> np.ndarray:
    """Every observation of ``episodes`` seeded episodes of ``policy`` ``(N, n)``."""
    env = make_env(env_id)
    rng = np.random.default_rng(0)
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        state: dict = {}
        for t in range(max_steps):
            out.append(obs)
            a = np.asarray(policy(env, rng, obs, t, state), dtype=np.float32)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
    env.close()
    return np.asarray(out, dtype=np.float64)


def pd_on_grid(episodes: int = 5) -> list[float]:
    """Returns of the PD balancer acting on the cell centres of InvertedPendulum's default grid."""
    from sarob_audit.envs.defaults import default_grid

    grid = default_grid("InvertedPendulum-v5")
    env = make_env("InvertedPendulum-v5")
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        total, done = 0.0, False
        while not done:
            cell = grid.cell_index(obs)[0]
            centre = grid.low_array + (cell + 0.5) * grid.granularity_array
            action = np.asarray(_pendulum_pd(env, None, centre, 0, {}), dtype=np.float32)
            obs, reward, term, trunc, _ = env.step(action)
            total += float(reward)
            done = term or trunc
        returns.append(total)
    env.close()
    return returns


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--max-steps", type=int, default=1000)
    parser.add_argument("--env", action="append", help="environment ids (default: all four)")
    parser.add_argument("--pd-on-grid", action="store_true", help="PD balancer on cell centres")
    args = parser.parse_args(argv)
    if args.pd_on_grid:
        print("InvertedPendulum PD balancer on cell centres:", pd_on_grid())
        return
    for env_id in args.env or ENVS:
        lows, highs = [], []
        for name, policy in {**POLICIES, **EXTRA.get(env_id, {})}.items():
            states = observed(env_id, policy, args.episodes, args.max_steps)
            lows.append(np.percentile(states, 0.1, axis=0))
            highs.append(np.percentile(states, 99.9, axis=0))
            print(f"{env_id} {name}: {len(states)} states")
        low, high = np.min(lows, axis=0), np.max(highs, axis=0)
        try:
            labels = env_defaults(env_id).state_labels
        except Exception:  # noqa: BLE001 - the table still prints without labels
            labels = None
        for i in range(len(low)):
            label = labels[i] if labels else str(i)
            print(f"  {i:2d} {label:>16s}  [{low[i]: .4f}, {high[i]: .4f}]")


if __name__ == "__main__":
    main()
