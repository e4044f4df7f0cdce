"""Attack suites: every shipped file loads and validates; malformed files get one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from sarob_audit.attacks import AttackKind, load_suite
from sarob_audit.errors import ConfigError

SUITES = Path(__file__).resolve().parents[2] / "attacks"
SHIPPED = sorted(SUITES.glob("*.toml"))

TABLE_I = {
    "table1-mountaincar": (
        "MountainCar-v0",
        [0.02, 0.04, 0.06],
        AttackKind.PGD,
        50,
        [0.01, 0.03, 0.05],
    ),
    "table1-b1": ("sarob_audit/B1-v0", [0.04, 0.08, 0.12], AttackKind.RS, 50, [0.4, 0.8, 1.2]),
    "table1-pendulum": ("Pendulum-v1", [0.02, 0.03, 0.04], AttackKind.RS, 70, [0.01, 0.015, 0.02]),
    "table1-acc": ("sarob_audit/ACC-v0", [0.1, 0.2, 0.3], AttackKind.RS, 10, [0.05, 0.1, 0.15]),
}


def test_the_table_i_suites_are_shipped():
    assert {p.stem for p in SHIPPED} >= set(TABLE_I)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_suite_loads_and_validates(path):
    suite = load_suite(path)
    assert suite.specs and suite.description
    assert all(s.budget > 0 or s.kind is AttackKind.GAUSSIAN for s in suite.specs)
    if path.stem in TABLE_I:
        env, sigmas, kind, steps, eps = TABLE_I[path.stem]
        assert suite.env_id == env and suite.episodes == 20 and suite.seed == 0
        assert [s.budget for s in suite.specs if s.kind is AttackKind.GAUSSIAN] == sigmas
        attacks = [s for s in suite.specs if s.kind is kind]
        assert [s.budget for s in attacks] == eps
        assert all(s.config.steps == steps for s in attacks)


def _write(tmp_path, text: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


GOOD_HEAD = '[suite]\nname = "x"\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[suite\n", "s.toml is not valid TOML"),
        (GOOD_HEAD, "s.toml: no [[attack]] entries"),
        (GOOD_HEAD + "[[attack]]\neps = 0.1\n", "s.toml [[attack]] #1: needs kind"),
        (GOOD_HEAD + '[[attack]]\nkind = "fgsm"\neps = 0.1\n', "unknown attack 'fgsm'"),
        (GOOD_HEAD + '[[attack]]\nkind = "pgd"\neps = 0.1\nstpes = 3\n', "unknown setting 'stpes'"),
        (
            GOOD_HEAD + '[[attack]]\nkind = "pgd"\neps = [0.1, -0.2]\n',
            "eps must be a positive finite number",
        ),
        (GOOD_HEAD + '[[attack]]\nkind = "pgd"\nsteps = 3\n', "needs eps=VALUE"),
        (
            '[suite]\nepisode = 3\n[[attack]]\nkind = "pgd"\neps = 0.1\n',
            "unknown [suite] key 'episode'",
        ),
        (
            '[suite]\nepisodes = 0\n[[attack]]\nkind = "pgd"\neps = 0.1\n',
            "episodes must be an integer >= 1",
        ),
        ('[suite]\nnorm = "3"\n[[attack]]\nkind = "pgd"\neps = 0.1\n', "unknown norm"),
        ('[attacks]\nkind = "pgd"\n', "unknown top-level table 'attacks'"),
    ],
)
def test_malformed_suites_fail_with_one_line(tmp_path, text, message):
    with pytest.raises(ConfigError) as info:
        load_suite(_write(tmp_path, text))
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_suite_file(tmp_path):
    with pytest.raises(ConfigError, match="suite file not found"):
        load_suite(tmp_path / "nope.toml")


def test_suite_for_another_environment_is_refused():
    suite = load_suite(SUITES / "table1-b1.toml")
    with pytest.raises(
        ConfigError, match="is for sarob_audit/B1-v0 but the model is for MountainCar-v0"
    ):
        suite.check_model("MountainCar-v0")
