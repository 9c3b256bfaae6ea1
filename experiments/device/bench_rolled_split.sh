#!/usr/bin/env bash
# Device call (issue 4, session 46): the `faithful` CentipedeSix training program under the rolled
# RK4 loop (the default) at 4096 envs, for when little device time is left: training alone first
# (--raw-steps 0, so its compile_s is the first number back), then raw stepping of the same env in
# a second process (--skip-train) if the call still has time. The ratio of the two is from one
# call on one card but two processes. carry [".whls"] with checkpoints/ parked. ITERS sets the
# training iterations timed (default 3; ITERS=1 TOTAL_S=0 is the shortest call that still gives
# the compile time, about 200 s; CALLS=N times training in calls of N iterations, as `train`
# runs it, instead of make_train's one program); raw stepping runs only with more than 30 s of
# TOTAL_S left.
source experiments/device/setup.sh
mkdir -p "$OUT/bench"
common=(--envs CentipedeSix --models nervenet --prop-steps 2 --message-passing senders
        --matmul-precision bf16x3 --layout node --prop-loop unroll --rk4-loop rolled
        --profiles faithful --num-envs 4096 --reset-pool 4096 --seeds 1 --out "$OUT/bench")
timeout "${TRAIN_S:-240}" python3 experiments/benchmark.py "${common[@]}" --raw-steps 0 \
    --iterations "${ITERS:-3}" --iterations-per-call "${CALLS:-0}" 2>&1 \
    | grep -v "Failed to import warp" | tee "$OUT/train.log"
left=$(( ${TOTAL_S:-330} - SECONDS ))
if [ "$left" -gt 30 ]; then
  timeout "$left" python3 experiments/benchmark.py "${common[@]}" --skip-train 2>&1 \
      | grep -v "Failed to import warp" | tee "$OUT/raw.log"
fi
