#!/usr/bin/env bash
# Device call: one policy for several bodies. PLAN walkers (walkers-train: the training alone): the bench record of the five-walker
# program (raw stepping of the five in one loop, NerveNet training, fast physics, 256 envs per
# body), then NerveNet trained on the five walkers at once (3 seeds) until DEADLINE.
# PLAN centipede468: NerveNet trained on CentipedeFour, Six and Eight at once (3 seeds) by the
# shipped CentipedeSix recipe until DEADLINE. Runs come back as runs-<plan>.tar.gz under $OUT,
# bench records under $OUT/throughput/, the log as $OUT/<plan>.log.
# PLAN walkers-bench: the bench record alone, for each of PHYSICS_IMPLS (default jax; warp
# once MuJoCo Warp is installed: `STAGE=3 source experiments/device/warp_setup.sh` first).
#   carry [".whls"]; DEADLINE (s from the start of the call, default 540); STEPS per body for
# centipede468 (default 3e6).
source experiments/device/setup.sh
plan=${PLAN:-walkers}
deadline=${DEADLINE:-540}
start=$(date +%s)
WALKERS=WalkerHalfHumanoid,WalkerHopper,WalkerOstrich,WalkerWolf,WalkerHorse
RECIPE=(--num-envs 256 --unroll-length 8 --num-minibatches 8 --update-epochs 4 --prop-steps 2
        --profile fast --reset-pool 256 --message-passing dense --matmul-precision bf16x3
        --edge-direction directed --obs-norm kind --checkpoint-every 20 --no-progress)
log="$OUT/$plan.log"
{
case "$plan" in
    walkers-train)  # the training alone
        timeout -s KILL $(( deadline - 25 )) python3 -m nervenet_jax.cli train --env "$WALKERS" \
            --model nervenet --seeds 0,1,2 --total-steps 5e6 "${RECIPE[@]}" \
            --out "runs/nervenet-Walkers" ;;
    walkers-bench)
        timeout -s KILL $(( deadline - 25 )) python3 -m nervenet_jax.cli bench \
            --envs "${WALKERS//,/+}" --models nervenet --physics-impls "${PHYSICS_IMPLS:-jax}" \
            --profiles fast --num-envs 256 --unroll-length 8 --iterations 3 --raw-steps 64 \
            --prop-steps 2 --message-passing dense --matmul-precision bf16x3 --reset-pool 256 \
            --out "$OUT/throughput" ;;
    walkers)
        python3 -m nervenet_jax.cli bench --envs "${WALKERS//,/+}" --models nervenet \
            --profiles fast --num-envs 256 --unroll-length 8 --iterations 3 --raw-steps 64 \
            --prop-steps 2 --message-passing dense --matmul-precision bf16x3 --reset-pool 256 \
            --out "$OUT/throughput"
        left=$(( deadline - ($(date +%s) - start) - 25 ))
        timeout -s KILL "$left" python3 -m nervenet_jax.cli train --env "$WALKERS" \
            --model nervenet --seeds 0,1,2 --total-steps 5e6 "${RECIPE[@]}" \
            --out "runs/nervenet-Walkers" ;;
    centipede468)
        left=$(( deadline - ($(date +%s) - start) - 25 ))
        timeout -s KILL "$left" python3 -m nervenet_jax.cli train \
            --env CentipedeFour,CentipedeSix,CentipedeEight --model nervenet --seeds 0,1,2 \
            --total-steps "${STEPS:-3e6}" "${RECIPE[@]}" --directed-kinds lefthip,righthip,ankle \
            --out "runs/nervenet-CentipedeFourSixEight" ;;
    *) echo "unknown PLAN $plan"; exit 2 ;;
esac
} 2>&1 | grep -v "Failed to import warp" | tee "$log"
tar czf "$OUT/runs-$plan.tar.gz" runs 2>/dev/null || true
