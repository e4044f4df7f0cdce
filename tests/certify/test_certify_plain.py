"""Certified intervals of plain policies (no abstraction layer): soundness against sampling.

For every random small network and state: ``lower <= upper``; random points, box corners (l_inf)
and ``nextafter`` points inside the lower-bound ball keep the action; the verified adversarial
example changes it and lies at distance ``upper``; nothing is ever called exact.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from torch import nn

from sarob_audit import ObservationBox, PlainPolicy, certify
from sarob_audit.certify.plain_certifier import TIGHT_RTOL, is_tight
from sarob_audit.certify.strategy import CertifyOptions, Strategy
from sarob_audit.core.policy import ActionSpec
from sarob_audit.core.threat import Norm, ThreatModel
from sarob_audit.errors import BoundsError, ConfigError, NeedsGridError


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _policy(n, hidden, m, activation, seed, continuous=False, squash="tanh"):
    action = (
        ActionSpec.continuous([-1.0] * m, [1.0] * m, tau=0.05, squash=squash)
        if continuous
        else None
    )
    return PlainPolicy.mlp(
        ObservationBox.vector(n), hidden, m, activation, action=action, seed=seed
    )


def _ball_points(rng, state, radius, w, norm: Norm, count=400) -> np.ndarray:
    """Random points with ``||(x - s) / w||_p <= radius`` (just inside), corners for l_inf."""
    n = len(state)
    u = rng.normal(size=(count, n))
    size = norm.of(u, axis=1)
    scale = rng.uniform(0, 1, size=(count, 1)) ** (1 / n)
    pts = u / size[:, None] * scale
    if norm is Norm.INF:
        corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * n)).reshape(n, -1).T
        pts = np.concatenate([pts, corners, rng.choice([-1.0, 1.0], size=(count, n))])
    inside = radius * (1 - 1e-12)
    x = state + pts * inside * w
    # the largest float steps that stay inside the ball, from the state outwards
    step = np.nextafter(x, state + np.sign(x - state) * np.inf)
    ok = norm.of((step - state) / w, axis=1) <= radius
    return np.concatenate([x, step[ok]])


norms = st.sampled_from([Norm.INF, Norm.L2, Norm.L1])


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(1, 3),
    width=st.integers(3, 8),
    activation=st.sampled_from(["relu", "tanh"]),
    seed=st.integers(0, 10_000),
    norm=norms,
    continuous=st.booleans(),
)
def test_intervals_are_sound_against_sampling(n, width, activation, seed, norm, continuous):
    pol = _policy(n, (width, width), 2 if not continuous else 1, activation, seed, continuous)
    rng = np.random.default_rng(seed)
    states = rng.normal(size=(2, n))
    w = rng.uniform(0.5, 2.0, size=n)
    threat = ThreatModel.build(pol.observation, norm, ",".join(map(str, w)), tau=0.05)
    c = certify(pol, states, threat)
    assert c.strategy is Strategy.PLAIN
    assert not c.exact.any()  # never exact, tight or not
    assert (c.radius >= 0).all() and (c.radius <= c.upper).all()
    spec = pol.action.with_tau(threat.tau)
    for i, s in enumerate(states):
        if np.isfinite(c.radius[i]) and c.radius[i] > 0:
            pts = _ball_points(rng, s, c.radius[i], threat.w, norm)
            changed = spec.differs(pol.act(pts), c.actions[i])
            assert not changed.any(), (
                f"state {i}: a point inside the lower bound changes the action"
            )
        if np.isfinite(c.upper[i]):
            d = norm.of((c.witness[i] - s) / threat.w)
            assert d <= c.upper[i] <= d * (1 + 1e-12)
            assert spec.differs(pol.act(c.witness[i][None]), c.actions[i])[0]
            assert spec.differs(c.witness_action[i], c.actions[i])
        else:
            assert np.isnan(c.witness[i]).all()


def test_clipped_continuous_actions_are_bounded_soundly():
    pol = _policy(2, (8, 8), 2, "tanh", 3, continuous=True, squash="clip")
    with torch.no_grad():
        pol.net[-1].weight.mul_(5)  # outputs beyond [-1, 1]: the clip bites
    states = np.random.default_rng(3).normal(size=(4, 2))
    c = certify(pol, states, ThreatModel.for_policy(pol, "inf", tau=0.1))
    assert (c.radius <= c.upper).all()
    rng = np.random.default_rng(0)
    for i, s in enumerate(states):
        pts = _ball_points(rng, s, c.radius[i], np.ones(2), Norm.INF)
        assert not pol.action.with_tau(0.1).differs(pol.act(pts), c.actions[i]).any()


def test_a_one_hidden_relu_in_one_dimension_is_tight_against_its_exact_boundary():
    # y0 - y1 = 1 - x: the action flips at x = 1 exactly, so eps_bar(0.25) = 0.75
    net = nn.Sequential(nn.Linear(1, 2), nn.ReLU(), nn.Linear(2, 2))
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor([[1.0], [-1.0]]))
        net[0].bias.zero_()
        net[2].weight.copy_(torch.tensor([[-1.0, 1.0], [0.0, 0.0]]))
        net[2].bias.copy_(torch.tensor([1.0, 0.0]))
    pol = PlainPolicy(ObservationBox.vector(1), net, ActionSpec.discrete(2))
    c = certify(pol, [[0.25]])
    assert c.radius[0] <= 0.75 <= c.upper[0]
    assert is_tight(c.radius, c.upper).all() and c.upper[0] - c.radius[0] <= TIGHT_RTOL * 0.75
    assert not c.exact[0]


def test_acr_is_the_share_of_lower_bounds_above_eps():
    pol = _policy(2, (6,), 3, "relu", 1)
    c = certify(pol, np.random.default_rng(1).normal(size=(6, 2)))
    for eps in (0.0, 0.1, float(np.median(c.radius))):
        assert c.acr(eps) == np.mean(c.radius > eps) == c.certified_fraction(eps)


def test_grid_strategies_and_tables_are_refused_in_one_line():
    pol = _policy(2, (4,), 2, "relu", 0)
    for strategy in ("global", "local"):
        with pytest.raises(NeedsGridError, match=f"--strategy {strategy} needs a policy with an"):
            certify(pol, [[0.0, 0.0]], options=CertifyOptions(strategy))


def test_an_unsupported_layer_is_named():
    net = nn.Sequential(nn.Linear(2, 4), nn.Softplus(), nn.Linear(4, 2))
    pol = PlainPolicy(ObservationBox.vector(2), net, ActionSpec.discrete(2))
    with pytest.raises(BoundsError, match="Softplus"):
        certify(pol, [[0.0, 0.0]])


def test_range_weights_need_bounded_observations():
    pol = PlainPolicy.mlp(ObservationBox.vector(2, [-1, None], [1, None]), (4,), 2, seed=0)
    with pytest.raises(ConfigError, match=r"dimensions \[1\] are unbounded"):
        ThreatModel.for_policy(pol, "inf", "range")
    bounded = PlainPolicy.mlp(ObservationBox.vector(2, [-1, 0], [1, 4]), (4,), 2, seed=0)
    assert ThreatModel.for_policy(bounded, "inf", "range").weights == (2.0, 4.0)
