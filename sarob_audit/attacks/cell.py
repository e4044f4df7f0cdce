"""The exact cell attack: enumerate the cells an eps-ball meets and take the worst action there.

The policy is constant on each cell, so the only thing a perturbation of size ``<= eps`` can do is
move the state into one of the cells the ball meets. For each dimension ``i`` the closest point
of interval ``j`` to ``s_i`` is ``p_i(j) = clip(s_i, lo_j, nextafter(hi_j, -inf))`` (the upper
edge belongs to the next cell; edge intervals are unbounded), at distance
``d_i(j) = |p_i(j) - s_i| / w_i``. Cell ``y`` is reachable iff ``||(d_i(y_i))_i||_p <= eps``, and
the point ``(p_i(y_i))_i`` lies in cell ``y`` and realises that distance exactly.

Among the reachable cells (its own included) the attack picks the action that is worst for the
victim at the true state ``s`` and moves to the nearest cell with it:

* ``by=q`` (discrete default): the lowest ``Q(s, a)`` of the victim's own outputs at ``s``, the
  adversary's best one-step choice for a value-based policy;
* ``by=critic`` / ``by=rs``: the lowest value of the checkpoint's critic / a Robust Sarsa critic;
* ``by=distance``: the largest action change (no notion of reward; cheap).

``by=auto`` is ``q`` for discrete policies, ``critic`` for continuous ones whose checkpoint
carries a critic, and ``rs`` otherwise (training, or reusing, a cached Robust Sarsa critic).

When the clean action is already the worst reachable one (for ``by=q`` only when no reachable
cell has a different action) the state is left unperturbed. With ``l_inf`` and
``eps`` below the granularity at most ``2^n`` cells are reachable, so enumeration is cheap; when
more than ``budget`` cells would be reachable only the nearest ``budget`` (a sub-box of the
nearest indices per dimension) are searched and the step is marked not exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sarob_audit.attacks import rs_critic
from sarob_audit.attacks.configs import CellConfig, CellObjective
from sarob_audit.attacks.interface import AttackContext, Perturbed
from sarob_audit.attacks.qfunction import QFunction, from_extra
from sarob_audit.core.grid import Grid
from sarob_audit.core.policy import require_grid
from sarob_audit.errors import ConfigError


@dataclass(frozen=True)
class AxisTables:
    """Per dimension, the lowest and highest float of every cell region."""

    lo: tuple[np.ndarray, ...]
    top: tuple[np.ndarray, ...]

    @classmethod
    def of(cls, grid: Grid) -> AxisTables:
        los, tops = [], []
        for e in grid.edges:
            lo, top = e[:-1].copy(), np.nextafter(e[1:], -np.inf)
            lo[0], top[-1] = -np.inf, np.inf
            los.append(lo)
            tops.append(top)
        return cls(tuple(los), tuple(tops))


def reachable(tables: AxisTables, state: np.ndarray, ball, eps: float, budget: int):
    """Cells ``(M, n)``, their closest points ``(M, n)`` and whether the list is complete.

    Every returned point lies in its cell and within ``eps`` of ``state`` as the threat model
    measures it; with ``complete`` true every reachable cell is listed.
    """
    n = len(state)
    pts, dist, cand = [], [], []
    for i in range(n):
        p = np.clip(state[i], tables.lo[i], tables.top[i])  # (K_i,)
        d = np.abs(p - state[i]) / ball.weights[i]
        j = np.flatnonzero(d <= eps)
        cand.append(j[np.argsort(d[j], kind="stable")])
        pts.append(p)
        dist.append(d)
    sizes = [len(c) for c in cand]
    complete = True
    while np.prod(np.asarray(sizes, dtype=np.float64)) > budget:
        k = int(np.argmax(sizes))  # drop the farthest index of the longest dimension
        sizes[k] -= 1
        complete = False
    cand = [c[:k] for c, k in zip(cand, sizes)]
    grids = np.meshgrid(*cand, indexing="ij")
    cells = np.stack([g.reshape(-1) for g in grids], axis=1)  # (M, n)
    points = np.stack([pts[i][cells[:, i]] for i in range(n)], axis=1)  # (M, n)
    keep = ball.size(points - state) <= eps
    return cells[keep], points[keep], complete


class CellAttack:
    """Exact one-step search over the reachable cells."""

    gradient = False

    def __init__(self, config: CellConfig, ctx: AttackContext, label: str) -> None:
        self.config = config
        self.ctx = ctx
        self.policy = ctx.policy
        self.spec = ctx.policy.action.with_tau(ctx.threat.tau)
        self.ball = ctx.ball
        self.tables = AxisTables.of(ctx.policy.grid)
        self.by = resolve_objective(config.by, ctx)
        self.q: QFunction | None = None
        if self.by is CellObjective.CRITIC:
            self.q = from_extra(ctx.policy)
        elif self.by is CellObjective.RS:
            self.q = rs_critic.obtain(ctx.policy, config.training(), ctx, label)

    def _cell_actions(self, cells: np.ndarray) -> np.ndarray:
        if self.ctx.table is not None:
            return self.ctx.table.lookup(cells)
        return self.policy.cell_actions(cells)

    def _action_scores(self, states: np.ndarray, clean: np.ndarray) -> np.ndarray:
        """Discrete: ``(B, k)`` score of every action at the true state (lower is worse for it)."""
        k = self.spec.size
        if self.by is CellObjective.Q:
            return self.policy.q_values(states)
        if self.by is CellObjective.DISTANCE:
            return -(np.arange(k)[None, :] != np.asarray(clean)[:, None]).astype(np.float64)
        s = torch.tensor(np.asarray(states), dtype=torch.float64)
        with torch.no_grad():
            cols = [
                self.q.value(s, torch.nn.functional.one_hot(torch.full((len(s),), a), k).float())
                for a in range(k)
            ]
        return torch.stack(cols, dim=1).numpy()

    def _continuous_scores(
        self, state: np.ndarray, clean: np.ndarray, actions: np.ndarray
    ) -> np.ndarray:
        if self.by is CellObjective.DISTANCE:
            return -np.abs(actions - clean[None, :]).max(axis=1)
        s = torch.as_tensor(np.repeat(state[None, :], len(actions), axis=0), dtype=torch.float64)
        with torch.no_grad():
            return self.q.value(s, torch.as_tensor(actions, dtype=torch.float32)).numpy()

    def perturb(self, states, clean_actions, rng) -> Perturbed:
        states = np.asarray(states, dtype=np.float64)
        out = states.copy()
        exact = np.ones(len(states), dtype=bool)
        scores = self._action_scores(states, clean_actions) if self.spec.is_discrete else None
        for b, s in enumerate(states):
            cells, points, exact[b] = reachable(
                self.tables, s, self.ball, self.config.eps, self.config.budget
            )
            actions = self._cell_actions(cells)
            if self.spec.is_discrete:
                value = scores[b][actions]
            else:
                value = self._continuous_scores(s, clean_actions[b], actions)
            differs = self.spec.differs(actions, np.broadcast_to(clean_actions[b], actions.shape))
            worst = np.flatnonzero((value == value.min()) & differs)
            if not len(worst):  # the clean action is (one of) the worst reachable: stay put
                continue
            dist = self.ball.size(points[worst] - s)
            out[b] = points[worst[int(np.argmin(dist))]]
        return Perturbed(out, exact)


def resolve_objective(by: CellObjective, ctx: AttackContext) -> CellObjective:
    """``auto`` -> ``q`` (discrete), ``critic`` (continuous with a critic) or ``rs``."""
    discrete = ctx.policy.action.is_discrete
    if by is CellObjective.AUTO:
        if discrete:
            return CellObjective.Q
        return CellObjective.CRITIC if "critic" in ctx.policy.extras else CellObjective.RS
    if by is CellObjective.Q and not discrete:
        raise ConfigError(
            "--cell by=q ranks discrete actions by Q values: this model is continuous; use by=critic, rs or distance"
        )
    return by


def build(config: CellConfig, ctx: AttackContext, label: str = "cell") -> CellAttack:
    require_grid(ctx.policy, "--cell (the exact cell attack)")
    return CellAttack(config, ctx, label)
