"""Check your own abstraction wrapper against the grid, where the two can differ: at the edges.

The grid's cell index of a value ``s`` is the number of float64 edges ``L + j g`` (``j = 1 ..
K - 1``) that are ``<= s``. The formula a wrapper is usually written with,

    k = clip(floor((s - L) / g), 0, K - 1)            # the floor rule, in float64

is the same in exact arithmetic but not in floats: ``s - L`` and the division round, so within
about an ulp of some edges the floor rule names the neighbouring cell. A network trained through
such a wrapper is then certified for a function that differs from the deployed one on those
floats. :func:`compare_observations` probes a wrapper's observation function at every edge and
one ulp either side and reports where it disagrees with :meth:`Grid.features`.

Run ``python -m sarob_audit.integrations.conformance`` to measure the floor rule on a grid of
16 cells a dimension (edges, and actions of seeded random MLP policies near the edges).

>>> from sarob_audit.core.grid import Grid
>>> grid = Grid([0.0], [1.0], 0.25)
>>> compare_observations(lambda s: grid.features(grid.cell_index(s))[0], grid).edges_disagreeing
0
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sarob_audit.core.grid import Grid

#: Where a probe sits relative to its edge.
SIDES = ("one ulp below", "at", "one ulp above")


def floor_cell_index(grid: Grid, states) -> np.ndarray:
    """``(B, n)`` cells by the floor rule ``clip(floor((s - L) / g), 0, K - 1)`` (float64)."""
    s = grid.check_states(states)  # (B, n)
    k = np.floor((s - grid.low_array) / grid.granularity_array)
    return np.clip(k, 0, np.asarray(grid.shape) - 1).astype(np.int64)


def _float_order(x: float) -> int:
    """An int that orders float64 values as the floats themselves (``-0.0`` as ``0.0``)."""
    bits = int(np.float64(x).view(np.int64))
    return bits if bits >= 0 else -(bits & 0x7FFF_FFFF_FFFF_FFFF)


def _float_at(order: int) -> float:
    bits = order if order >= 0 else (-order) | -0x8000_0000_0000_0000
    return float(np.int64(bits).view(np.float64))


def floor_thresholds(grid: Grid) -> tuple[np.ndarray, ...]:
    """Per dimension, the smallest float64 ``t_j`` with ``floor((t_j - L) / g) >= j``.

    The floor rule is monotone in ``s`` (each rounded step is), so its cell ``j`` is exactly
    ``[t_j, t_{j+1})``: these ``t_j`` (``j = 1 .. K - 1``) are its interior cell boundaries,
    found by bisection over the floats between ``e_j - g`` and ``e_j + g``.
    """
    out = []
    for e, lo, g in zip(grid.edges, grid.low, grid.granularity):
        ts = []
        for j in range(1, len(e) - 1):
            a, b = _float_order(e[j] - g), _float_order(e[j] + g)  # floor < j at a, >= j at b
            while b - a > 1:
                m = (a + b) // 2
                a, b = (a, m) if np.floor((_float_at(m) - lo) / g) >= j else (m, b)
            ts.append(_float_at(b))
        out.append(np.asarray(ts, dtype=np.float64))
    return tuple(out)


def floor_features(grid: Grid, states) -> np.ndarray:
    """The ``(B, 2n)`` observations of a wrapper that uses the floor rule."""
    return grid.features(floor_cell_index(grid, states))


@dataclass(frozen=True)
class EdgeReport:
    """Where an observation function disagrees with the grid at and around its edges."""

    edges: int
    """Edge values probed: ``K_i + 1`` per dimension, the outer bounds included."""
    interior_edges: int
    """Of those, the interior ones ``j = 1 .. K_i - 1`` (the outer bounds are clamped)."""
    edges_disagreeing: int
    """Edges where the observation differs at the edge or one ulp either side."""
    by_side: dict[str, int]
    """Disagreeing probes, per side (see :data:`SIDES`)."""
    first: tuple[int, float, str] | None
    """``(dimension, value, side)`` of the first disagreeing probe, or ``None``."""

    def describe(self) -> str:
        if self.first is None:
            return f"agrees with the grid at all {self.edges} edges and one ulp either side"
        dim, value, side = self.first
        return (
            f"disagrees at {self.edges_disagreeing} of {self.edges} edges ({self.interior_edges} "
            f"interior), e.g. dimension {dim} at {value!r} ({side} an edge)"
        )


def compare_observations(observe: Callable[[np.ndarray], np.ndarray], grid: Grid) -> EdgeReport:
    """Probe ``observe`` (a raw ``(n,)`` state to its ``(2n,)`` observation) at every edge.

    Each probe moves one coordinate to an edge, or one float64 ulp below or above it, with the
    other coordinates at the centre of the grid's middle cell.
    """
    base = grid.cell_centre(np.asarray([[k // 2 for k in grid.shape]]))[0]
    edges = bad_edges = interior = 0
    by_side = dict.fromkeys(SIDES, 0)
    first = None
    for i, e in enumerate(grid.edges):
        for j, value in enumerate(e):
            edges += 1
            interior += 0 < j < len(e) - 1
            wrong = False
            for side, v in zip(
                SIDES, (np.nextafter(value, -np.inf), value, np.nextafter(value, np.inf))
            ):
                s = base.copy()
                s[i] = v
                want = grid.features(grid.cell_index(s))[0]
                if not np.array_equal(np.asarray(observe(s), dtype=np.float32), want):
                    wrong = True
                    by_side[side] += 1
                    first = first or (i, float(v), side)
            bad_edges += wrong
    return EdgeReport(edges, interior, bad_edges, by_side, first)


def near_edge_states(grid: Grid, count: int, rng: np.random.Generator) -> np.ndarray:
    """``(count, n)`` states whose every coordinate is an interior edge or one ulp from it."""
    cols = []
    for e in grid.edges:
        v = rng.choice(e[1:-1], size=count)
        side = rng.integers(-1, 2, size=count)
        v = np.where(side < 0, np.nextafter(v, -np.inf), v)
        cols.append(np.where(side > 0, np.nextafter(v, np.inf), v))
    return np.stack(cols, axis=1)


def action_disagreement(policy, states: np.ndarray) -> float:
    """Share of ``states`` where ``policy`` acts differently through a floor-rule wrapper."""
    import torch

    from sarob_audit.core.policy import batch_stable

    with torch.inference_mode():
        feats = torch.as_tensor(floor_features(policy.grid, states))
        floor_actions = policy.action.to_actions(batch_stable(policy.net, feats)).numpy()
    differs = policy.action.differs(floor_actions, policy.act(states))
    return float(np.mean(differs))


def main(argv: list[str] | None = None) -> None:
    """Measure the floor rule against the grid and print the numbers."""
    from sarob_audit.core.policy import AbstractPolicy

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--low", default="-2.4,-2.5,-0.21,-3.0")
    parser.add_argument("--high", default="2.4,2.5,0.21,3.0")
    parser.add_argument("--cells", type=int, default=16)
    parser.add_argument("--states", type=int, default=100_000)
    parser.add_argument("--policies", type=int, default=5)
    parser.add_argument("--model", help="a checkpoint or bundled name: use its grid and policy")
    args = parser.parse_args(argv)
    if args.model is not None:
        from sarob_audit.core.checkpoint import load
        from sarob_audit.models import resolve_model

        model = load(resolve_model(args.model))
        grid = model.grid
    else:
        low = np.array([float(v) for v in args.low.split(",")])
        high = np.array([float(v) for v in args.high.split(",")])
        grid = Grid(low, high, (high - low) / args.cells)
    report = compare_observations(lambda s: floor_features(grid, s)[0], grid)
    print(f"grid: {grid.describe()} over {list(grid.low)} .. {list(grid.high)}")
    print(f"floor rule: {report.describe()}")
    print(f"  disagreeing probes by side: {report.by_side}")
    moved, worst = 0, 0.0
    for t, e, lo in zip(floor_thresholds(grid), grid.edges, grid.low):
        moved += int(np.sum(t != e[1:-1]))
        worst = max(worst, float(np.max(np.abs(t - e[1:-1]) / np.spacing(np.abs(e[1:-1] - lo)))))
    print(
        f"  floor-rule cell boundaries off the edges: {moved} of {sum(k - 1 for k in grid.shape)} "
        f"interior edges, by at most {worst:g} ulps of (s - L)"
    )
    states = near_edge_states(grid, args.states, np.random.default_rng(0))
    cells = np.mean((floor_cell_index(grid, states) != grid.cell_index(states)).any(axis=1))
    print(f"{args.states} states with every coordinate within an ulp of an interior edge (seed 0):")
    print(f"  cell differs: {cells:.2%}")
    if args.model is not None:
        print(f"  action differs, {args.model}: {action_disagreement(model, states):.2%}")
        return
    shares = []
    for seed in range(args.policies):
        policy = AbstractPolicy.mlp(grid, (64, 64), 2, seed=seed)
        shares.append(action_disagreement(policy, states))
    listed = ", ".join(f"{s:.2%}" for s in shares)
    print(
        f"  action differs, random MLP 2n-64-64-2 seeds 0-{args.policies - 1}: {listed} "
        f"(mean {np.mean(shares):.2%})"
    )


if __name__ == "__main__":
    main()
