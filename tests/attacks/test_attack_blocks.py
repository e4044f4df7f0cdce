"""run_attacks gives the same document for every block of episodes per unit of work.

Each episode draws from its own stream, so how the episodes of a row are cut into blocks (and
how many workers run them) only changes the schedule, never a number.
"""

from __future__ import annotations

from sarob_audit.attacks import attack_document, parse, run_attacks
from sarob_audit.attacks.episodes import default_block
from sarob_audit.backends import LocalExecutor
from sarob_audit.envs.defaults import make_env

SPECS = (
    *parse("pgd", "eps=0.05,steps=3"),
    *parse("gaussian", "sigma=0.02"),
    *parse("random", "eps=0.03,corners=true"),
)


class CountingExecutor(LocalExecutor):
    """Runs units here, says it has ``workers`` workers, and records each map's unit count."""

    def __init__(self, workers: int = 1, episodes_per_task: int | None = None) -> None:
        self.workers, self.episodes_per_task, self.units = workers, episodes_per_task, []

    def map(self, fn, units, **kw):
        self.units.append(len(units))
        return super().map(fn, units, **kw)


def short_env():
    return make_env("MountainCar-v0", max_episode_steps=40)


def document(policy, specs=SPECS, episodes=5, **kw) -> dict:
    report = run_attacks(policy, specs, episodes=episodes, seed=2, env=short_env, **kw)
    doc = attack_document(report)
    doc.pop("timing")
    return doc


def test_every_block_size_and_cut_gives_the_same_document(mc_policy):
    whole = document(mc_policy)
    assert len(whole["results"]) == len(SPECS) and whole["consistency"]["checked_steps"] > 0
    assert document(mc_policy, block=1) == whole
    rows = 1 + len(SPECS) + 1  # clean, the specs, the random baseline of pgd
    told = CountingExecutor(episodes_per_task=2)
    assert document(mc_policy, executor=told) == whole
    assert told.units[-1] == rows * 3  # blocks of 2, 2 and 1 episodes per row, in one map
    two = CountingExecutor(workers=2)
    assert document(mc_policy, executor=two) == whole
    assert two.units[-1] == rows  # more rows than twice the workers: a whole row per unit


def test_few_rows_are_cut_to_fill_the_workers(mc_policy):
    pgd = parse("pgd", "eps=0.05,steps=3")  # rows: clean, pgd, its random baseline
    two = CountingExecutor(workers=2)
    assert document(mc_policy, pgd, 4, executor=two) == document(mc_policy, pgd, 4)
    assert two.units[-1] == 3 * 2  # two blocks of 2 episodes per row


def test_default_block_fills_the_workers():
    assert default_block(20, rows=3, workers=1) == 20
    assert default_block(20, rows=1, workers=2) == 10
    assert default_block(20, rows=3, workers=2) == 10
    assert default_block(20, rows=4, workers=2) == 20
    assert default_block(7, rows=1, workers=16) == 1
