"""Measure bundled checkpoints' evaluations again with the current code and record the result,
rewriting only their JSON description (the tensors, and their SHA-256, stay as they are)::

    python scripts/rerecord_evaluation.py sarob_audit/data/hopper-ddpg-nominal.pt

For a change that moves float results in the last bits (for example how small batches are
evaluated), which can move a search's certificates. The same episodes and seed as recorded are
used; the old and new summary numbers are printed side by side.
"""

from __future__ import annotations

import argparse
import json

import torch

from sarob_audit.core.checkpoint import load, load_meta, tensor_sha256, torch_save_atomic
from sarob_audit.core.policy import is_image
from sarob_audit.train.provenance import evaluate

SHOWN = ("mean_return", "median_certificate", "mean_certificate", "exact_share")


def rerecord(path: str) -> None:
    policy = load(path)
    if is_image(policy):
        raise SystemExit(f"{path}: image models are evaluated by train/dqn_image.py")
    old = policy.info["evaluation"]
    new = evaluate(policy, policy.env_id, episodes=old["episodes"], seed=old["seed"])
    payload = torch.load(path, map_location="cpu", weights_only=True)
    meta, tensors = load_meta(path)
    before = tensor_sha256(tensors)
    meta["info"]["evaluation"] = new
    payload["meta"] = json.dumps(meta, sort_keys=True)
    torch_save_atomic(payload, path)
    assert tensor_sha256(load_meta(path)[1]) == before, f"{path}: tensors changed"
    for key in SHOWN:
        if key in old or key in new:
            print(f"{path}: {key} {old.get(key)} -> {new.get(key)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+")
    for path in parser.parse_args().paths:
        rerecord(path)


if __name__ == "__main__":
    main()
