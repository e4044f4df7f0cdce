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

    A ``.csv`` holds one state a line, its numbers separated by commas, semicolons or spaces
    (:func:`read_csv`), and may start with one header line of non-numbers. ``.npy`` files are
    read with ``allow_pickle=False``.
    """
    path = Path(path)
    if not path.is_file():
        raise StateError(f"states file not found: {path}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        elif suffix == ".csv":
            arr = read_csv(path)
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


def _split(line: str) -> list[str]:
    """A line's fields: split at semicolons, else at commas, else at white space."""
    for sep in (";", ","):
        if sep in line:
            return [v.strip() for v in line.split(sep)]
    return line.split()


def _numbers(fields: list[str]) -> list[float] | None:
    try:
        return [float(v) for v in fields]
    except ValueError:
        return None


def read_csv(path: Path) -> np.ndarray:
    """The ``(B, n)`` states of a text table; every error names the file line it is on.

    Blank lines are skipped; the first non-blank line may be a header (words, not numbers). Every other line must hold ``n`` finite numbers.
    """
    rows: list[list[float]] = []
    width_line = 0
    with path.open(encoding="utf-8") as fh:
        for number, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            fields = _split(line)
            values = _numbers(fields)
            if values is None:
                if not rows and not width_line and any(c.isalpha() for c in line):
                    width_line = -number  # a header: remembered so a second one is an error
                    continue
                bad = next(v for v in fields if _numbers([v]) is None)
                hint = " (write decimals with a point)" if "," in bad else ""
                raise StateError(f"states file {path} line {number}: {bad!r} is not a number{hint}")
            bad_dims = [j for j, v in enumerate(values) if not np.isfinite(v)]
            if bad_dims:
                raise StateError(
                    f"states file {path} line {number}: dimension {bad_dims[0]} is "
                    f"{values[bad_dims[0]]} (states must be finite)"
                )
            if rows and len(values) != len(rows[0]):
                raise StateError(
                    f"states file {path} line {number} has {len(values)} numbers, "
                    f"line {width_line} has {len(rows[0])}"
                )
            if not rows:
                width_line = number
            rows.append(values)
    if not rows:
        raise StateError(f"states file {path} holds no states (one state a line, e.g. -0.5,0.0)")
    return np.array(rows, dtype=np.float64)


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
