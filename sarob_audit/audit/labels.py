"""Names of state dimensions and discrete actions, from the environment's defaults."""

from __future__ import annotations


def _defaults(env_id: str | None):
    from sarob_audit.envs.defaults import DEFAULTS

    return DEFAULTS.get(env_id or "")


def state_labels(env_id: str | None, n: int) -> tuple[str, ...] | None:
    """Names of the state dimensions from the environment's defaults, when they fit ``n``."""
    d = _defaults(env_id)
    names = None if d is None else d.state_labels
    return tuple(names) if names and len(names) == n else None


def action_labels(env_id: str | None) -> tuple[str, ...] | None:
    """Names of the discrete actions from the environment's defaults."""
    d = _defaults(env_id)
    return None if d is None or not d.action_labels else tuple(d.action_labels)
