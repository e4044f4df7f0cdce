"""Image episodes under attack are seeded blocks of work: rows do not depend on the schedule."""

import numpy as np

from sarob_audit.audit.images import EpisodeUnit, ImageAuditConfig, episode_rows, play_episodes

ENV = "sarob_audit/Pixels-v0"


class Reversed:
    """An executor that runs the units last first (any schedule must give the same rows)."""

    def __init__(self):
        self.units = []

    def map(self, fn, units, *, shared=None, bar=None, sizes=None):
        self.units += list(units)
        return [fn(shared, u) for u in reversed(units)][::-1]


def _numbers(rows):
    return [
        (r.attack, r.eps_pixels, r.mean_return, r.std_return, r.steps, r.action_change_rate)
        for r in rows
    ]


def test_rows_do_not_depend_on_the_schedule(tiny_policy):
    config = ImageAuditConfig(budgets=(3.0, 40.0), episodes=3, max_steps=25, seed=5, lockstep=2)
    rows = episode_rows(tiny_policy, config, ENV)
    assert [(r.attack, r.eps_pixels) for r in rows] == [("clean", 0.0), ("pgd", 3.0), ("pgd", 40.0)]
    backwards = Reversed()
    assert _numbers(episode_rows(tiny_policy, config, ENV, executor=backwards)) == _numbers(rows)
    # each row in blocks of at most `lockstep` episodes, the same blocks in every row
    assert [(u.attack, u.first, u.count) for u in backwards.units[:2]] == [
        ("clean", 0, 2),
        ("clean", 2, 1),
    ]
    assert len(backwards.units) == 6


def test_a_block_gives_each_of_its_episodes_and_the_row_is_their_union(tiny_policy):
    config = ImageAuditConfig(budgets=(40.0,), episodes=2, max_steps=25, seed=5)
    rows = episode_rows(tiny_policy, config, ENV)
    games, seconds = play_episodes((tiny_policy, config, ENV), EpisodeUnit("pgd", 40.0, 0, 2))
    assert len(games) == 2 and seconds > 0
    assert rows[1].mean_return == np.mean([g[0] for g in games])
    assert rows[1].steps == sum(g[1] for g in games)
    assert rows[1].action_change_rate == sum(g[2] for g in games) / rows[1].steps
    assert rows[1].action_change_rate > 0  # a 40-level budget flips some actions of this net
    # the clean row's episodes are the policy's own seeded games, one at a time or together
    alone = [
        play_episodes((tiny_policy, config, ENV), EpisodeUnit("clean", 0.0, i))[0][0]
        for i in (0, 1)
    ]
    assert [g[:2] for g in alone] == [
        g[:2] for g in play_episodes((tiny_policy, config, ENV), EpisodeUnit("clean", 0.0, 0, 2))[0]
    ]
