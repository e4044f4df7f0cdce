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
*judge* score, a detached score that ranks "action changed" above any surrogate value.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import torch

from sarob_audit.attacks.ball import Ball
from sarob_audit.attacks.settings import boolean, budget, optional_budget, positive_int, setting
from sarob_audit.core.policy import AbstractPolicy

#: Candidates are kept this far (relatively) inside the ball, so rounding in ``s + u * w`` never
#: pushes a measured perturbation above ``eps``.
_MARGIN = 1.0 - 1e-9

#: Added to the judge score of iterates whose action differs from the clean one.
CHANGED_BONUS = 1e9

#: ``objective(outputs, x) -> (surrogate, judge)``: both ``(B,)``; the surrogate is maximised by
#: gradient ascent, the (detached) judge picks the best iterate.
Objective = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


@dataclass(frozen=True, kw_only=True)
class GradientConfig:
    """Settings every gradient attack takes."""

    eps: float = setting(parse=budget, help="budget: the largest ||delta / w||_p")
    """Budget: the largest allowed ``||delta / w||_p``."""
    steps: int = setting(10, parse=positive_int, help="gradient steps per restart")
    """Gradient steps per restart."""
    step_size: float | None = setting(
        None, parse=optional_budget, help="step length (auto: 2 eps / steps)"
    )
    """Step length in normalised units; ``None`` means ``2 * eps / steps``."""
    restarts: int = setting(1, parse=positive_int, help="random restarts; the best is kept")
    """Independent random starts; the best iterate over all of them is kept."""
    bpda: bool = setting(True, parse=boolean, help="straight-through gradient through the floor")
    """Differentiate through the floor with straight-through BPDA (false shows gradient masking)."""

    @property
    def alpha(self) -> float:
        """The step length actually used."""
        return self.step_size if self.step_size is not None else 2.0 * self.eps / self.steps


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
    s0 = torch.as_tensor(states, dtype=torch.float64)  # (B, n)
    w = torch.as_tensor(ball.weights, dtype=torch.float64)  # (n,)
    eps = config.eps * _MARGIN
    best_x = s0.clone()
    best = torch.full((len(s0),), -torch.inf, dtype=torch.float64)
    with frozen_parameters(policy):
        for _ in range(config.restarts):
            u = torch.as_tensor(ball.uniform(rng, len(s0), eps), dtype=torch.float64)
            for t in range(config.steps + 1):
                last = t == config.steps
                x = (s0 + u * w).requires_grad_(not last)  # (B, n)
                out = policy(x, straight_through=config.bpda)  # exact forward values
                surrogate, judge = objective(out, x)
                better = judge.detach().to(torch.float64) > best
                best = torch.where(better, judge.detach().to(torch.float64), best)
                best_x = torch.where(better[:, None], x.detach(), best_x)
                if last:
                    break
                grad = _grad(surrogate, x)
                u = ball.project(ball.ascent(u, grad * w, config.alpha), eps)
    return ball.contain(states, best_x.numpy(), config.eps)


def _grad(surrogate: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    total = surrogate.sum()
    if not total.requires_grad:  # no path back to x: the floor without BPDA
        return torch.zeros_like(x)
    (grad,) = torch.autograd.grad(total, x, allow_unused=True)
    return torch.zeros_like(x) if grad is None else grad
