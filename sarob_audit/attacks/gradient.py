"""Projected steepest-ascent search through the abstraction layer, shared by gradient attacks.

The abstraction layer snaps a state to its cell, so its true input gradient is zero almost
everywhere and a plain gradient attack would only ever return its random start (gradient
masking). Every gradient attack here therefore differentiates ``policy(x, straight_through=True)``:
the forward value is exactly the true one (the floor is applied), the backward pass treats the
floor as the identity (BPDA). Because the forward value is exact, the objective computed at each
iterate already *is* the true objective, so judging candidates by the true forward pass and
keeping the best iterate costs no extra network call.

Per restart, in normalised coordinates ``u = delta / w``::

    u_0 ~ Uniform(ball(eps))
    u_{t+1} = Proj_eps(u_t + alpha * d_t),  d_t = argmax_{||d||_p <= 1} <grad_u J(s + u_t w), d>

and the answer is the iterate (over all restarts and steps, the start included) with the highest
*judge* score, a detached score that ranks "action changed" above any surrogate value. The
judge only needs the policy outputs, which the ascent computes anyway, so every iterate's outputs
are kept and judged in one batched call at the end.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import torch

from sarob_audit.attacks.ball import Ball
from sarob_audit.attacks.configs import GradientConfig
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.core.threat import Norm

#: Candidates are kept this far (relatively) inside the ball, so rounding in ``s + u * w`` never
#: pushes a measured perturbation above ``eps``.
_MARGIN = 1.0 - 1e-9

#: Keep every iterate (and choose at the end) while that takes at most this many bytes.
_KEEP_ALL_BYTES = 64 << 20

#: Added to the (float32) judge score of iterates whose action differs from the clean one.
CHANGED_BONUS = 1e6


@dataclass(frozen=True)
class Objective:
    """What a gradient attack maximises, and how its candidates are ranked."""

    surrogate: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    """``(outputs (B, m), x (B, n)) -> (B,)``, differentiable: gradient ascent follows it."""
    judge: Callable[[torch.Tensor], torch.Tensor]
    """``outputs (T, B, m) -> (T, B)``, the true score of the policy outputs at ``T`` iterates
    (computed once for all iterates); the highest is kept, first one on ties."""


#: Networks smaller than this many parameters run single-threaded: batches of a few dozen states
#: are far too small for intra-op threads to pay, and on a busy machine their spin-waits cost
#: milliseconds per call.
SINGLE_THREAD_PARAMS = 1_000_000


@contextlib.contextmanager
def few_threads_for(module: torch.nn.Module) -> Iterator[None]:
    """Run small networks single-threaded for the duration of the block."""
    params = sum(p.numel() for p in module.parameters())
    before = torch.get_num_threads()
    if params < SINGLE_THREAD_PARAMS:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@contextlib.contextmanager
def frozen_parameters(module: torch.nn.Module) -> Iterator[None]:
    """Stop gradients into the weights while attacking (only the input gradient is needed)."""
    flags = [(p, p.requires_grad) for p in module.parameters()]
    for p, _ in flags:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in flags:
            p.requires_grad_(flag)


def input_gradient(policy: AbstractPolicy, x: torch.Tensor, score, bpda: bool) -> torch.Tensor:
    """``d score(policy(x)).sum() / dx`` with or without BPDA; zeros where nothing flows back."""
    x = x.detach().requires_grad_(True)
    out = policy(x, straight_through=bpda)
    total = score(out).sum()
    if not total.requires_grad:
        return torch.zeros_like(x)
    (grad,) = torch.autograd.grad(total, x, allow_unused=True)
    return torch.zeros_like(x) if grad is None else grad


def search(
    policy: AbstractPolicy,
    ball: Ball,
    states: np.ndarray,
    config: GradientConfig,
    objective: Objective,
    rng: np.random.Generator,
) -> np.ndarray:
    """The best perturbed states ``(B, n)`` found by projected steepest ascent of ``objective``."""
    s0 = torch.tensor(np.asarray(states), dtype=torch.float64)  # (B, n)
    w = torch.as_tensor(ball.weights, dtype=torch.float64)  # (n,)
    eps = config.eps * _MARGIN
    step = _stepper(ball, s0, w, eps, config.alpha)
    b, k = len(s0), config.steps + 1
    keep_all = config.restarts * k * s0.numel() * 8 <= _KEEP_ALL_BYTES
    track = (
        _AllIterates(objective.judge, config.restarts * k)
        if keep_all
        else _RunningBest(objective.judge, s0)
    )
    ones = torch.ones(b)
    with frozen_parameters(policy):
        for _ in range(config.restarts):
            x = s0 + torch.as_tensor(ball.uniform(rng, b, eps)) * w  # random start
            for t in range(k):
                last = t == k - 1
                x.requires_grad_(not last)
                out = policy(x, straight_through=config.bpda)  # exact forward values
                track.add(out.detach(), x.detach())
                if not last:
                    x = step(x.detach(), _grad(objective.surrogate(out, x), x, ones))
    return ball.contain(states, track.best().numpy(), config.eps)


class _AllIterates:
    """Copy every iterate's outputs and point into preallocated buffers; judge all at the end."""

    def __init__(self, judge, count: int) -> None:
        self.judge, self.count, self.t = judge, count, 0
        self.outs: torch.Tensor | None = None
        self.points: torch.Tensor | None = None

    def add(self, out: torch.Tensor, x: torch.Tensor) -> None:
        if self.outs is None:
            self.outs = out.new_empty((self.count, *out.shape))  # (T, B, m)
            self.points = x.new_empty((self.count, *x.shape))  # (T, B, n)
        self.outs[self.t] = out
        self.points[self.t] = x
        self.t += 1

    def best(self) -> torch.Tensor:
        with torch.no_grad():
            scores = self.judge(self.outs[: self.t])  # (T, B)
        pick = scores.argmax(dim=0)  # first maximum per state (B,)
        return self.points[pick, torch.arange(scores.shape[1])]  # (B, n)


class _RunningBest:
    """Judge each iterate as it comes and keep only the best (bounded memory for large inputs)."""

    def __init__(self, judge, s0: torch.Tensor) -> None:
        self.judge = judge
        self.x = s0.clone()
        self.score = torch.full((len(s0),), -torch.inf)

    def add(self, out: torch.Tensor, x: torch.Tensor) -> None:
        with torch.no_grad():
            score = self.judge(out[None])[0]
        better = score > self.score
        self.score = torch.maximum(self.score, score)
        self.x = torch.where(better[:, None], x, self.x)

    def best(self) -> torch.Tensor:
        return self.x


def _stepper(ball: Ball, s0: torch.Tensor, w: torch.Tensor, eps: float, alpha: float):
    """``step(x, grad) -> x'``: one steepest-ascent step in normalised units, projected."""
    if ball.norm is Norm.INF:
        lo, hi = s0 - eps * w, s0 + eps * w  # (B, n): the ball is a box in state units
        stride = alpha * w  # (n,); sign(grad * w) == sign(grad) as w > 0

        def box_step(x: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
            return torch.clamp(x + stride * grad.sign(), lo, hi)

        return box_step

    def step(x: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
        u = ball.project(ball.ascent((x - s0) / w, grad * w, alpha), eps)
        return s0 + u * w

    return step


def _grad(surrogate: torch.Tensor, x: torch.Tensor, ones: torch.Tensor) -> torch.Tensor:
    if not surrogate.requires_grad:  # no path back to x: the floor without BPDA
        return torch.zeros_like(x)
    (grad,) = torch.autograd.grad(surrogate, x, grad_outputs=ones, allow_unused=True)
    return torch.zeros_like(x) if grad is None else grad
