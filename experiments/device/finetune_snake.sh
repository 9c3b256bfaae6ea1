#!/usr/bin/env bash
# Device call (issue 5, Figure 5.5): Snake 3->5 and 4->6 fine-tuning of the shipped MLP (as
# MLPAA) and TreeNet agents (NerveNet too, named in PAIRS), 3 seeds vmapped per run, 300k
# steps under the checkpoints' own training settings unless FLAGS override them, as the CPU
# runs in docs/results.md; PARALLEL (default 2) transfers at a time. Each run's transfer.json, metrics and log come back in finetune.tar.gz (no checkpoints).
#   carry [".whls"]; checkpoints/ parked but for the sets PAIRS names (checkpoints/<model>/<Env>).
#   DEADLINE (s) stops each transfer in time to pack; PAIRS (default: all four), e.g.
#   PAIRS="mlp:SnakeThree:SnakeFive treenet:SnakeFour:SnakeSix"; FLAGS, extra transfer flags,
#   e.g. the pre-training recipe for a NerveNet set last trained under other settings:
#   FLAGS="--finetune-profile fast --finetune-num-envs 32 --finetune-gae-lambda 0.95
#   --finetune-learning-rate 3e-4 --finetune-lr-schedule adaptive --finetune-value-warmup 0"
source experiments/device/setup.sh
pairs=${PAIRS:-mlp:SnakeThree:SnakeFive mlp:SnakeFour:SnakeSix treenet:SnakeThree:SnakeFive treenet:SnakeFour:SnakeSix}
mkdir -p "$OUT/ft"
transfer() {  # model, source env, target env
    local name="${2,,}_to_${3,,}_$1" t0=$SECONDS
    timeout "${DEADLINE:-3600}" python3 -m nervenet_jax.cli transfer --from "checkpoints/$1/$2" \
        --seeds all --to "$3" --models mlpaa --episodes 10 --finetune-steps 300000 --compile-cache /tmp/jax-cache \
        ${FLAGS:-} --out "$OUT/ft/$name" 2>&1 | grep -v "import warp\|import mujoco_warp" > "$OUT/ft/$name.log"
    echo "$name: $((SECONDS - t0)) s" | tee -a "$OUT/ft/$name.log"
}
# each process may take its share of the card's memory only (JAX preallocates 75% by default)
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.3
for pair in $pairs; do
    IFS=: read -r m a b <<< "$pair"
    while [ "$(jobs -rp | wc -l)" -ge "${PARALLEL:-2}" ]; do sleep 1; done
    transfer "$m" "$a" "$b" &
done
wait
find "$OUT/ft" -name '*.npz' -delete
tar czf "$OUT/finetune.tar.gz" -C "$OUT" ft && rm -rf "$OUT/ft"
