"""Smoke tests of the experiment scripts (Table I and the granularity study) on tiny settings."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sarob_audit import AbstractPolicy, save
from sarob_audit.core.policy import ActionSpec
from sarob_audit.envs.defaults import default_grid

REPO = Path(__file__).resolve().parents[2]


def _model(folder: Path, name: str, env_id: str, seed: int) -> None:
    grid = default_grid(env_id)
    if env_id == "MountainCar-v0":
        policy = AbstractPolicy.mlp(grid, (8,), 3, env_id=env_id, seed=seed)
    else:
        action = ActionSpec.continuous([-1.0], [1.0], tau=0.05)
        policy = AbstractPolicy.mlp(grid, (8,), action=action, env_id=env_id, seed=seed)
    policy.info = {"command": "test fixture", "steps": 0}
    save(policy, folder / f"{name}.pt")


@pytest.fixture
def models(tmp_path, monkeypatch):
    """Mountain Car and B1 pairs, and a lone Pendulum nominal model; RS cache kept in tmp."""
    monkeypatch.setenv("SAROB_AUDIT_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "models"
    folder.mkdir()
    _model(folder, "mountaincar-dqn-nominal", "MountainCar-v0", 0)
    _model(folder, "mountaincar-dqn-robust", "MountainCar-v0", 1)
    _model(folder, "b1-ddpg-nominal", "sarob_audit/B1-v0", 0)
    _model(folder, "b1-ddpg-robust", "sarob_audit/B1-v0", 1)
    _model(folder, "pendulum-ddpg-nominal", "Pendulum-v1", 0)
    return folder


TINY = ["--episodes", "2", "--seed", "3", "--max-steps", "8", "--quiet"]
RS_TINY = ["--rs-training", "train_steps=10,data_episodes=2"]


def test_table1_writes_rows_next_to_the_papers(table1, models, tmp_path):
    out = tmp_path / "docs" / "table1.md"
    argv = ["--models", str(models), "--out", str(out), *TINY, *RS_TINY]
    assert table1.main(argv) == 0
    md = out.read_text(encoding="utf-8")
    assert md.splitlines()[0] == "# SaRob Table I, reproduced"
    assert "$ python scripts/table1.py --models" in md
    assert md.index("### Mountain Car") < md.index("### B1")
    for label in ("Nominal (ours)", "SaRob (ours)", "Nominal (paper)", "SARob (paper)"):
        assert md.count(f"| {label} |") >= 2, label
    assert "| Nominal (paper) | -108.2 ± 4.1 | -112.6 ± 12.0 |" in md
    assert "| SARob (paper) | -117.7 ± 0.9 |" in md
    assert "PGD ε=0.05 (50 steps)" in md and "RS ε=1.2 (50 steps)" in md
    assert "Pendulum (Pendulum-v1): no `pendulum-<algo>-nominal`" in md
    assert "ACC (sarob_audit/ACC-v0): no `acc-<algo>-nominal`" in md
    assert "checkpoint without its partner: `pendulum-ddpg-nominal`" in md
    assert "cut after 8 steps" in md
    assert "train_steps=10, data_episodes=2" in md
    assert "## Why our numbers differ from the paper's" in md
    # a certificate row per pair
    assert (
        len(re.findall(r"\| l_inf, state units \| (?:[0-9.e+-]+|inf) \(\d+ states\) \|", md)) == 2
    )
    assert not [p for p in out.parent.iterdir() if p.name != "table1.md"]  # no temp file left


def test_table1_both_models_share_seeds_and_render_what_was_measured(table1, models, tmp_path):
    table = table1.build_table(
        models=models,
        suites=REPO / "attacks",
        episodes=2,
        seed=5,
        envs=("mountaincar",),
        rs_training={"train_steps": 10, "data_episodes": 2},  # the suite's RS rows, cheaply
        max_steps=6,
        log=lambda *_: None,
    )
    (res,) = table.results
    assert res.nominal.clean.stats.lengths.tolist() == [6, 6]
    assert res.nominal.clean.rng_seed == res.robust.clean.rng_seed == (5,)
    assert table.missing == ()  # filtered to Mountain Car, which has a pair
    md = table1.render_markdown(table)
    r = res.robust.rows["pgd eps=0.03 steps=50"]
    assert f"{r.mean:.1f} ± {r.std:.1f}" in md
    assert res.nominal.violations == res.robust.violations == 0


def _measured(md: str) -> list[str]:
    """The Markdown without what a run does not fix: its command line and its timings."""
    timed = re.compile(r"^\$ python|Wall time of this run|evaluated in \d+ s")
    return [line for line in md.splitlines() if not timed.search(line)]


def test_table1_on_ray_is_the_same_table(table1, models, tmp_path, ray_instance):
    pages = []
    for backend in ("local", "ray"):
        out = tmp_path / f"{backend}.md"
        argv = ["--models", str(models), "--out", str(out), "--env", "mountaincar"]
        assert table1.main([*argv, *TINY, *RS_TINY, "--backend", backend]) == 0
        pages.append(out.read_text(encoding="utf-8"))
    assert "--backend ray" in pages[1] and "| SaRob (ours) |" in pages[1]
    assert _measured(pages[0]) == _measured(pages[1])


def test_table1_tally_compares_means_as_the_table_shows_them(table1):
    # -6.2 and -6.2 are equal to the reader, whatever their later digits.
    assert table1._tally([-6.21, -5.0, None], [-6.24, -6.0, -1.0]) == (1, 1, 0)
    assert table1._tally([-6.26], [-6.24]) == (0, 0, 1)


def test_committed_table1_carries_the_scripts_current_prose(table1):
    assert table1.WHY_DIFFERENT in (REPO / "docs" / "table1.md").read_text(encoding="utf-8")


def test_table1_bad_input_is_one_line(table1, models, tmp_path, capsys):
    out = tmp_path / "t.md"
    assert table1.main(["--models", str(models), "--out", str(out), "--env", "lunar"]) == 2
    assert "--env 'lunar' is not a Table I environment" in capsys.readouterr().err
    assert table1.main(["--out", str(out), "--rs-training", "steps=3"]) == 2
    assert "--rs-training: expected key=value" in capsys.readouterr().err
    assert not out.exists()


def test_table1_refuses_a_suite_that_left_the_papers_settings(table1, models, tmp_path, capsys):
    suites = tmp_path / "suites"
    suites.mkdir()
    text = (REPO / "attacks" / "table1-mountaincar.toml").read_text(encoding="utf-8")
    (suites / "table1-mountaincar.toml").write_text(text.replace("0.05]", "0.07]"))
    argv = ["--models", str(models), "--suites", str(suites), "--out", str(tmp_path / "t.md")]
    assert table1.main([*argv, "--env", "mountaincar", *TINY]) == 2
    assert "but the paper's Table I has" in capsys.readouterr().err


def test_granularity_trains_three_grids_and_writes_their_rows(granularity, tmp_path):
    out = tmp_path / "granularity.md"
    argv = ["--steps", "300", "--episodes", "1", "--max-steps", "8", "--out", str(out), "--quiet"]
    assert granularity.main(argv) == 0
    md = out.read_text(encoding="utf-8")
    assert "$ python scripts/granularity.py --steps 300" in md
    k = granularity.BUNDLED_ROBUST.k  # the default model's recorded objective
    assert f"k = {k:g}" in md and "300 environment steps" in md
    for g, shape in (
        ("(0.1, 0.01)", "18x14"),
        ("(0.05, 0.005)", "36x28"),
        ("(0.025, 0.0025)", "72x56"),
    ):
        assert f"| {g} | {shape} | SaRob (k = {k:g}) |" in md
        assert f"| {g} | {shape} | nominal (k = 1) |" in md
    assert "Gaussian σ=0.06" in md and "PGD ε=0.01 (50 steps)" in md
    assert md.count("no consistency violation") == 6


def test_granularity_models_share_seed_and_budget_and_differ_in_grid(granularity, tmp_path):
    table = granularity.build_table(
        granularities=((0.1, 0.01), (0.2, 0.02)),
        steps=200,
        seed=4,
        episodes=1,
        nominal=False,
        max_steps=5,
        save_dir=tmp_path,
        log=lambda *_: None,
    )
    assert [r.grid.shape for r in table.runs] == [(18, 14), (9, 7)]
    k, radius = granularity.BUNDLED_ROBUST.k, granularity.BUNDLED_ROBUST.target_radius
    assert [r.k for r in table.runs] == [k, k]  # the default model's objective
    assert table.steps == 200 and table.seed == 4
    saved = sorted(p.name for p in tmp_path.glob("*.pt"))
    assert saved == ["mountaincar-dqn-robust-g18x14.pt", "mountaincar-dqn-robust-g9x7.pt"]
    md = granularity.render_markdown(table)
    assert "nominal (k = 1)" not in md
    cells = f"({radius / 0.2:.3g}, {radius / 0.02:.3g}) on the (0.2, 0.02) grid"
    assert cells in md  # the target radius in cells of 0.2 and 0.02


def test_granularity_refuses_a_grid_that_does_not_divide(granularity, tmp_path, capsys):
    out = tmp_path / "g.md"
    assert granularity.main(["--granularity", "0.07,0.005", "--out", str(out), "--quiet"]) == 3
    assert "0.07" in capsys.readouterr().err
    assert not out.exists()
