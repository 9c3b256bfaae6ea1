#!/usr/bin/env bash
# Device call (issue 4): the split-K weight gradient against the plain dot, CentipedeSix `fast`
# at 4096 envs (docs/benchmarks.md, session 16), then the update's trace if time is left.
#   carry [".whls"]; BENCH_S caps the bench, PROFILE_IF_BEFORE (s) skips the trace when late,
#   WEIGHT_GRAD=split times only the split-K update (one train compile less).
source experiments/device/setup.sh
mkdir -p "$OUT/bench" "$OUT/profile"
timeout "${BENCH_S:-380}" python3 experiments/benchmark.py --envs CentipedeSix --models nervenet \
    --profiles fast --num-envs 4096 --seeds 1 --prop-steps 2 --message-passing dense \
    --matmul-precision bf16x3 --reset-pool 4096 --layout node --weight-grad "${WEIGHT_GRAD:-split,dot}" \
    --out "$OUT/bench" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/bench.log"
if [ "$SECONDS" -lt "${PROFILE_IF_BEFORE:-300}" ]; then
  timeout 170 python3 experiments/profile_update.py --env CentipedeSix --num-envs 4096 --trace \
      --variants dense:2:bf16x3:gather:node:split,dense:2:bf16x3:gather:node \
      --out "$OUT/profile" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/profile.log"
fi
