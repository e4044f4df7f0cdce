#!/usr/bin/env bash
# Retrain every bundled model from scratch, from the repository root:
#
#     bash scripts/train_bundled.sh
#
# Each nominal / certificate-guided pair shares its environment, grid, seed and step budget;
# only the robust options differ. Every checkpoint records the exact command below in its
# provenance (see `sarob-audit inspect NAME`), and a test checks that they still match.
# Measured results: docs/results.md.
set -euo pipefail
cd "$(dirname "$0")/.."

# Mountain Car, DQN (the robust model is the product's default model).
sarob-audit train --env MountainCar-v0 --algo dqn --steps 120000 --seed 0 --out sarob_audit/data/mountaincar-dqn-nominal.pt
sarob-audit train --env MountainCar-v0 --algo dqn --robust-k 0.9 --target-radius 0.03 --margin 0.1 --ramp 0.25,0.5 --steps 120000 --seed 0 --out sarob_audit/data/mountaincar-dqn-robust.pt
