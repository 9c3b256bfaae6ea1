#!/usr/bin/env bash
# Device call (issue 4), CentipedeSix `fast` at 4096 envs: first the update's per-op trace
# (profile_update.py --trace) for dense message passing, for `senders` (messages only from each
# edge type's senders) and for 0 propagation steps (the GNN left out); then the training program
# and the raw stepping it is compared with, traced and summed by training phase
# (experiments/profile_train.py); then the directed-edge program if time is left.
# carry [".whls"].
source experiments/device/setup.sh
mkdir -p "$OUT/profile_train" "$OUT/profile"
timeout 200 python3 experiments/profile_update.py --env CentipedeSix --num-envs 4096 --trace \
    --raw --variants dense:2:bf16x3:gather:node,senders:2:bf16x3:gather:node,dense:0:bf16x3:gather:node \
    --out "$OUT/profile" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/profile.log"
if [ "${TRAIN_PROFILE:-1}" = 1 ]; then  # TRAIN_PROFILE=0: the update profile alone (short calls)
  timeout 300 python3 experiments/profile_train.py --env CentipedeSix --num-envs 4096 \
      --out "$OUT/profile_train" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/profile_train.log"
fi
if [ "$SECONDS" -lt "${DIRECTED_IF_BEFORE:-400}" ]; then
  timeout $((590 - SECONDS)) python3 experiments/profile_train.py --env CentipedeSix \
      --num-envs 4096 --edge-direction directed --out "$OUT/profile_train" 2>&1 \
      | grep -v "Failed to import warp" | tee -a "$OUT/profile_train.log"
fi
