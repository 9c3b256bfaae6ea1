#!/usr/bin/env bash
# Device call (issue 4): the propagation steps looped by lax.scan against unrolled (a Python
# loop, no stacked residuals), CentipedeSix `fast` at 4096 envs, raw stepping and training in one
# process (the train / raw target); then the update of each, traced per kernel with XLA's command
# buffers off (with them on, a trace shows only command_buffer_N, not the kernels inside).
#   carry [".whls"] with checkpoints/ parked; BENCH_S caps the bench; MP picks the message passing.
source experiments/device/setup.sh
mkdir -p "$OUT/bench" "$OUT/profile"
timeout "${BENCH_S:-420}" python3 experiments/benchmark.py --envs CentipedeSix --models nervenet \
    --profiles fast --num-envs 4096 --seeds 1 --prop-steps 2 --message-passing "${MP:-senders}" \
    --matmul-precision bf16x3 --reset-pool 4096 --layout node --prop-loop "${LOOPS:-scan,unroll}" \
    --out "$OUT/bench" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/bench.log"
if [ "$SECONDS" -lt "${PROFILE_IF_BEFORE:-480}" ]; then
  mp="${MP:-senders}"; mp="${mp%%,*}"
  XLA_FLAGS=--xla_gpu_enable_command_buffer= timeout $((590 - SECONDS)) \
    python3 experiments/profile_update.py --env CentipedeSix --num-envs 4096 --trace \
      --variants "$mp:2:bf16x3:gather:node:dot:unroll,$mp:2:bf16x3:gather:node:dot:scan" \
      --out "$OUT/profile" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/profile.log"
  rm -f "$OUT"/profile/*.gz
fi
