"""Record a default threat model in checkpoints, rewriting only their JSON description.

    python scripts/set_default_threat.py --norm inf --weights range sarob_audit/data/*.pt

The tensors are copied as they are (their SHA-256, which every report quotes, is unchanged);
commands then use this norm and these weights when neither the command line nor a suite
names any.
"""

from __future__ import annotations

import argparse
import json

import torch

from sarob_audit.core.checkpoint import load_meta, tensor_sha256, torch_save_atomic
from sarob_audit.core.threat import DefaultThreat, Norm, Weights


def set_default_threat(path: str, threat: DefaultThreat) -> str:
    """Rewrite ``path``'s description with ``threat``; returns the unchanged tensor hash."""
    payload = torch.load(path, map_location="cpu", weights_only=True)
    meta, tensors = load_meta(path)
    before = tensor_sha256(tensors)
    meta["threat"] = threat.to_dict()
    payload["meta"] = json.dumps(meta, sort_keys=True)
    torch_save_atomic(payload, path)
    after = tensor_sha256(load_meta(path)[1])
    assert after == before, f"{path}: tensors changed"
    return after


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--norm", default="inf")
    parser.add_argument("--weights", default="range")
    parser.add_argument("paths", nargs="+")
    args = parser.parse_args()
    threat = DefaultThreat(Norm.parse(args.norm), Weights.parse(args.weights))
    for path in args.paths:
        print(f"{path}: {threat.describe} (tensors {set_default_threat(path, threat)[:12]})")


if __name__ == "__main__":
    main()
