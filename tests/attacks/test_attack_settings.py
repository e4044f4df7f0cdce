"""The key=value grammar: sweeps, defaults, and one-line errors naming the bad value."""

from __future__ import annotations

import pytest

from sarob_audit.attacks import AttackKind, parse
from sarob_audit.errors import UsageError


def test_sweep_expands_in_order():
    specs = parse("pgd", "eps=0.01|0.03|0.05,steps=50")
    assert [s.config.eps for s in specs] == [0.01, 0.03, 0.05]
    assert all(s.config.steps == 50 for s in specs)
    assert specs[0].label == "pgd eps=0.01 steps=50"


def test_two_swept_keys_give_the_product_first_key_slowest():
    specs = parse("rs", "eps=0.1|0.2,steps=10|50")
    assert [(s.config.eps, s.config.steps) for s in specs] == [
        (0.1, 10),
        (0.1, 50),
        (0.2, 10),
        (0.2, 50),
    ]


def test_defaults_and_types():
    (s,) = parse("random", "eps=0.1,corners=true")
    assert s.kind is AttackKind.RANDOM and s.config.corners is True
    (p,) = parse("pgd", "eps=0.1")
    assert p.config.steps == 10 and p.config.restarts == 1 and p.config.bpda is True
    assert p.config.alpha == pytest.approx(0.02)
    (q,) = parse("pgd", "eps=0.1,step_size=0.005,steps=4")
    assert q.config.alpha == 0.005


def test_gaussian_sigma_zero_is_allowed():
    (s,) = parse("gaussian", "sigma=0")
    assert s.config.sigma == 0.0


@pytest.mark.parametrize(
    ("kind", "text", "message"),
    [
        ("pgd", "eps=0.1,stpes=5", "--pgd: unknown setting 'stpes' (did you mean 'steps'?)"),
        ("pgd", "eps=-0.1", "--pgd: eps must be a positive finite number, got '-0.1'"),
        ("pgd", "eps=0", "--pgd: eps must be a positive finite number, got '0'"),
        ("pgd", "eps=nan", "--pgd: eps must be a positive finite number, got 'nan'"),
        ("random", "eps=inf", "--random: eps must be a positive finite number, got 'inf'"),
        ("pgd", "eps=abc", "--pgd: eps must be a number, got 'abc'"),
        ("pgd", "eps=0.1,steps=2.5", "--pgd: steps must be an integer >= 1, got '2.5'"),
        ("pgd", "steps=5", "--pgd needs eps=VALUE (e.g. --pgd eps=0.05)"),
        ("pgd", "eps=0.1,eps=0.2", "--pgd: setting 'eps' is given twice"),
        ("pgd", "eps", "--pgd: expected key=value, got 'eps'"),
        ("pgd", "eps=0.1|", "--pgd: eps has an empty value"),
        ("random", "eps=0.1,corners=maybe", "--random: corners must be true or false, got 'maybe'"),
        ("gaussian", "sigma=-1", "--gaussian: sigma must be a finite number >= 0, got '-1'"),
        ("cell", "eps=0.1,by=magic", "--cell: by must be one of auto, q, critic, rs, distance"),
        ("rs-mad", "eps=0.1,ratio=2", "--rs-mad: ratio must be a number in [0, 1], got '2'"),
    ],
)
def test_bad_settings_name_the_problem(kind, text, message):
    with pytest.raises(UsageError) as info:
        parse(kind, text)
    assert message in str(info.value)
    assert "\n" not in str(info.value)
    assert info.value.exit_code == 2
