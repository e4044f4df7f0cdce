"""ReplayRound.draw: which batch rows are searched for robust pairs (TD3's delayed actor
updates skip batches; ``pair_states`` searches the first rows of each batch)."""

import numpy as np
import pytest

from sarob_audit.errors import ConfigError
from sarob_audit.train.common import ReplayBuffer, ReplayRound
from sarob_audit.train.ddpg import DDPGConfig
from sarob_audit.train.settings import RobustConfig


class RecordingGuide:
    """Stands in for CertificateGuide: records what is searched, one block per ``size`` rows."""

    def __init__(self):
        self.calls = []

    def round_blocks(self, states, cells, radius, size):
        self.calls.append((states.copy(), size))
        return [states[i : i + size] for i in range(0, len(states), size)]


def filled_buffer(rows=50):
    buffer = ReplayBuffer(rows, 2, 1)
    for i in range(rows):
        s = np.array([i, -i], dtype=np.float64)
        buffer.add(s, [0, 0], np.zeros(4, np.float32), [0.0], 0.0, np.zeros(4, np.float32), False)
    return buffer


def config(**robust):
    rc = RobustConfig(k=0.5, target_radius=0.1, **robust)
    return DDPGConfig(env_id="Pendulum-v1", batch_size=8, gradient_steps=3, robust=rc)


@pytest.mark.parametrize("pair_states", [0, 3, 20])
def test_only_due_batches_and_their_first_rows_are_searched(pair_states):
    cfg, guide = config(pair_states=pair_states), RecordingGuide()
    rnd = ReplayRound.draw(filled_buffer(), guide, cfg, 10, np.random.default_rng(0), [1, 0, 1])
    searched = cfg.robust.searched(8)
    assert searched == (8 if pair_states in (0, 20) else 3)
    ((states, size),) = guide.calls
    expected = np.concatenate([rnd.states[0:searched], rnd.states[16 : 16 + searched]])
    assert size == searched and np.array_equal(states, expected)
    assert rnd.pairs[1] is None and rnd.pair_block(1, {"pairs": 0}) is None
    assert np.array_equal(rnd.pairs[2], rnd.states[16 : 16 + searched])


def test_no_due_batch_searches_nothing():
    guide = RecordingGuide()
    rnd = ReplayRound.draw(
        filled_buffer(), guide, config(), 10, np.random.default_rng(0), [0, 0, 0]
    )
    assert guide.calls == [] and rnd.pairs is None


def test_negative_pair_states_are_refused():
    with pytest.raises(ConfigError, match="pair states must be >= 0"):
        RobustConfig(pair_states=-1).validate()
