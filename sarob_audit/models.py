"""Bundled checkpoints, and resolving the MODEL argument of every command.

``MODEL`` may be a path to a checkpoint or the name of a bundled model. With no ``MODEL`` the
commands use :data:`DEFAULT_MODEL`, so a first command shows a real result.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from sarob_audit.errors import CheckpointError

#: Name of the bundled model used when no MODEL is given.
DEFAULT_MODEL = "mountaincar-dqn-robust"


def bundled_dir() -> Path:
    return Path(str(resources.files("sarob_audit") / "data"))


def bundled_models() -> dict[str, Path]:
    """Bundled model names and their files (``sarob_audit/data/<name>.pt``)."""
    folder = bundled_dir()
    return {p.stem: p for p in sorted(folder.glob("*.pt"))} if folder.is_dir() else {}


def resolve_model(model: str | None) -> Path:
    """A checkpoint path for a path, a bundled name, or ``None`` (the default model)."""
    name = model or DEFAULT_MODEL
    bundled = bundled_models()
    if name in bundled:
        return bundled[name]
    path = Path(name)
    if path.exists() or model is not None:
        if not path.exists():
            known = ", ".join(bundled) or "none"
            raise CheckpointError(f"checkpoint not found: {path} (bundled models: {known})")
        return path
    raise CheckpointError(
        f"the bundled default model '{DEFAULT_MODEL}' is missing from this installation: "
        "pass a checkpoint path, or reinstall the package"
    )
