#!/usr/bin/env bash
# Device call (issue 4): trace the CentipedeSix `fast` training program at 4096 envs and the raw
# stepping it is compared with, summed by training phase (experiments/profile_train.py); then
# the update's per-op trace (profile_update.py --trace), with 0 propagation steps beside 2 to
# isolate the GNN; then the directed-edge program if time is left. carry [".whls"].
source experiments/device/setup.sh
mkdir -p "$OUT/profile_train" "$OUT/profile"
timeout 330 python3 experiments/profile_train.py --env CentipedeSix --num-envs 4096 \
    --out "$OUT/profile_train" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/profile_train.log"
timeout 120 python3 experiments/profile_update.py --env CentipedeSix --num-envs 4096 --trace \
    --variants dense:2:bf16x3:gather:node,dense:0:bf16x3:gather:node \
    --out "$OUT/profile" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/profile.log"
if [ "$SECONDS" -lt "${DIRECTED_IF_BEFORE:-360}" ]; then
  timeout $((590 - SECONDS)) python3 experiments/profile_train.py --env CentipedeSix \
      --num-envs 4096 --edge-direction directed --out "$OUT/profile_train" 2>&1 \
      | grep -v "Failed to import warp" | tee -a "$OUT/profile_train.log"
fi
