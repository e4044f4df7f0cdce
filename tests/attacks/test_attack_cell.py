"""The exact cell attack against brute force over every cell, and against the certificates."""

from __future__ import annotations

import numpy as np
import pytest

from sarob_audit.attacks import parse
from sarob_audit.attacks.cell import AxisTables, CellAttack, reachable
from sarob_audit.attacks.interface import AttackContext
from sarob_audit.attacks.pgd import PGDAttack
from sarob_audit.certify import certify, sweep
from sarob_audit.certify.norms import Norm
from sarob_audit.core.threat import ThreatModel

WEIGHTS = np.array([1.0, 0.5])


def _ctx(policy, norm, weights=WEIGHTS):
    return AttackContext(policy, ThreatModel(norm, tuple(weights)), sweep(policy))


def _all_cells(grid):
    return grid.unravel(np.arange(grid.n_cells))


def brute_force(policy, ctx, state, q, eps):
    """Closest point of every cell, reachable ones, and the lowest ``q[a]`` among their actions."""
    grid = policy.grid
    cells = _all_cells(grid)
    lo, hi = grid.cell_region(cells)
    points = np.minimum(np.maximum(state, lo), np.nextafter(hi, -np.inf))
    ok = ctx.ball.size(points - state) <= eps
    actions = ctx.table.lookup(cells[ok])
    return q[actions].min(), set(actions.tolist())


@pytest.mark.parametrize("norm", list(Norm))
@pytest.mark.parametrize("eps", [0.01, 0.05, 0.13])
def test_cell_attack_matches_brute_force(bumpy, norm, eps):
    ctx = _ctx(bumpy, norm)
    attack = CellAttack(parse("cell", f"eps={eps}")[0].config, ctx, "cell")
    rng = np.random.default_rng(1)
    states = rng.uniform(0, 1, size=(60, 2))
    clean = ctx.actions(states)
    out = attack.perturb(states, clean, rng)
    assert out.exact.all()
    q = bumpy.q_values(states)
    chosen = ctx.actions(out.states)
    assert (ctx.ball.size(out.states - states) <= eps).all()
    for k, s in enumerate(states):
        worst, reach = brute_force(bumpy, ctx, s, q[k], eps)
        assert chosen[k] in reach
        assert q[k, chosen[k]] == worst


@pytest.mark.parametrize("norm", list(Norm))
def test_cell_attack_changes_the_action_exactly_where_the_certificate_allows(bumpy, norm):
    eps = 0.04
    ctx = _ctx(bumpy, norm)
    states = np.random.default_rng(2).uniform(0, 1, size=(300, 2))
    radius = certify(
        bumpy, states, ThreatModel.for_policy(bumpy, norm, WEIGHTS), table=ctx.table
    ).radius
    clean = ctx.actions(states)
    attack = CellAttack(parse("cell", f"eps={eps}")[0].config, ctx, "cell")
    changed = ctx.actions(attack.perturb(states, clean, None).states) != clean
    np.testing.assert_array_equal(changed, radius <= eps)


def test_cell_is_never_weaker_than_pgd_at_the_same_eps(bumpy):
    eps = 0.05
    ctx = _ctx(bumpy, Norm.INF, np.ones(2))
    states = np.random.default_rng(3).uniform(0, 1, size=(300, 2))
    clean = ctx.actions(states)
    cell = CellAttack(parse("cell", f"eps={eps}")[0].config, ctx, "cell").perturb(
        states, clean, None
    )
    pgd = PGDAttack(parse("pgd", f"eps={eps},steps=20,restarts=3")[0].config, ctx)
    by_pgd = ctx.actions(pgd.perturb(states, clean, np.random.default_rng(0)).states) != clean
    by_cell = ctx.actions(cell.states) != clean
    assert not (by_pgd & ~by_cell).any()  # wherever PGD changes the action, so does the cell attack
    assert by_cell.sum() > by_pgd.sum() * 1.05  # and it finds more


def test_budget_caps_the_search_and_says_so(bumpy):
    ctx = _ctx(bumpy, Norm.INF)
    tables = AxisTables.of(bumpy.grid)
    s = np.array([0.5, 0.5])
    cells, points, complete = reachable(tables, s, ctx.ball, 0.13, budget=10)
    assert not complete and 0 < len(cells) <= 10
    assert (ctx.ball.size(points - s) <= 0.13).all()
    np.testing.assert_array_equal(bumpy.grid.cell_index(points), cells)
    cells, points, complete = reachable(tables, s, ctx.ball, 0.13, budget=10**6)
    assert complete and len(cells) > 10
    np.testing.assert_array_equal(bumpy.grid.cell_index(points), cells)
    out = CellAttack(parse("cell", "eps=0.13,budget=10")[0].config, ctx, "cell").perturb(
        s[None, :], ctx.actions(s[None, :]), None
    )
    assert not out.exact[0]


def test_points_one_ulp_below_an_edge_are_used_for_cells_below(bumpy):
    """The closest point of the cell below an edge is nextafter(edge, -inf), which lies in it."""
    ctx = _ctx(bumpy, Norm.INF, np.ones(2))
    tables = AxisTables.of(bumpy.grid)
    s = np.array([0.5, 0.51])  # 0.5 is an edge: the cell below is reachable at one ulp
    cells, points, _ = reachable(tables, s, ctx.ball, 1e-12, budget=100)
    assert sorted(cells[:, 0].tolist()) == [24, 25]
    np.testing.assert_array_equal(bumpy.grid.cell_index(points), cells)


def test_continuous_distance_objective_matches_brute_force(pendulum):
    ctx = AttackContext(pendulum, ThreatModel(Norm.INF, (1.0,) * 3), sweep(pendulum))
    attack = CellAttack(parse("cell", "eps=0.3,by=distance")[0].config, ctx, "cell")
    states = np.random.default_rng(4).uniform([-1, -1, -8], [1, 1, 8], size=(40, 3))
    clean = ctx.actions(states)
    out = attack.perturb(states, clean, None)
    grid = pendulum.grid
    cells = grid.unravel(np.arange(grid.n_cells))
    lo, hi = grid.cell_region(cells)
    for k, s in enumerate(states):
        pts = np.minimum(np.maximum(s, lo), np.nextafter(hi, -np.inf))
        ok = ctx.ball.size(pts - s) <= 0.3
        best = np.abs(ctx.table.lookup(cells[ok]) - clean[k]).max()
        got = np.abs(ctx.actions(out.states[k : k + 1])[0] - clean[k]).max()
        assert got == best


def test_auto_objective_per_policy_kind(mc_policy, pendulum, pendulum_plain):
    from sarob_audit.attacks.cell import resolve_objective
    from sarob_audit.attacks.configs import CellObjective

    def auto(policy):
        return resolve_objective(
            CellObjective.AUTO,
            AttackContext(policy, ThreatModel(Norm.INF, (1.0,) * policy.grid.n), None),
        )

    assert auto(mc_policy) is CellObjective.Q
    assert auto(pendulum) is CellObjective.CRITIC
    assert auto(pendulum_plain) is CellObjective.RS
