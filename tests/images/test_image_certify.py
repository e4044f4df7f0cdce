"""Image certificates: against enumeration of every cell, and by sampled falsification."""

import itertools

import numpy as np
import pytest
import torch

from sarob_audit.bounds import Box, NetworkBounds, Relaxation
from sarob_audit.certify.image import certify_frames, frame_distances, sub_down, sub_up
from sarob_audit.errors import BoundsError, ConfigError


def _exact_radius(policy, frame):
    """min over every cell combination with another action of its l_inf distance (strict ball:
    a cell below is at distance x - e_k, approached but not reached)."""
    grid = policy.grid
    k0 = grid.cell_index(frame)[0].ravel()
    e = grid.channel_edges[0]
    x = frame.ravel()
    a = int(policy.act(frame[None])[0])
    combos = np.array(list(itertools.product(range(len(e) - 1), repeat=len(k0))))
    idx = combos.reshape(-1, *grid.frame)
    acts = policy.cell_actions(idx)
    lo, hi = e[combos], e[combos + 1]
    dist = np.where(combos > k0, lo - x, np.where(combos < k0, x - hi, 0.0)).max(axis=1)
    other = acts != a
    return dist[other].min() if other.any() else np.inf


def test_interval_contains_the_exact_radius(micro_policy):
    rng = np.random.default_rng(0)
    frames = np.concatenate(
        [rng.integers(0, 256, (12, 1, 3, 3)), rng.uniform(100, 156, (12, 1, 3, 3))]
    ).astype(np.float64)
    cert = certify_frames(micro_policy, frames, r_max=300)
    for i, f in enumerate(frames):
        exact = _exact_radius(micro_policy, f)
        assert cert.lower[i] <= exact <= cert.upper[i], (i, cert.lower[i], exact, cert.upper[i])
    assert cert.exact.any()  # the bounds and the attack meet on some frames


@pytest.mark.parametrize("relaxation", [Relaxation.IBP, Relaxation.CROWN])
def test_no_perturbation_inside_the_lower_bound_changes_the_action(tiny_policy, frames, relaxation):
    grid = tiny_policy.grid
    cert = certify_frames(tiny_policy, frames, relaxation=relaxation)
    rng = np.random.default_rng(1)
    for i, f in enumerate(frames):
        r = cert.lower[i]
        if r == 0:
            continue
        d = frame_distances(grid, f, 2 * r + 16)
        k_lo, k_hi = d.box(r, inclusive=False)
        # the extreme values of the reachable cells: the lower edge of the highest cell and
        # one ulp below the upper edge of the lowest
        lo_top = grid.cell_box(k_lo[None])[1][0]
        up = grid.cell_box(k_hi[None])[0][0]
        down = np.where(k_lo < d.cells, np.nextafter(lo_top, -np.inf), f)
        up = np.where(k_hi > d.cells, up, f)
        assert (np.maximum(sub_up(up, f), sub_up(f, down)) < r).all()
        near = np.nextafter(r, 0)
        samples = [
            f + rng.uniform(-near, near, (64, *f.shape)),
            np.where(rng.random((64, *f.shape)) < 0.5, down, up),
            np.stack([down, up, f + near, f - near]),
        ]
        batch = np.concatenate(samples)
        assert (tiny_policy.act(batch) == cert.actions[i]).all()


def test_witness_changes_the_action_at_the_upper_bound(tiny_policy, frames):
    cert = certify_frames(tiny_policy, frames)
    found = np.isfinite(cert.upper)
    assert found.any()
    for i in np.flatnonzero(found):
        w, f = cert.witness[i], cert.frames[i]
        assert tiny_policy.act(w[None])[0] == cert.witness_action[i] != cert.actions[i]
        assert np.abs(w - f).max() <= cert.upper[i]
        assert cert.lower[i] <= cert.upper[i]


def test_changeable_pixels_are_those_a_budget_moves_into_another_cell(tiny_policy, frames):
    cert = certify_frames(tiny_policy, frames, attack=False)
    grid = tiny_policy.grid
    cells = grid.cell_index(frames)
    for j, eps in enumerate(cert.budgets):
        # cells are monotone in the value, so the ends of [x - eps, x + eps] decide (closed:
        # a perturbation of exactly eps is within the budget)
        moved = (grid.cell_index(frames + eps) != cells) | (grid.cell_index(frames - eps) != cells)
        assert (cert.changeable[:, j] == moved.reshape(len(frames), -1).sum(axis=1)).all()


def test_certified_at_a_budget_needs_a_lower_bound_above_it(tiny_policy, frames):
    cert = certify_frames(tiny_policy, frames, attack=False)
    for j, eps in enumerate(cert.budgets):
        assert (cert.certified[:, j] == (cert.lower > eps)).all()
        assert cert.acr(eps) == pytest.approx(np.mean(cert.lower > eps))
    # Atari distances are whole pixel levels, so lower bounds equal to a budget do occur here
    assert np.isin(cert.lower, cert.budgets).any()
    # a frame certified at eps keeps its action under perturbations of exactly eps
    rng = np.random.default_rng(3)
    checked = 0
    for j, eps in enumerate(cert.budgets):
        for i in np.flatnonzero(cert.certified[:, j]):
            f = cert.frames[i]
            toward = np.where(f % 8 < 4, -1.0, 1.0)  # each pixel towards its nearer edge
            signs = [toward, *rng.choice([-1.0, 1.0], (20, *f.shape))]
            moved = np.stack([f + eps * s for s in signs])
            assert (tiny_policy.act(moved) == cert.actions[i]).all()
            checked += 1
    assert checked > 0


def test_sub_rounding_is_outward():
    a = np.array([0.1, 1e16, 3.0])
    b = np.array([0.3, -1.0, 3.0])
    lo, hi = sub_down(a, b), sub_up(a, b)
    from fractions import Fraction

    for x, y, low, high in zip(a, b, lo, hi):
        exact = Fraction(x) - Fraction(y)
        assert Fraction(low) <= exact <= Fraction(high)


def test_conv_bounds_contain_sampled_outputs(tiny_policy):
    bounds = NetworkBounds(tiny_policy.net)
    rng = np.random.default_rng(2)
    centre = rng.uniform(0, 256, (3, 4 * 12 * 12))
    lo, hi = centre - 4, centre + 4
    for relaxation in Relaxation:
        olo, ohi = bounds.output_bounds(Box(lo, hi), relaxation)
        x = rng.uniform(lo[:, None], hi[:, None], (3, 200, lo.shape[1])).astype(np.float32)
        with torch.no_grad():
            out = tiny_policy.net(torch.as_tensor(x.reshape(-1, 4, 12, 12))).numpy()
        out = out.reshape(3, 200, -1)
        assert (olo[:, None] <= out).all() and (out <= ohi[:, None]).all()


def test_vector_models_are_refused():
    from sarob_audit.core.grid import Grid
    from sarob_audit.core.policy import AbstractPolicy

    vector = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.25), hidden=(4,), n_actions=2, seed=0)
    with pytest.raises(ConfigError, match="image model"):
        certify_frames(vector, np.zeros((1, 2)))


def test_plain_conv2d_is_refused_by_the_bounds():
    with pytest.raises(BoundsError, match="FrameConv2d"):
        NetworkBounds(torch.nn.Sequential(torch.nn.Conv2d(2, 3, 3)))


def test_report_figures_mark_the_pixels_the_certificates_count(tiny_policy, frames):
    from sarob_audit.audit.images import ImageAuditConfig, run_image_audit

    audit = run_image_audit(tiny_policy, frames, ImageAuditConfig(figures=3))
    counts = certify_frames(tiny_policy, frames, attack=False).changeable
    assert len(audit.figures) == 3
    for fig in audit.figures:
        assert fig.changeable.sum(axis=(1, 2, 3)).tolist() == counts[fig.index].tolist()
