#!/usr/bin/env bash
# Device call (issue 5): directed NerveNet on CentipedeSix and CentipedeFour, 5M steps x 3 seeds,
# two jobs side by side; finished or stopped runs come back as runs-<job>.tar.gz under $OUT.
#   carry [".whls", ...]; DEADLINE (s, default 520) stops the jobs in time to pack them.
source experiments/device/setup.sh
python3 experiments/pretrain.py --plan centipede-directed --out "$OUT" \
    --deadline-s "${DEADLINE:-520}" --parallel 2 --mem-fraction 0.45 2>&1 \
    | grep -v "Failed to import warp" | tee "$OUT/pretrain.log"
