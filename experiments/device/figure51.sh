#!/usr/bin/env bash
# Device calls: Figure 5.1 runs (experiments/figure51.py train: RECIPE paper, the default, or
# gpu, the longer budget; 3 vmapped seeds per program, Gymnasium's own physics) for TASKS x
# MODELS at STEPS env steps per seed (default the recipe's: 1e6 paper, 2e7 gpu; RUNS default
# /tmp/runs/figure51 for either: give the gpu recipe its own). Every (task, model) pair is its
# own process sharing the GPU, PARALLEL of them at a time (default 6; the next pair starts
# when one ends), until DEADLINE (s from the call's start, default 550). All 24 at once on
# one H100 spent most of a call compiling (144-352 s each on 16 host cores) and trained at
# 293-811 env steps/s per pair (benchmarks/results/figure51/nvidia-h100_24-at-once.log).
# Runs live in RUNS/<model>-<task> (RUNS default /tmp/runs/figure51) and the compile cache in
# ~/.cache/nervenet-jax, both of which a held machine keeps from one call to the next: a pair
# whose run exists resumes it, a finished pair writes its record (RUNS/records/). Each call ends
# by packing RUNS (runs, records, each pair's log) into $OUT/figure51.tgz.NN parts of at most
# 15 MiB; unpack with `cat figure51.tgz.* | tar xz -C runs/figure51`, then
# `python experiments/figure51.py record runs/figure51/*-*` writes every record here.
# carry [".whls"] (gymnasium's wheels among them), checkpoints/ and benchmarks/ parked.
set -o pipefail
start=$(date +%s)
source experiments/device/setup.sh
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # several processes share the card
deadline=${DEADLINE:-550}
runs=${RUNS:-/tmp/runs/figure51}
tasks=${TASKS:-Ant,HalfCheetah,Walker2d,Hopper,Swimmer,Reacher,InvertedDoublePendulum,InvertedPendulumPaper}
models=${MODELS:-nervenet,treenet,mlp}
mkdir -p "$runs/records"
for task in ${tasks//,/ }; do
    for model in ${models//,/ }; do
        while (( $(jobs -rp | wc -l) >= ${PARALLEL:-6} )); do wait -n; done
        left=$(( deadline - ($(date +%s) - start) - 30 ))
        (( left > 60 )) || break 2
        echo "[$(date +%T)] $model on $task"
        timeout -s KILL "$left" python3 experiments/figure51.py train --tasks "$task" \
            --models "$model" --recipe "${RECIPE:-paper}" ${STEPS:+--steps "$STEPS"} \
            --runs "$runs" --records "$runs/records" >> "$runs/$model-$task.log" 2>&1 &
    done
done
wait
for log in "$runs"/*.log; do
    echo "== $log"; grep -v "Failed to import\|mujoco_warp" "$log" | tail -2
done
python3 - "$runs" <<'EOF'
import sys
from pathlib import Path
sys.path.insert(0, "experiments")
from figure51 import read_rows
for seed in sorted(Path(sys.argv[1]).glob("*-*/seed0")):
    rows = read_rows(seed) if any(seed.glob("metrics.jsonl*")) else []
    if rows:
        print(f"{seed.parent.name:40s} steps {rows[-1]['env_steps']:>9.0f} return "
              f"{rows[-1].get('episode_return')} steps/s {rows[-1].get('steps_per_s', 0):.0f}")
EOF
tar czf - -C "$runs" . | split -b 15m -d - "$OUT/figure51.tgz."
ls -la "$OUT"
