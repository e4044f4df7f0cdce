"""Checkpoints: tensors plus a JSON description, never a pickled object.

A checkpoint is a ``torch.save`` file holding one plain dict::

    {"format": "sarob-audit/checkpoint", "schema_version": 1,
     "meta": "<JSON: kind, grid or observation box, action spec, architecture, environment,
              provenance>",
     "tensors": {"net.0.weight": Tensor, ..., "extra.critic.0.weight": Tensor, ...}}

It is read back with ``torch.load(weights_only=True)``, whose restricted unpickler accepts only
tensors and plain containers, so a file that smuggles in a Python object is refused rather than
executed. The network is rebuilt from its architecture spec, then the tensors are loaded into it.

The description's ``"kind"`` says which policy it holds: ``"layer"`` (an
:class:`~sarob_audit.core.policy.AbstractPolicy`: ``"grid"``, a network on the layer's ``2n``
values; a description without ``"kind"`` is one) or ``"plain"`` (a
:class:`~sarob_audit.core.policy.PlainPolicy`: ``"observation"``, a network on the raw ``n``
values).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import torch

from sarob_audit.core.grid import Grid
from sarob_audit.core.observation import ObservationBox
from sarob_audit.core.policy import (
    AbstractPolicy,
    ActionSpec,
    Extra,
    PlainPolicy,
    build_network,
    is_plain,
)
from sarob_audit.core.threat import DefaultThreat
from sarob_audit.errors import CheckpointError, ConfigError, GridError
from sarob_audit.models import bundled_models
from sarob_audit.serialize import atomic_path

FORMAT = "sarob-audit/checkpoint"
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class CheckpointSource:
    """Where a loaded policy came from."""

    path: Path
    """The file it was read from."""
    sha256: str
    """SHA-256 of its tensors (see :func:`tensor_sha256`)."""


def _tensors(policy: AbstractPolicy) -> dict[str, torch.Tensor]:
    out = {f"net.{k}": v.detach().cpu().contiguous() for k, v in policy.net.state_dict().items()}
    for name, extra in policy.extras.items():
        for k, v in extra.module.state_dict().items():
            out[f"extra.{name}.{k}"] = v.detach().cpu().contiguous()
    return out


def tensor_sha256(tensors: dict[str, torch.Tensor]) -> str:
    """SHA-256 over tensor names, dtypes, shapes and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def policy_sha256(policy: AbstractPolicy) -> str:
    """SHA-256 of the tensors a checkpoint of ``policy`` would hold."""
    return tensor_sha256(_tensors(policy))


def save(policy: AbstractPolicy, path: str | os.PathLike) -> Path:
    """Write ``policy`` to ``path`` atomically (temporary file, then rename)."""
    if policy.arch is None:
        raise CheckpointError(
            "this policy's network has no architecture spec, so it cannot be rebuilt on load: "
            "build it with AbstractPolicy.mlp or pass arch= to AbstractPolicy.from_network"
        )
    where = (
        {"kind": "plain", "observation": policy.observation.to_dict()}
        if is_plain(policy)
        else {"kind": "layer", "grid": policy.grid.to_dict()}
    )
    meta = {
        **where,
        "action": policy.action.to_dict(),
        "arch": policy.arch,
        "env_id": policy.env_id,
        "info": policy.info,
        "extras": {name: {"arch": e.arch, "info": e.info} for name, e in policy.extras.items()},
    }
    if policy.default_threat is not None:
        meta["threat"] = policy.default_threat.to_dict()
    payload = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "meta": json.dumps(meta, sort_keys=True),
        "tensors": _tensors(policy),
    }
    return torch_save_atomic(payload, path)


def torch_save_atomic(payload: dict, path: str | os.PathLike) -> Path:
    """``torch.save`` a plain dict of tensors and JSON strings to ``path`` atomically."""
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return Path(path)


def _read_payload(path: Path) -> dict:
    if not path.exists():
        raise CheckpointError(f"checkpoint not found: {path}")
    if path.is_dir():
        raise CheckpointError(f"checkpoint path is a directory, not a file: {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "Unsupported global" in str(exc):
            raise CheckpointError(
                f"refusing to load {path}: it holds pickled Python objects, which sarob-audit "
                "never unpickles (write checkpoints with sarob_audit.save)"
            ) from None
        raise CheckpointError(
            f"{path} is not a readable checkpoint (corrupt, or a plain pickle, which "
            "sarob-audit never unpickles)"
        ) from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(
            f"{path} is not a readable checkpoint (truncated or corrupt): {first}"
        ) from None
    except Exception as exc:  # any other failure of the restricted unpickler
        raise CheckpointError(
            f"{path} is not a readable checkpoint: {type(exc).__name__}"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(
            f"{path} is not a sarob-audit checkpoint (no '{FORMAT}' format marker)"
        )
    version = payload.get("schema_version")
    if version != SCHEMA_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint schema version {version!r}; this sarob-audit reads "
            f"version {SCHEMA_VERSION}"
        )
    return payload


def load_meta(path: str | os.PathLike) -> tuple[dict, dict[str, torch.Tensor]]:
    """The JSON description and the raw tensors of a checkpoint, without building a policy."""
    payload = _read_payload(Path(path))
    try:
        meta = json.loads(payload["meta"])
        tensors = dict(payload["tensors"])
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path} has a malformed description: {exc}") from None
    if not isinstance(meta, dict):
        raise CheckpointError(
            f"{path} has a malformed description: expected a JSON object, got {type(meta).__name__}"
        )
    if not all(isinstance(t, torch.Tensor) for t in tensors.values()):
        raise CheckpointError(f"{path} holds non-tensor values in its tensor table")
    return meta, tensors


def _check_extras(extras, path) -> dict:
    """``meta["extras"]``: a mapping from name to ``{"arch": ..., "info": ...}``."""
    if not isinstance(extras, dict):
        raise CheckpointError(
            f"{path}: 'extras' must be a JSON object, got {type(extras).__name__}"
        )
    for name, spec in extras.items():
        if not isinstance(spec, dict) or "arch" not in spec:
            raise CheckpointError(
                f"{path}: extra network {name!r} has no architecture spec ('arch')"
            )
    return extras


def _check_arch_fits(arch: dict, grid, action: ActionSpec, path) -> None:
    """The policy network reads the layer's ``2n`` values (a plain one the ``n`` raw values)
    and writes one value per action."""
    if arch.get("type") == "cnn":
        c, h, w = grid.obs_shape if getattr(grid, "is_image", False) else (grid.n, 0, 0)
        shape = [int(v) for v in arch.get("in_shape", [])]
        plain = isinstance(grid, ObservationBox)
        want = [c, h, w] if plain else [2 * c, h, w]  # raw frames, or the layer's bounds
        if not getattr(grid, "is_image", False) or shape != want:
            gives = "observations are" if plain else "grid's layer gives"
            raise CheckpointError(
                f"{path}: the CNN takes {shape} inputs but the {gives} "
                f"{want if getattr(grid, 'is_image', False) else [grid.n if plain else 2 * grid.n]}"
            )
        if int(arch.get("n_out", -1)) != action.size:
            raise CheckpointError(
                f"{path}: the network has {arch.get('n_out')} outputs but the action space has "
                f"size {action.size}"
            )
        return
    try:
        sizes = [int(v) for v in arch["sizes"]]
    except (KeyError, TypeError, ValueError):
        return  # build_network names what is wrong with the spec itself
    if len(sizes) < 2:
        return
    if isinstance(grid, ObservationBox) and sizes[0] != grid.n:
        raise CheckpointError(
            f"{path}: the network takes {sizes[0]} inputs but the observations have {grid.n} "
            "dimensions"
        )
    if isinstance(grid, Grid) and sizes[0] != 2 * grid.n:
        raise CheckpointError(
            f"{path}: the network takes {sizes[0]} inputs but the {grid.n}-D grid's layer "
            f"gives 2n = {2 * grid.n}"
        )
    if sizes[-1] != action.size:
        raise CheckpointError(
            f"{path}: the network has {sizes[-1]} outputs but the action space has size {action.size}"
        )


def _load_module(
    arch: dict, tensors: dict[str, torch.Tensor], prefix: str, path
) -> torch.nn.Module:
    module = build_network(arch)
    state = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise CheckpointError(f"{path}: tensors do not match the architecture: {first}") from None
    return module.eval()


def load(path: str | os.PathLike) -> AbstractPolicy | PlainPolicy:
    """Load a checkpoint written by :func:`save`, or a bundled model by name (as the command
    line's ``MODEL`` does: ``load("mountaincar-dqn-robust")``); raises
    :class:`CheckpointError` on any problem."""
    if isinstance(path, str) and path in bundled_models() and not Path(path).exists():
        path = bundled_models()[path]
    meta, tensors = load_meta(path)
    kind = meta.get("kind", "layer")
    if kind not in ("layer", "plain"):
        raise CheckpointError(f"{path}: unknown policy kind {kind!r} (known: layer, plain)")
    try:
        grid = (
            ObservationBox.from_dict(meta["observation"])
            if kind == "plain"
            else Grid.from_dict(meta["grid"])
        )
        action = ActionSpec.from_dict(meta["action"])
        arch = meta["arch"]
        extra_specs = _check_extras(meta.get("extras", {}), path)
    except GridError as exc:
        raise CheckpointError(f"{path}: invalid grid: {exc}") from None
    except KeyError as exc:
        raise CheckpointError(f"{path} description lacks the field {exc}") from None
    _check_arch_fits(arch, grid, action, path)
    net = _load_module(arch, tensors, "net.", path)
    extras = {
        name: Extra(
            spec["arch"],
            _load_module(spec["arch"], tensors, f"extra.{name}.", path),
            spec.get("info", {}),
        )
        for name, spec in extra_specs.items()
    }
    build = PlainPolicy if kind == "plain" else AbstractPolicy
    policy = build(
        grid,
        net,
        action,
        arch=arch,
        env_id=meta.get("env_id"),
        info=meta.get("info", {}),
        extras=extras,
    )
    policy.source = CheckpointSource(Path(path), tensor_sha256(tensors))
    if "threat" in meta:
        try:
            policy.default_threat = DefaultThreat.from_dict(meta["threat"])
        except ConfigError as exc:
            raise CheckpointError(f"{path}: invalid default threat model: {exc}") from None
    return policy.eval()
