#!/usr/bin/env bash
# Device call: zero-shot tables on the machine's 16 host cores (C MuJoCo, JAX on the CPU), the
# records written to $OUT. FAMILY (snake or centipede), COLUMNS (models to evaluate), FRESH=1 to
# start from an empty record (every cell measured anew), SOURCES to limit the source bodies.
# carry [".whls"].
source experiments/device/setup.sh
export JAX_PLATFORMS=cpu
record="$OUT/zero_shot_${FAMILY:-snake}.json"
[ "${FRESH:-0}" = 1 ] || cp "benchmarks/results/zero_shot_${FAMILY:-snake}.json" "$record"
args=(--family "${FAMILY:-snake}" --record "$record" --docs /tmp/docs)
[ -n "${COLUMNS:-}" ] && args+=(--columns "$COLUMNS")
[ -n "${SOURCES:-}" ] && args+=(--sources "$SOURCES")
python3 experiments/zero_shot.py "${args[@]}" 2>&1 | grep -v "Failed to import warp" \
    | tee "$OUT/zero_shot_${FAMILY:-snake}.log"
[ "${PRETRAINED:-0}" = 1 ] && python3 experiments/zero_shot.py "${args[@]}" --pretrained 2>&1 \
    | grep -v "Failed to import warp" | tee -a "$OUT/zero_shot_${FAMILY:-snake}.log"
true
