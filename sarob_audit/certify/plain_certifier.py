"""Certified intervals for policies without an abstraction layer (``strategy == "plain"``).

A plain network reads raw observations, so there are no cells to enumerate. Per state ``s`` with
action ``a`` the result is an interval ``lower <= eps_bar(s) <= upper``:

* **lower** (``radius``): sound. The l_p ball of radius ``r`` (``||delta / w||_p <= r``) lies
  inside the box ``[s - r w, s + r w]`` for every ``p`` (each ``|delta_i / w_i|`` is at most the
  norm), so ``r`` is certified when the bounds of :mod:`sarob_audit.bounds` prove the action on
  that box, widened outward to float64 and then to the float32 numbers the network receives.
  For l_inf the box *is* the ball; for l_2 and l_1 it is the ball's bounding box, sound but
  loose (a factor up to ``sqrt(n)`` or ``n`` in radius). When the whole box is not proved, it is
  split (input splitting: bisect the dimension with the largest ``|d margin / d x_i| * width_i``)
  up to ``max_boxes`` boxes per state and radius. The largest proved ``r`` is found by bisection
  over ``r`` in ``[0, upper]``.
* **upper**: the distance, in the threat model's norm, of a *verified* adversarial example: a
  projected gradient search with plain gradients (there is no floor to see through), then a
  line search from ``s`` to the point found, toward the decision boundary; the last point is
  checked with the true forward pass (:meth:`~sarob_audit.core.policy.PlainPolicy.act`) and its
  distance rounded up. ``inf`` when the search finds none.

``lower <= upper`` always holds for a sound bound: the proved box contains every point of the
ball, and the witness changes the action. A violation raises
:class:`~sarob_audit.errors.ConsistencyError`. The two *meet* ("tight") when ``upper - lower <=
TIGHT_RTOL * upper``; the bisection stops at that tolerance. Such a result is still not exact:
``exact`` is false for every plain certificate, because no proof says that ``upper`` is the
nearest change.

**Image frames** (a plain CNN on raw ``(C, H, W)`` pixels, states ``(B, C, H, W)``) are certified
the same way on their flattened pixels (C order, as the bounds read convolutions): with unit
weights on frames in ``[0, 255]`` the radius is in pixel units (``1`` is the field's 1/255 on
frames scaled to ``[0, 1]``), the l_inf box is ``[s - r, s + r]`` per pixel, and the witness a
verified adversarial frame. Perturbed values are not clipped to ``[0, 255]``: the box is a
superset of the valid frames, so the bound stays sound for them. Frames are bounded whole
(:data:`IMAGE_MAX_BOXES`): bisecting one of thousands of pixels barely moves a bound.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np
import torch

from sarob_audit.backends import Executor
from sarob_audit.bounds import Box, NetworkBounds, Relaxation, proves_argmax
from sarob_audit.bounds.specs import proves_same_action, squash_bounds
from sarob_audit.certify.certifier import Certificates
from sarob_audit.certify.document import TIGHT_RTOL, is_tight  # noqa: F401 (re-exported)
from sarob_audit.certify.strategy import Strategy
from sarob_audit.core.policy import ActionSpec, PlainPolicy
from sarob_audit.core.threat import Norm, ThreatModel
from sarob_audit.errors import ConsistencyError
from sarob_audit.progress import Progress

#: Default most boxes bounded per state and per radius tried (input splitting).
DEFAULT_MAX_BOXES = 128
#: Bisection steps over the radius, at most.
RADIUS_STEPS = 40
#: Bisection steps of the attack consistency check's lower bounds (:meth:`lower_within`).
CHECK_STEPS = 4
#: Most boxes per proof in the consistency check. A valid attack's ball can never be proved, so
#: a proof there spends its whole budget before failing: the check keeps it small (a proof at
#: any budget is still a contradiction, and the bisection's radii stay sound lower bounds).
CHECK_BOXES = 8
#: Largest radius tried when no adversarial example bounds it from above.
MAX_RADIUS = 1e6
#: Most boxes bounded per image frame and per radius tried: the frame's box itself.
IMAGE_MAX_BOXES = 1


class _Flat:
    """A policy on ``(C, H, W)`` frames seen through flattened ``(B, C H W)`` rows."""

    def __init__(self, policy: PlainPolicy) -> None:
        self.inner = policy
        self.shape = tuple(policy.observation.obs_shape)
        self.net = policy.net
        self.action = policy.action

    def act(self, x: np.ndarray) -> np.ndarray:
        return self.inner.act(np.asarray(x).reshape(-1, *self.shape))

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return self.inner(x.reshape(-1, *self.shape))


#: Networks with fewer parameters than this are bounded and attacked single-threaded (thread
#: hand-offs dominate their milliseconds per call, as for the gradient attacks).
SINGLE_THREAD_PARAMS = 1_000_000


@contextlib.contextmanager
def _few_threads(module: torch.nn.Module):
    before = torch.get_num_threads()
    if sum(p.numel() for p in module.parameters()) < SINGLE_THREAD_PARAMS:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def ball_box(states: np.ndarray, radius: np.ndarray, w: np.ndarray) -> Box:
    """The box ``[s - r w, s + r w]`` rounded outward, then widened to float32 numbers."""
    half = radius[:, None] * w[None, :]
    lo = np.nextafter(np.nextafter(states - half, -np.inf), -np.inf)
    hi = np.nextafter(np.nextafter(states + half, np.inf), np.inf)
    return Box(lo, hi).float32_hull()


class _Prover:
    """Proves a state's action over boxes, splitting them when the bound alone fails."""

    def __init__(self, policy: PlainPolicy, spec: ActionSpec, relaxation: Relaxation, max_boxes):
        self.bounds = NetworkBounds(policy.net)
        self.spec = spec
        self.relaxation = relaxation
        self.max_boxes = int(max_boxes)

    def proves(self, boxes: Box, actions: np.ndarray) -> np.ndarray:
        """``(K,)`` whether each box is proved to keep its action (no splitting)."""
        if self.spec.is_discrete:
            margins = self.bounds.margin_bounds(boxes, actions, self.relaxation)
            return proves_argmax(margins, actions)
        lo, hi = self.bounds.output_bounds(boxes, self.relaxation)
        if self.spec.squash == "clip":  # clip is monotone and exact in float
            low, high = np.asarray(self.spec.low), np.asarray(self.spec.high)
            alo, ahi = np.clip(lo, low, high), np.clip(hi, low, high)
        else:
            alo, ahi = (
                t.numpy() for t in squash_bounds(self.spec, *map(torch.as_tensor, (lo, hi)))
            )
        return proves_same_action(alo, ahi, actions, self.spec.tau)

    def proves_split(
        self, box: Box, actions: np.ndarray, priority: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(B,)`` whether each box is proved, splitting up to ``max_boxes`` boxes each, and
        ``(B,)`` how many boxes were bounded.

        ``priority`` ``(B, n)`` weighs each dimension's width when choosing the one to bisect.
        """
        b = len(actions)
        owner = np.arange(b)
        lo, hi = box.lower, box.upper
        done = np.zeros(b, dtype=bool)
        failed = np.zeros(b, dtype=bool)
        used = np.zeros(b, dtype=np.int64)
        while len(owner):
            ok = self.proves(Box(lo, hi), actions[owner])
            np.add.at(used, owner, 1)
            open_ = ~ok
            # a state fails once it has no budget left for the boxes it still has open
            pending = np.bincount(owner[open_], minlength=b)
            failed |= (pending > 0) & (used + 2 * pending > self.max_boxes)
            keep = open_ & ~failed[owner]
            owner, lo, hi = owner[keep], lo[keep], hi[keep]
            if not len(owner):
                break
            dim = np.argmax((hi - lo) * priority[owner], axis=1)
            rows = np.arange(len(owner))
            mid = (lo[rows, dim] + hi[rows, dim]) / 2
            lo2, hi2 = lo.copy(), hi.copy()
            hi[rows, dim] = mid
            lo2[rows, dim] = mid
            owner = np.concatenate([owner, owner])
            lo, hi = np.concatenate([lo, lo2]), np.concatenate([hi, hi2])
        done = ~failed
        return done, used


class PlainCertifier:
    """Certified intervals of a plain policy's states (see the module docstring)."""

    strategy = Strategy.PLAIN

    def __init__(
        self,
        policy: PlainPolicy,
        threat: ThreatModel,
        *,
        max_boxes: int = DEFAULT_MAX_BOXES,
        relaxation: Relaxation = Relaxation.CROWN,
        attack_steps: int = 20,
        seed: int = 0,
    ) -> None:
        self.shape = tuple(policy.observation.obs_shape)
        image = len(self.shape) > 1
        self.policy = _Flat(policy) if image else policy
        self.spec = policy.action.with_tau(threat.tau)
        self.threat = threat
        if image:
            max_boxes = min(max_boxes, IMAGE_MAX_BOXES)
        self.prover = _Prover(policy, self.spec, relaxation, max_boxes)
        self._check_prover = _Prover(policy, self.spec, relaxation, min(max_boxes, CHECK_BOXES))
        self.attack_steps = int(attack_steps)
        self.seed = int(seed)

    # ------------------------------------------------------------------------- the interval
    def certify(
        self, states: np.ndarray, *, executor: Executor, progress: Progress
    ) -> Certificates:
        with _few_threads(self.policy.net):
            return self._certify(states)

    def _certify(self, states: np.ndarray) -> Certificates:
        start = time.perf_counter()
        s = np.asarray(states, dtype=np.float64)
        s = s.reshape(len(s), int(np.prod(self.shape)))  # frames (B, C, H, W) as pixel rows
        b, n = s.shape
        actions = self.policy.act(s)
        witness, upper = self.upper_bounds(s, actions)
        lower, boxes = self.lower_bounds(s, actions, upper)
        if (lower > upper).any():
            i = int(np.flatnonzero(lower > upper)[0])
            raise ConsistencyError(
                f"state {i}: proved lower bound {lower[i]!r} exceeds the distance {upper[i]!r} "
                "of a verified adversarial example: a bug in the bounds, please report it"
            )
        has = np.isfinite(upper)
        if self.spec.is_discrete:
            w_action = np.full(actions.shape, -1, dtype=actions.dtype)
        else:
            w_action = np.full(actions.shape, np.nan)
        for i in np.flatnonzero(has):  # one row at a time, as each witness was verified
            w_action[i] = self.policy.act(witness[i : i + 1])[0]
        return Certificates(
            threat=self.threat,
            strategy=Strategy.PLAIN,
            states=s.reshape(b, *self.shape),
            cells=np.zeros((b, 0), dtype=np.int64),
            actions=actions,
            radius=lower,
            exact=np.zeros(b, dtype=bool),
            witness=witness.reshape(b, *self.shape),
            witness_cell=np.zeros((b, 0), dtype=np.int64),
            witness_action=w_action,
            cells_evaluated=boxes,
            seconds=time.perf_counter() - start,
            upper=upper,
        )

    def lower_within(self, states: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        """``(B,)`` per state: just above ``size`` if the ball of radius ``size`` is proved
        (which, when a point at that distance changes the action, is a bug), else the largest
        radius that a short bisection (:data:`CHECK_STEPS` steps) proves in ``[0, size]``, each
        proof splitting at most :data:`CHECK_BOXES` boxes.
        Cheaper than :meth:`certify` (no attack)."""
        with _few_threads(self.policy.net):
            s = np.asarray(states, dtype=np.float64)
            s = s.reshape(len(s), int(np.prod(self.shape)))
            sizes = np.asarray(sizes, dtype=np.float64)
            actions = self.policy.act(s)
            priority = self._priority(s, actions) + 1e-12
            prover = self._check_prover
            ok, _ = prover.proves_split(ball_box(s, sizes, self.threat.w), actions, priority)
            lower, _ = self.lower_bounds(s[~ok], actions[~ok], sizes[~ok], CHECK_STEPS, prover)
            out = np.nextafter(sizes, np.inf)
            out[~ok] = lower
            return out

    # ---------------------------------------------------------------------- the lower bound
    def lower_bounds(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        upper: np.ndarray,
        steps: int = RADIUS_STEPS,
        prover: _Prover | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(B,)`` the largest radius proved by bisection in ``[0, upper]`` (growing the
        bracket by doubling where ``upper`` is ``inf``), and ``(B,)`` boxes bounded."""
        prover = prover or self.prover
        b = len(states)
        w = self.threat.w
        priority = self._priority(states, actions) + 1e-12
        boxes = np.zeros(b, dtype=np.int64)

        def proves(idx, r):
            box = ball_box(states[idx], r, w)
            ok, used = prover.proves_split(box, actions[idx], priority[idx])
            boxes[idx] += used
            return ok

        lo = np.zeros(b)
        ok0 = proves(np.arange(b), np.zeros(b))
        hi = upper.copy()
        # no witness: quadruple a trial radius until it fails (or passes MAX_RADIUS)
        grow = np.flatnonzero(ok0 & ~np.isfinite(hi))
        r = np.full(len(grow), 1e-3)
        while len(grow):
            ok = proves(grow, r)
            lo[grow[ok]] = r[ok]
            hi[grow[~ok]] = r[~ok]
            more = ok & (r * 4 <= MAX_RADIUS)
            grow, r = grow[more], r[more] * 4
        active = ok0 & np.isfinite(hi)
        for _ in range(steps):
            active &= ~is_tight(lo, hi) & (hi > lo)
            idx = np.flatnonzero(active)
            if not len(idx):
                break
            mid = (lo[idx] + hi[idx]) / 2
            ok = proves(idx, mid)
            lo[idx[ok]] = mid[ok]
            hi[idx[~ok]] = mid[~ok]
        return lo, boxes

    def _priority(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """``(B, n)`` ``|d score / d x_i|`` at the states (the split heuristic's weights)."""
        x = torch.tensor(states, dtype=torch.float32).requires_grad_(True)
        score = self._score(self.policy(x), actions)
        (grad,) = torch.autograd.grad(score.sum(), x)
        return grad.abs().numpy().astype(np.float64) * self.threat.w[None, :]

    # ---------------------------------------------------------------------- the upper bound
    def _score(self, out: torch.Tensor, actions: np.ndarray) -> torch.Tensor:
        """``(B,)`` what the attack increases: the best other logit minus the action's, or
        the action's l_inf distance from the state's action."""
        if self.spec.is_discrete:
            a = torch.as_tensor(actions, dtype=torch.int64)
            own = out.gather(1, a[:, None])[:, 0]
            others = out.clone()
            others[torch.arange(len(a)), a] = -torch.inf
            return others.max(dim=1).values - own
        act = self.spec.to_actions(out)
        ref = torch.as_tensor(np.asarray(actions), dtype=act.dtype)
        return (act - ref).abs().max(dim=1).values

    def _differs(self, x: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The true forward pass: whether the action at ``x`` differs from ``actions``."""
        return self.spec.differs(self.policy.act(x), actions)

    def _distance(self, x: np.ndarray, states: np.ndarray) -> np.ndarray:
        """``||(x - s) / w||_p`` rounded up by a relative ``8 n 2^-52``."""
        d = self.threat.norm.of((x - states) / self.threat.w[None, :], axis=1)
        return d * (1 + 8 * states.shape[1] * np.finfo(np.float64).eps)

    def upper_bounds(self, states: np.ndarray, actions: np.ndarray):
        """``(B, n)`` verified adversarial examples (NaN where none) and ``(B,)`` their
        distances (``inf`` where none)."""
        b, n = states.shape
        best = np.full((b, n), np.nan)
        upper = np.full(b, np.inf)
        rng = np.random.default_rng(self.seed)
        # find one: PGD from the first-order distance estimate, quadrupling the budget
        eps = np.clip(self._first_order(states, actions) / 2, 1e-6, MAX_RADIUS)
        idx = np.arange(b)
        while len(idx):
            x, hit = self._pgd(states[idx], actions[idx], eps[idx], rng)
            found = idx[hit]
            self._keep(
                best, upper, found, self._line(states[found], x[hit], actions[found]), states
            )
            left = ~hit & (eps[idx] * 4 <= MAX_RADIUS)
            eps[idx[left]] *= 4
            idx = idx[left]
        # shrink it: PGD at budgets between 0 and the current upper bound
        for frac in (0.5, 0.8, 0.95):
            idx = np.flatnonzero(np.isfinite(upper))
            if not len(idx):
                break
            x, hit = self._pgd(states[idx], actions[idx], upper[idx] * frac, rng)
            found = idx[hit]
            self._keep(
                best, upper, found, self._line(states[found], x[hit], actions[found]), states
            )
        # a witness must change the action alone as well as in a batch
        for i in np.flatnonzero(np.isfinite(upper)):
            if not self._differs(best[i : i + 1], actions[i : i + 1])[0]:
                best[i], upper[i] = np.nan, np.inf
        return best, upper

    def _first_order(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """``(B,)`` the linearised distance to the decision boundary: ``-score / ||g w||_*``."""
        x = torch.tensor(states, dtype=torch.float32).requires_grad_(True)
        score = self._score(self.policy(x), actions)
        (g,) = torch.autograd.grad(score.sum(), x)
        gw = np.abs(g.numpy().astype(np.float64)) * self.threat.w[None, :]
        dual = {Norm.INF: 1.0, Norm.L2: 2.0, Norm.L1: np.inf}[self.threat.norm]
        size = np.linalg.norm(gw, ord=dual, axis=1)
        need = -score.detach().numpy().astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            est = np.where(size > 0, np.abs(need) / size, 1.0)
        return np.where(np.isfinite(est), est, 1.0)

    def _keep(self, best, upper, idx, points, states) -> None:
        """Keep each verified point that is nearer than the best so far."""
        if not len(idx):
            return
        d = self._distance(points, states[idx])
        better = d < upper[idx]
        best[idx[better]] = points[better]
        upper[idx[better]] = d[better]

    def _line(self, states: np.ndarray, x: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Per row, the point of the segment from the state to ``x`` (whose action differs)
        nearest the state that still differs, by bisection with the true forward pass."""
        t_lo, t_hi = np.zeros(len(x)), np.ones(len(x))
        for _ in range(50):
            mid = (t_lo + t_hi) / 2
            pts = states + mid[:, None] * (x - states)
            diff = self._differs(pts, actions)
            t_hi = np.where(diff, mid, t_hi)
            t_lo = np.where(diff, t_lo, mid)
        # a hair past the boundary, so that float32 noise of another batch cannot undo it
        t = np.minimum(t_hi * (1 + 1e-6), 1.0)
        pts = states + t[:, None] * (x - states)
        ok = self._differs(pts, actions)
        return np.where(ok[:, None], pts, x)  # x itself differs (verified by the caller)

    def _pgd(self, states, actions, eps, rng) -> tuple[np.ndarray, np.ndarray]:
        """Projected gradient ascent of the score in the ball of radius ``eps`` (per row), from
        the state and from one random start; returns the points and whether each differs
        (checked with the true forward pass)."""
        w = torch.as_tensor(self.threat.w)
        s = torch.tensor(states)
        e = torch.as_tensor(eps)[:, None]
        found = states.copy()
        hit = np.zeros(len(states), dtype=bool)
        for start in range(2):
            u = torch.zeros_like(s)
            if start:
                u = _project(
                    torch.as_tensor(rng.uniform(-1, 1, states.shape)) * e, e, self.threat.norm
                )
            for _ in range(self.attack_steps):
                u.requires_grad_(True)
                score = self._score(self.policy(s + u * w), actions)
                (g,) = torch.autograd.grad(score.sum(), u)
                with torch.no_grad():
                    size = e * (2.5 / self.attack_steps)
                    u = _project(u + size * _steepest(g, self.threat.norm), e, self.threat.norm)
            x = (s + u.detach() * w).numpy()
            diff = self._differs(x, actions) & ~hit
            found[diff], hit = x[diff], hit | diff
        return found, hit


def _steepest(g: torch.Tensor, norm: Norm) -> torch.Tensor:
    """The unit-norm steepest ascent direction of ``g`` in ``norm``, per row."""
    if norm is Norm.INF:
        return g.sign()
    if norm is Norm.L2:
        return g / g.norm(dim=1, keepdim=True).clamp_min(1e-30)
    top = g.abs().argmax(dim=1)
    d = torch.zeros_like(g)
    d[torch.arange(len(g)), top] = g[torch.arange(len(g)), top].sign()
    return d


def _project(u: torch.Tensor, eps: torch.Tensor, norm: Norm) -> torch.Tensor:
    """``u`` projected onto the ``norm`` ball of radius ``eps`` ``(B, 1)``, per row."""
    if norm is Norm.INF:
        return torch.maximum(torch.minimum(u, eps), -eps)
    if norm is Norm.L2:
        length = u.norm(dim=1, keepdim=True)
        return u * torch.where(length > eps, eps / length.clamp_min(1e-30), torch.ones_like(length))
    # l_1: Duchi et al.'s projection onto the simplex of |u|, per row
    a = u.abs()
    inside = a.sum(dim=1, keepdim=True) <= eps
    srt = a.sort(dim=1, descending=True).values
    csum = srt.cumsum(dim=1)
    k = torch.arange(1, u.shape[1] + 1, dtype=u.dtype)
    cond = srt - (csum - eps) / k > 0
    rho = cond.to(u.dtype).cumsum(dim=1).argmax(dim=1, keepdim=True)
    theta = ((csum.gather(1, rho) - eps) / (rho + 1).to(u.dtype)).clamp_min(0)
    proj = u.sign() * (a - theta).clamp_min(0)
    return torch.where(inside, u, proj)
