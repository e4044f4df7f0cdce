"""Image episodes under attack are seeded units of work: no row or episode depends on another."""

import numpy as np

from sarob_audit.audit.images import EpisodeUnit, ImageAuditConfig, episode_rows, play_episode

ENV = "sarob_audit/Pixels-v0"


class Reversed:
    """An executor that runs the units last first (any schedule must give the same rows)."""

    def map(self, fn, units, *, shared=None, bar=None, sizes=None):
        return [fn(shared, u) for u in reversed(units)][::-1]


def _numbers(rows):
    return [
        (r.attack, r.eps_pixels, r.mean_return, r.std_return, r.steps, r.action_change_rate)
        for r in rows
    ]


def test_rows_do_not_depend_on_the_schedule_or_on_other_episodes(tiny_policy):
    config = ImageAuditConfig(budgets=(3.0, 40.0), episodes=2, max_steps=25, seed=5)
    rows = episode_rows(tiny_policy, config, ENV)
    assert [(r.attack, r.eps_pixels) for r in rows] == [("clean", 0.0), ("pgd", 3.0), ("pgd", 40.0)]
    assert _numbers(episode_rows(tiny_policy, config, ENV, executor=Reversed())) == _numbers(rows)
    # episode 1 of the PGD row alone, as a remote worker would run it, gives its share of the row
    shared = (tiny_policy, config, ENV)
    first, second = (play_episode(shared, EpisodeUnit("pgd", 40.0, i)) for i in (0, 1))
    assert rows[2].mean_return == np.mean([first[0], second[0]])
    assert rows[2].steps == first[1] + second[1]
    assert rows[2].action_change_rate == (first[2] + second[2]) / rows[2].steps
    assert rows[2].action_change_rate > 0  # a 40-level budget flips some actions of this net
