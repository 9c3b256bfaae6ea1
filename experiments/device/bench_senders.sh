#!/usr/bin/env bash
# Device call (issue 4): `senders` message passing (messages only from each edge type's senders)
# against `dense`, CentipedeSix `fast` at 4096 envs, raw stepping and training in one process
# (the train / raw target); then the update's trace for both if time is left.
#   carry [".whls"] with checkpoints/ parked; BENCH_S caps the bench, PROFILE_IF_BEFORE (s)
#   skips the trace when late; MP=senders times only `senders` (one train compile less).
source experiments/device/setup.sh
mkdir -p "$OUT/bench" "$OUT/profile"
timeout "${BENCH_S:-420}" python3 experiments/benchmark.py --envs CentipedeSix --models nervenet \
    --profiles fast --num-envs 4096 --seeds 1 --prop-steps 2 --message-passing "${MP:-senders,dense}" \
    --matmul-precision bf16x3 --reset-pool 4096 --layout node \
    --out "$OUT/bench" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/bench.log"
if [ "$SECONDS" -lt "${PROFILE_IF_BEFORE:-400}" ]; then
  timeout $((590 - SECONDS)) python3 experiments/profile_update.py --env CentipedeSix --num-envs 4096 \
      --trace --variants senders:2:bf16x3:gather:node,dense:2:bf16x3:gather:node,dense:0:bf16x3:gather:node \
      --out "$OUT/profile" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/profile.log"
fi
