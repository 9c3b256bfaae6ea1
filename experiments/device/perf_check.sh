#!/usr/bin/env bash
# Device call: the speed-settings tests (tests/test_perf.py) on the GPU, where bf16x3 matmuls and
# the node layout really differ from the reference path, then the `fast` CentipedeSix training
# bench at 4096 envs (raw stepping and training, one program) into $OUT/bench/.
# carry [".whls"] (python experiments/device/slim_wheels.py after ../shared/tools/gpu-wheels.sh).
source experiments/device/setup.sh
python3 -m pytest -q -p no:cacheprovider tests/test_perf.py 2>&1 | grep -v "Failed to import warp" \
    | tee "$OUT/test_perf.log"
timeout "${BENCH_S:-420}" python3 -m nervenet_jax.cli bench --envs CentipedeSix --models nervenet \
    --prop-steps 2 --message-passing senders --matmul-precision bf16x3 --layout node \
    --prop-loop unroll --profiles fast --num-envs 4096 --reset-pool 4096 --seeds 1 \
    --iterations 10 --out "$OUT/bench" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/bench.log"
