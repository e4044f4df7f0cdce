"""scripts/constant_baseline.py on the tiny catch game."""

from __future__ import annotations

import numpy as np
import pytest

from sarob_audit.envs.atari import PIXELS_ID, make_image_env


def _played(action: int, episodes: int, seed: int) -> list[float]:
    """The same games played by hand: the action on every step of game i, reset with seed + i."""
    env = make_image_env(PIXELS_ID)
    returns = []
    for i in range(episodes):
        env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(action)
            total, done = total + float(r), term or trunc
        returns.append(total)
    env.close()
    return returns


def test_each_row_is_the_action_played_on_every_step(constant_baseline):
    rows = constant_baseline.baseline(PIXELS_ID, [0, 2], episodes=4, seed=3)
    assert [r["action"] for r in rows] == [0, 2]
    for row in rows:
        assert row["returns"] == _played(row["action"], 4, 3)
        assert row["mean"] == pytest.approx(np.mean(row["returns"]))
    assert rows[0]["returns"] != rows[1]["returns"]  # the actions differ on these seeds


def test_cli_prints_every_action_and_rejects_bad_input(constant_baseline, capsys):
    assert constant_baseline.main(["--env", PIXELS_ID, "--episodes", "2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split("always action ")[1][0] for line in lines] == ["0", "1", "2"]
    for argv, message in (
        (["--env", PIXELS_ID, "--action", "3"], "has actions 0 to 2, got 3"),
        (["--env", PIXELS_ID, "--episodes", "0"], "--episodes must be at least 1"),
        (["--env", "CartPole-v1"], "is not an image game"),
    ):
        with pytest.raises(SystemExit) as stop:
            constant_baseline.main(argv)
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
