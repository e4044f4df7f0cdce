"""Every attack is declared once, completely, and the command line offers every declared kind."""

from __future__ import annotations

import dataclasses

import pytest
import typer

from sarob_audit.attacks.catalog import CATALOG, REGISTRY, is_gradient, parse
from sarob_audit.attacks.configs import GradientConfig
from sarob_audit.attacks.kinds import AttackKind
from sarob_audit.cli.attack_cmd import attack


def test_every_kind_is_declared_once():
    assert [d.kind for d in CATALOG] == list(AttackKind)
    assert set(REGISTRY) == set(AttackKind)


@pytest.mark.parametrize("decl", CATALOG, ids=lambda d: d.kind.value)
def test_each_declaration_has_every_part(decl):
    assert dataclasses.is_dataclass(decl.settings)
    assert decl.settings.__dataclass_params__.frozen
    for f in dataclasses.fields(decl.settings):
        assert "parse" in f.metadata and f.metadata.get("help"), f"{decl.kind}: {f.name}"
    builder = decl.load_builder()
    assert callable(builder) and builder.__name__ == "build"
    assert decl.summary and decl.help
    specs = parse(decl.kind, decl.example)  # the example shown in --help is valid
    assert specs and all(isinstance(s.config, decl.settings) for s in specs)
    # Gradient attacks are exactly those that take the gradient settings (steps, BPDA).
    assert decl.gradient == issubclass(decl.settings, GradientConfig)
    assert is_gradient(decl.kind) is decl.gradient


def test_the_attack_command_has_an_option_for_every_kind():
    app = typer.Typer(add_completion=False)
    app.command()(attack)
    cli = typer.main.get_command(app)
    options = {opt for p in cli.params for opt in p.opts}
    missing = [d.kind.option for d in CATALOG if d.kind.option not in options]
    assert not missing
    for d in CATALOG:
        param = next(p for p in cli.params if d.kind.option in p.opts)
        assert param.multiple, f"{d.kind.option} should be repeatable"
