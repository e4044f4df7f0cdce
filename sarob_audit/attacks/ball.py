"""The threat model's perturbation ball and the geometry every attack shares.

A perturbation ``delta`` of a state is measured as ``||delta / w||_p`` with the model's norm
(``l_inf``, ``l_2`` or ``l_1``) and per-dimension weights ``w > 0``, the same measure the
certificates use. Attacks work in *normalised* coordinates ``u = delta / w``, where the budget is
the plain ball ``||u||_p <= eps``, and map back with ``delta = u * w``.

Everything here is batched: ``u`` is ``(B, *obs_shape)``, with ``obs_shape`` the shape of the
weights (today's vector states are ``(n,)``). Norms are taken over all of a row's elements.

>>> import numpy as np
>>> from sarob_audit.certify.norms import Norm
>>> b = Ball(Norm.L2, np.array([1.0, 2.0]))
>>> float(b.size(np.array([[3.0, 8.0]]))[0])
5.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sarob_audit.certify.norms import Norm

#: Projections scale by ``eps / ||u||`` and then by this, so float rounding never lands outside.
_INSIDE = 1.0 - 8 * np.finfo(np.float64).eps


@dataclass(frozen=True)
class Ball:
    """The set ``{delta : ||delta / w||_p <= eps}`` for any ``eps``: a norm and its weights."""

    norm: Norm
    """The norm perturbations are measured in."""
    weights: np.ndarray
    """Per-element weights ``w``, shaped like one observation (``(n,)`` for vectors):
    ``||delta|| = ||delta / w||_p``."""

    @property
    def obs_shape(self) -> tuple[int, ...]:
        """The shape of one observation (of the weights)."""
        return np.shape(self.weights)

    def _rows(self, x):
        """``x`` ``(..., *obs_shape)`` with each observation flattened: ``(..., d)``."""
        k = len(self.obs_shape)
        return x.reshape(*x.shape[: x.ndim - k], -1)

    # ------------------------------------------------------------ measuring
    def size(self, delta: np.ndarray) -> np.ndarray:
        """``||delta / w||_p`` per row of ``(B, *obs_shape)`` perturbations, ``(B,)`` float64."""
        return self.norm.of(self._rows(np.asarray(delta, dtype=np.float64) / self.weights), axis=-1)

    def contain(self, states: np.ndarray, perturbed: np.ndarray, eps: float) -> np.ndarray:
        """``perturbed`` with every row pulled inside ``||perturbed - states|| <= eps`` as measured.

        ``states + u * w`` rounds, so a perturbation projected onto the ball in normalised
        coordinates can measure an ulp above ``eps``; such rows are shrunk towards the state by a
        relative ``1e-9`` until the measured size is within budget.
        """
        out = np.array(perturbed, dtype=np.float64)
        for _ in range(8):
            size = self.size(out - states)
            over = size > eps
            if not over.any():
                return out
            scale = _column(eps / size[over] * (1.0 - 1e-9), out.ndim)
            out[over] = states[over] + (out[over] - states[over]) * scale
        return np.where(_column(self.size(out - states) > eps, out.ndim), states, out)

    # ------------------------------------------------------------ sampling (numpy)
    def uniform(self, rng: np.random.Generator, count: int, eps: float) -> np.ndarray:
        """``(count, *obs_shape)`` normalised perturbations drawn uniformly from the ball."""
        return self._shaped(self._uniform(rng, count, eps))

    def _uniform(self, rng: np.random.Generator, count: int, eps: float) -> np.ndarray:
        n = int(np.prod(self.obs_shape))
        if self.norm is Norm.INF:
            return rng.uniform(-eps, eps, size=(count, n))
        if self.norm is Norm.L2:
            z = rng.standard_normal((count, n))
            z /= np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-300)
            r = rng.uniform(size=(count, 1)) ** (1.0 / n)
            return z * r * eps * _INSIDE
        # l_1: the first n of n + 1 exponentials over their sum is uniform in the simplex
        # interior; random signs spread it over the whole l_1 ball.
        e = rng.exponential(size=(count, n + 1))
        x = e[:, :n] / e.sum(axis=1, keepdims=True)
        signs = rng.choice([-1.0, 1.0], size=(count, n))
        return x * signs * eps * _INSIDE

    def corners(self, rng: np.random.Generator, count: int, eps: float) -> np.ndarray:
        """``(count, *obs_shape)`` random extreme points: box corners (l_inf), sphere (l_2),
        vertices (l_1)."""
        return self._shaped(self._corners(rng, count, eps))

    def _shaped(self, flat: np.ndarray) -> np.ndarray:
        return flat.reshape(len(flat), *self.obs_shape)

    def _corners(self, rng: np.random.Generator, count: int, eps: float) -> np.ndarray:
        n = int(np.prod(self.obs_shape))
        if self.norm is Norm.INF:
            return rng.choice([-eps, eps], size=(count, n))
        if self.norm is Norm.L2:
            z = rng.standard_normal((count, n))
            z /= np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-300)
            return z * eps * _INSIDE
        out = np.zeros((count, n))
        out[np.arange(count), rng.integers(0, n, size=count)] = rng.choice([-eps, eps], size=count)
        return out

    # ------------------------------------------------------------ steps (torch)
    def project(self, u: torch.Tensor, eps: float) -> torch.Tensor:
        """Euclidean projection of normalised perturbations ``(B, *obs_shape)`` onto
        ``||u||_p <= eps``."""
        if self.norm is Norm.INF:
            return u.clamp(-eps, eps)
        flat = u.reshape(len(u), -1)  # (B, d)
        if self.norm is Norm.L2:
            length = flat.norm(dim=1, keepdim=True)  # (B, 1)
            scale = torch.where(length > eps, eps / length.clamp_min(1e-300) * _INSIDE, 1.0)
            return (flat * scale).reshape(u.shape)
        return _project_l1(flat, eps).reshape(u.shape)

    def ascent(self, u: torch.Tensor, grad: torch.Tensor, step: float) -> torch.Tensor:
        """One steepest-ascent step of length ``step`` in the norm: ``u + step * d``.

        ``d`` maximises ``<grad, d>`` over ``||d||_p <= 1``: ``sign(grad)`` for l_inf,
        ``grad / ||grad||_2`` for l_2, and the signed unit vector of the largest ``|grad_i|``
        for l_1. A zero gradient gives a zero step (the gradient-masking symptom).
        """
        if self.norm is Norm.INF:
            return u + step * grad.sign()
        g = grad.reshape(len(grad), -1)  # (B, d)
        if self.norm is Norm.L2:
            length = g.norm(dim=1, keepdim=True).clamp_min(1e-300)
            return u + (step * g / length).reshape(u.shape)
        top = g.abs().argmax(dim=1, keepdim=True)  # (B, 1)
        d = torch.zeros_like(g).scatter_(1, top, g.gather(1, top).sign())
        return u + step * d.reshape(u.shape)


def _column(x: np.ndarray, ndim: int) -> np.ndarray:
    """``(B,)`` values shaped ``(B, 1, ...)`` to broadcast against ``ndim``-dimensional rows."""
    return x.reshape(len(x), *[1] * (ndim - 1))


def _project_l1(u: torch.Tensor, eps: float) -> torch.Tensor:
    """Projection onto the l_1 ball (sort-based soft threshold, Duchi et al. 2008)."""
    a = u.abs()  # (B, n)
    inside = a.sum(dim=1) <= eps  # (B,)
    mu, _ = a.sort(dim=1, descending=True)
    cssv = mu.cumsum(dim=1) - eps  # (B, n)
    k = torch.arange(1, u.shape[1] + 1, dtype=u.dtype, device=u.device)
    cond = mu - cssv / k > 0  # (B, n), true on a prefix
    rho = cond.to(torch.int64).sum(dim=1, keepdim=True).clamp_min(1)  # (B, 1)
    theta = cssv.gather(1, rho - 1) / rho.to(u.dtype)  # (B, 1)
    shrunk = u.sign() * (a - theta).clamp_min(0.0)
    total = shrunk.abs().sum(dim=1, keepdim=True)  # eps up to rounding in theta
    shrunk = shrunk * torch.where(
        total > eps * _INSIDE, eps * _INSIDE / total.clamp_min(1e-300), 1.0
    )
    return torch.where(inside[:, None], u, shrunk)
