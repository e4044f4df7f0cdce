"""The states to certify: read from ``.npy`` or ``.csv`` files, or visited in seeded episodes.

State collection lives here, above both ``certify`` and ``envs``, so that neither of those
packages imports the other's functions for it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sarob_audit.certify.document import StatesSource
from sarob_audit.errors import ConfigError, StateError


def file_source(path: str | Path) -> StatesSource:
    """Where states read by :func:`load_states` came from."""
    return StatesSource("file", path=str(path))


def load_states(path: str | Path) -> np.ndarray:
    """A ``(B, n)`` float64 array from a ``.npy`` file or a comma-separated ``.csv`` file.

    A ``.csv`` may start with one header line of non-numbers. ``.npy`` files are read with
    ``allow_pickle=False``.
    """
    path = Path(path)
    if not path.is_file():
        raise StateError(f"states file not found: {path}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        elif suffix == ".csv":
            with path.open(encoding="utf-8") as fh:
                first = fh.readline()
            skip = 0 if _is_numeric_row(first) else 1
            arr = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2, dtype=np.float64)
        else:
            raise StateError(
                f"states file {path} must end in .npy or .csv, not {suffix or '(none)'}"
            )
    except (ValueError, OSError, EOFError) as exc:
        first_line = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise StateError(f"cannot read states from {path}: {first_line}") from None
    if not np.issubdtype(np.asarray(arr).dtype, np.number):
        raise StateError(f"states in {path} are not numbers (dtype {arr.dtype})")
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise StateError(
            f"states in {path} must be a non-empty (B, n) table, got shape {arr.shape}"
        )
    return arr


def _is_numeric_row(line: str) -> bool:
    try:
        [float(v) for v in line.split(",")]
    except ValueError:
        return False
    return bool(line.strip())


def visited_states(
    policy,
    episodes: int,
    seed: int,
    *,
    table=None,
    strategy="auto",
    no_env_hint: str = "pass --states FILE to certify given states",
    executor=None,
) -> tuple[np.ndarray, StatesSource]:
    """States the policy acts on in ``episodes`` seeded episodes of its own environment.

    Returns the ``(B, n)`` states and where they came from.
    ``table`` / ``strategy``: the run's action table, as for
    :func:`~sarob_audit.envs.rollout.collect_states`. ``no_env_hint`` says what to do instead
    when the model names no environment. ``executor``: where the episodes run, one episode per
    unit (any block size gives the same states).
    """
    from sarob_audit.envs.rollout import collect_states

    if not policy.env_id:
        raise ConfigError(
            f"this model names no environment, so no episodes can be run: {no_env_hint}"
        )
    if episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {episodes}")
    roll = collect_states(
        policy,
        policy.env_id,
        episodes=episodes,
        seed=seed,
        table=table,
        strategy=strategy,
        executor=executor,
        block=None if executor is None else 1,
    )
    source = StatesSource(
        "episodes",
        env_id=policy.env_id,
        episodes=episodes,
        seed=seed,
        seeds=tuple(int(s) for s in roll.seeds),
        mean_return=float(np.mean(roll.returns)),
    )
    return roll.states, source
