#!/usr/bin/env bash
# Device call: Figure 5.1 runs (experiments/figure51.py train: the paper's recipe, 3 vmapped
# seeds per program, Gymnasium's own physics) for TASKS x MODELS at STEPS env steps per seed,
# until DEADLINE (s from the start of the call, default 540); the records of the finished
# (task, model) pairs come back as $OUT/figure51-records.tar.gz (unpack into the repository
# root), the log as $OUT/figure51.log.   carry [".whls"]
source experiments/device/setup.sh
deadline=${DEADLINE:-540}
set -o pipefail
timeout -s KILL $(( deadline - 20 )) python3 experiments/figure51.py train \
    --tasks "${TASKS:-InvertedPendulumPaper,InvertedDoublePendulum,Reacher,Swimmer}" \
    --models "${MODELS:-mlp,treenet,nervenet}" --steps "${STEPS:-1e6}" --runs runs/figure51 \
    --records benchmarks/results/figure51 2>&1 | grep -v "import warp\|mujoco_warp" \
    | tee "$OUT/figure51.log"
tar czf "$OUT/figure51-records.tar.gz" benchmarks/results/figure51
