"""Image episodes under attack are seeded blocks of work: rows do not depend on the schedule."""

import gymnasium
import numpy as np
from gymnasium.wrappers import TimeLimit

from sarob_audit.audit.images import EpisodeUnit, ImageAuditConfig, episode_rows, play_episodes
from sarob_audit.envs.atari import make_image_env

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


LENGTHS = (9, 21, 14, 30, 5, 17)  # game i is cut after LENGTHS[i] steps


class Recorded(gymnasium.Wrapper):
    """Keeps the actions it is given in ``log``."""

    def __init__(self, env, log: list) -> None:
        super().__init__(env)
        self.log = log

    def step(self, action):
        self.log.append(int(action))
        return self.env.step(action)


def _cut_games(monkeypatch, first: int) -> dict[int, list]:
    """Make the audit's environments end game ``first + k`` (the k-th made) after its
    LENGTHS entry; returns the actions each game was given, by game."""
    import sarob_audit.audit.images as images

    made, actions = iter(range(first, len(LENGTHS))), {}

    def make(env_id):
        i = next(made)
        return Recorded(TimeLimit(make_image_env(env_id), LENGTHS[i]), actions.setdefault(i, []))

    monkeypatch.setattr(images, "make_image_env", make)
    return actions


def test_games_of_different_lengths_in_one_block_play_as_they_do_alone(tiny_policy, monkeypatch):
    # an action that depends on every pixel, so that a game handed another's action shows
    def act(frames):
        flat = np.asarray(frames, dtype=np.int64).reshape(len(frames), -1)
        return (flat * np.arange(1, flat.shape[1] + 1)).sum(axis=1) % 3

    monkeypatch.setattr(tiny_policy, "act", act)
    config = ImageAuditConfig(budgets=(), episodes=len(LENGTHS), seed=2)
    shared = (tiny_policy, config, ENV)
    together = _cut_games(monkeypatch, 0)
    block, _ = play_episodes(shared, EpisodeUnit("clean", 0.0, 0, len(LENGTHS)))
    alone, apart = [], {}
    for i in range(len(LENGTHS)):
        given = _cut_games(monkeypatch, i)
        alone += play_episodes(shared, EpisodeUnit("clean", 0.0, i))[0]
        apart |= given
    assert [g[1] for g in alone] == list(LENGTHS)
    assert together == apart  # every game got its own actions, step for step
    assert [g[:2] for g in block] == [g[:2] for g in alone]
