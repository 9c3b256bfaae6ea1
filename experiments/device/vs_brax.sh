#!/usr/bin/env bash
# Device call: Brax's PPO beside this project's MLP and NerveNet on CentipedeSix (fast physics,
# 4096 envs), one process, one card (experiments/vs_brax.py). The record comes back under
# $OUT/vs_brax/, the log as $OUT/vs_brax.log.
#   carry [".whls"] with brax, jaxopt, ml-collections, absl-py and etils wheels beside MJX's.
source experiments/device/setup.sh
python3 experiments/vs_brax.py --env "${ENV:-CentipedeSix}" --profile fast \
    --num-envs "${NUM_ENVS:-4096}" --steps "${STEPS:-3e6}" --reset-pool "${RESET_POOL:-0}" \
    --out "$OUT/vs_brax" 2>&1 \
    | grep -v "Failed to import warp" | tee "$OUT/vs_brax.log"
