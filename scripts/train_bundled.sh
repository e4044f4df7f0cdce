#!/usr/bin/env bash
# Retrain every bundled model from scratch, from the repository root:
#
#     bash scripts/train_bundled.sh
#
# Each nominal / certificate-guided pair shares its environment, grid, seed and step budget;
# only the robust options differ. Every checkpoint records the exact command below in its
# provenance (see `sarob-audit inspect NAME`), and a test checks that they still match.
# Measured results: docs/results.md (and docs/seeds.md for seeds 1-4, scripts/seed_study.py).
set -euo pipefail
cd "$(dirname "$0")/.."
rm -f sarob_audit/data/*.pt  # train refuses to overwrite a checkpoint

# Mountain Car, DQN (the robust model is the product's default model).
sarob-audit train --env MountainCar-v0 --algo dqn --steps 120000 --seed 0 --out sarob_audit/data/mountaincar-dqn-nominal.pt
sarob-audit train --env MountainCar-v0 --algo dqn --robust-k 0.8 --target-radius 0.035 --margin 0.1 --ramp 0.25,0.5 --steps 120000 --seed 0 --out sarob_audit/data/mountaincar-dqn-robust.pt

# ACC, DDPG (continuous acceleration; actions within 0.1 of each other count as the same).
sarob-audit train --env sarob_audit/ACC-v0 --algo ddpg --action-tau 0.1 --steps 20000 --seed 0 --out sarob_audit/data/acc-ddpg-nominal.pt
sarob-audit train --env sarob_audit/ACC-v0 --algo ddpg --robust-k 0.3 --target-radius 1.0 --ramp 0.25,0.5 --action-tau 0.1 --steps 20000 --seed 0 --out sarob_audit/data/acc-ddpg-robust.pt

# Pendulum, DDPG (torques within 1.0 of each other, a quarter of the +-2 range, count as the same).
sarob-audit train --env Pendulum-v1 --algo ddpg --action-tau 1.0 --steps 30000 --seed 0 --out sarob_audit/data/pendulum-ddpg-nominal.pt
sarob-audit train --env Pendulum-v1 --algo ddpg --robust-k 0.3 --target-radius 0.1 --ramp 0.25,0.5 --action-tau 1.0 --steps 30000 --seed 0 --out sarob_audit/data/pendulum-ddpg-robust.pt

# B1, PPO (continuous control u; controls within 0.1 of each other count as the same).
sarob-audit train --env sarob_audit/B1-v0 --algo ppo --action-tau 0.1 --lr 0.001 --steps 200000 --seed 0 --out sarob_audit/data/b1-ppo-nominal.pt
sarob-audit train --env sarob_audit/B1-v0 --algo ppo --robust-k 0.5 --target-radius 0.2 --ramp 0.25,0.5 --action-tau 0.1 --lr 0.001 --steps 200000 --seed 0 --out sarob_audit/data/b1-ppo-robust.pt

# MuJoCo (the [mujoco] extra), DDPG with TD3's options and 256x256 networks: a nominal and a
# certificate-guided pair on the abstraction layer, and a plain nominal policy with no layer
# (the paper's "DDPG" rows in Table III). Reacher, Hopper and Ant take TD3's published settings
# (the presets in sarob_audit/train/algorithms.py), with smaller step budgets than the presets'
# for Reacher (100,000 of 200,000) and Hopper (300,000 and 200,000 of 1,000,000), to fit a few
# CPU hours. The Hopper pair sees 64 cells a dimension of Hopper's grid. The plain Hopper model
# was trained when that grid had the narrower bounds of random policies alone (its inputs are
# scaled by the grid's box), so its command run today scales by the present box instead.
sarob-audit train --env InvertedPendulum-v5 --algo ddpg --hidden 256,256 --td3 --steps 20000 --seed 0 --out sarob_audit/data/invertedpendulum-ddpg-nominal.pt
sarob-audit train --env InvertedPendulum-v5 --algo ddpg --robust-k 0.5 --target-radius 0.05 --cells-per-state 1 --ramp 0.25,0.5 --hidden 256,256 --td3 --steps 20000 --seed 0 --out sarob_audit/data/invertedpendulum-ddpg-robust.pt
sarob-audit train --env InvertedPendulum-v5 --algo ddpg --hidden 256,256 --td3 --plain --steps 20000 --seed 0 --out sarob_audit/data/invertedpendulum-ddpg-plain.pt
sarob-audit train --env Reacher-v5 --algo ddpg --hidden 256,256 --td3 --steps 100000 --seed 0 --out sarob_audit/data/reacher-ddpg-nominal.pt
sarob-audit train --env Reacher-v5 --algo ddpg --robust-k 0.5 --target-radius 0.05 --cells-per-state 1 --pair-states 64 --ramp 0.25,0.5 --hidden 256,256 --td3 --steps 100000 --seed 0 --out sarob_audit/data/reacher-ddpg-robust.pt
sarob-audit train --env Reacher-v5 --algo ddpg --hidden 256,256 --td3 --plain --steps 100000 --seed 0 --out sarob_audit/data/reacher-ddpg-plain.pt
sarob-audit train --env Hopper-v5 --algo ddpg --cells 64 --hidden 256,256 --td3 --steps 300000 --seed 0 --out sarob_audit/data/hopper-ddpg-nominal.pt
sarob-audit train --env Hopper-v5 --algo ddpg --robust-k 0.5 --target-radius 0.05 --cells-per-state 1 --pair-states 64 --ramp 0.25,0.5 --cells 64 --hidden 256,256 --td3 --steps 300000 --seed 0 --out sarob_audit/data/hopper-ddpg-robust.pt
sarob-audit train --env Hopper-v5 --algo ddpg --hidden 256,256 --td3 --plain --steps 200000 --seed 0 --out sarob_audit/data/hopper-ddpg-plain.pt

# Atari (the [atari] extra): Nature-CNN DQN on the image layer (granularity 8), 10-step TD
# targets, on Freeway; about 35 and 80 minutes of one core (docs/images.md#freeway).
sarob-audit train --env ALE/Freeway-v5 --algo dqn --n-step 10 --steps 100000 --seed 0 --out sarob_audit/data/freeway-dqn-nominal.pt
sarob-audit train --env ALE/Freeway-v5 --algo dqn --robust-k 0.5 --n-step 10 --steps 100000 --seed 0 --out sarob_audit/data/freeway-dqn-robust.pt

# Every bundled model's default threat model: l_inf with range weights (U - L), the weights of
# the suites and the example report. Only the JSON description is rewritten; the recorded
# evaluations above were measured with unit weights and say so.
python scripts/set_default_threat.py --norm inf --weights range sarob_audit/data/*.pt
