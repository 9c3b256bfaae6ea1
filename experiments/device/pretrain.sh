#!/usr/bin/env bash
# Device call (issue 5): directed NerveNet, 5M steps x 3 seeds. PLAN six-directed (default):
# CentipedeSix alone on the card; six-directed-kind: the same with per-kind normaliser statistics;
# centipede-directed: CentipedeSix and CentipedeFour side by side; six-legs-kind: directed in the
# legs only, 8 vmapped seeds to 3.0M; snake-directed: SnakeThree and SnakeFour side
# by side, 8 vmapped seeds each, 4 seeds per archive; snake-directed-64:
# those runs continued at 128 x 64 (RESUME=folder of their runs/); snake-directed-32x64, then
# -32x64-b and -32x64-faithful (or -32x64-faithful-a straight after the first): SnakeThree by
# the shipped agents' recipe, stage by stage (each stage goes on from its own runs in RESUME
# when there, else from the stage before); snake-directed-four-32x64 and its -faithful-a: the
# same two stages for SnakeFour. snake-baselines-32x64: MLP and TreeNet on SnakeThree
# and SnakeFour by the CPU recipe, 3 seeds, the four jobs side by side (PARALLEL=2: two at a time).
# centipede-mlp-bind: MLP-Bind on CentipedeSix and CentipedeFour side by side (the MLPs' recipe).
# Finished or stopped runs come back as runs-<job>.tar.gz under $OUT.
#   carry [".whls", ...]; DEADLINE (s, default 520) stops the jobs in time to pack them.
source experiments/device/setup.sh
plan=${PLAN:-six-directed}
case "$plan" in
    centipede-directed|centipede-mlp-bind) share=(--parallel 2 --mem-fraction 0.45) ;;
    snake-directed*) share=(--parallel 2 --mem-fraction 0.45 --seeds-per-archive 4) ;;
    snake-baselines*) share=(--parallel "${PARALLEL:-4}" --mem-fraction 0.2 --seeds-per-archive 3) ;;
    *) share=(--parallel 1 --mem-fraction 0.9) ;;
esac
python3 experiments/pretrain.py --plan "$plan" --out "$OUT" --deadline-s "${DEADLINE:-520}" \
    "${share[@]}" ${RESUME:+--resume "$RESUME"} 2>&1 | grep -v "Failed to import warp" | tee "$OUT/pretrain.log"
