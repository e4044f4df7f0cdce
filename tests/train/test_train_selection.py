"""Validation-based weight selection (``BestWeights``), shared by every trainer."""

from types import SimpleNamespace

import pytest
import torch

from sarob_audit.train import common


@pytest.fixture
def scripted_scores(monkeypatch):
    """Make validation returns come from a list instead of episodes."""
    scores = []
    monkeypatch.setattr(common, "validation_return", lambda policy, config: scores.pop(0))
    return scores


def _parts():
    net = torch.nn.Linear(2, 1)
    log_std = torch.nn.Parameter(torch.zeros(1))
    return net, log_std


def _set(net, log_std, value):
    with torch.no_grad():
        net.weight.fill_(value)
        log_std.fill_(value)


def test_best_checked_weights_come_back_when_they_beat_the_final_ones(scripted_scores):
    net, log_std = _parts()
    sel = common.BestWeights(None, SimpleNamespace(steps=300), net=net, log_std=log_std, none=None)
    scripted_scores += [-5.0, -1.0, -3.0, -2.0]  # three checks, then the final weights
    for step, value in ((100, 1.0), (200, 2.0), (300, 3.0)):
        _set(net, log_std, value)
        sel.check(step)
    assert sel.finish() == 200
    assert torch.all(net.weight == 2.0) and torch.all(log_std == 2.0)
    assert sel.scores == [(100, -5.0), (200, -1.0), (300, -3.0)]


def test_final_weights_stay_when_they_validate_at_least_as_well(scripted_scores):
    net, log_std = _parts()
    sel = common.BestWeights(None, SimpleNamespace(steps=300), net=net, log_std=log_std)
    scripted_scores += [-1.0, -1.0]  # a tie keeps the final weights
    _set(net, log_std, 1.0)
    sel.check(100)
    _set(net, log_std, 4.0)
    assert sel.finish() == 300
    assert torch.all(net.weight == 4.0) and torch.all(log_std == 4.0)


def test_no_checks_means_no_validation_run(scripted_scores):
    net, _ = _parts()
    sel = common.BestWeights(None, SimpleNamespace(steps=50), net=net)
    assert sel.finish() == 50  # scripted_scores is empty: a validation run would fail
