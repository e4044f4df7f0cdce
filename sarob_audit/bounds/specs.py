"""What the bounds prove: a discrete action by its margins, a continuous one within ``tau``.

**Discrete.** The policy's action is ``argmax_j out_j`` with ties to the lowest index
(``torch.argmax``), compared exactly on the executed float32 outputs. Over a box the action is
``a`` for every input exactly when, for every ``j != a``,

    out_a - out_j > 0   for j < a      (a tie would go to j)
    out_a - out_j >= 0  for j > a      (a tie goes to a)

so :func:`proves_argmax` checks sound lower bounds of the margins ``out_a - out_j`` against
these. The margins are bounded with the specification rows ``e_a - e_j`` (CROWN backward from the
differences, not the difference of two separate bounds).

**Continuous.** The action is ``low + (tanh(out) + 1) / 2 (high - low)``, monotone in each
output, so output bounds map to action bounds; the float32 squash adds at most
``64 u32 (|low| + |high|)``. Two actions are the same when ``max_i |a'_i - a_i| <= tau`` as the
tool compares them (float32 differences against ``tau``); :func:`proves_same_action` checks
``max(hi - a, a - lo) <= t`` with ``t`` the largest float32 not above ``tau`` nor above
``float32(tau)``, which implies the float32 comparison whichever way it rounds.
"""

from __future__ import annotations

import numpy as np
import torch

from sarob_audit.bounds.rounding import U64, down, up
from sarob_audit.core.policy import ActionSpec

U32 = 2.0**-24


def margin_spec(actions: torch.Tensor, m: int) -> torch.Tensor:
    """``(B, m, m)`` rows ``e_a - e_j`` for every ``j`` (the row ``j = a`` is zero)."""
    eye = torch.eye(m, dtype=torch.float64)
    return eye[actions].unsqueeze(1) - eye.unsqueeze(0)  # (B, m, m)


def proves_argmax(margins: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """``(B,)`` bool: the margin lower bounds ``(B, m)`` prove ``argmax == action`` on the box."""
    margins = np.asarray(margins)
    actions = np.asarray(actions, dtype=np.int64)
    j = np.arange(margins.shape[1])[None, :]
    a = actions[:, None]
    ok = np.where(j < a, margins > 0, margins >= 0)
    ok[j == a] = True
    return ok.all(axis=1)


def squash_bounds(
    spec: ActionSpec, out_lo: torch.Tensor, out_hi: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Bounds of the executed continuous actions from bounds of the outputs, ``(B, m)``."""
    low = torch.as_tensor(spec.low, dtype=torch.float64)
    high = torch.as_tensor(spec.high, dtype=torch.float64)
    half = (high - low) / 2

    def squash(o):
        return low + (torch.tanh(o) + 1) * half

    err = 64 * U32 * (low.abs() + high.abs()) + 64 * U64 + 2.0**-100
    return down(squash(out_lo) - err), up(squash(out_hi) + err)


def tau_threshold(tau: float) -> float:
    """Largest float32 value ``t`` with ``t <= tau`` and ``t <= float32(tau)``."""
    t = np.float32(tau)
    if float(t) > tau:
        t = np.nextafter(t, np.float32(-np.inf))
    return float(t)


def proves_same_action(lo, hi, reference, tau: float) -> np.ndarray:
    """``(B,)`` bool: every action in ``[lo, hi]`` is within ``tau`` of ``reference`` (l_inf)."""
    lo, hi = np.asarray(lo), np.asarray(hi)
    ref = np.asarray(reference, dtype=np.float64).reshape(lo.shape)
    gap = np.maximum(hi - ref, ref - lo).max(axis=1)
    return gap <= tau_threshold(tau)
