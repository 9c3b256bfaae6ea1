#!/usr/bin/env bash
# Device calls: MuJoCo Warp against MJX's JAX implementation (issue "faster physics", part 2).
# STAGE=1 and STAGE=2 install warp-lang as experiments/device/warp_setup.sh says (carry
# [".warp1"], then [".warp2", ".whls"] with checkpoints/ and benchmarks/ parked); STAGE=2 then
# runs tests/test_warp.py on the GPU ($OUT/test_warp.log, at most TEST_S s) and the bench;
#   STAGE=3  carry [".whls"]: the bench alone, warp-lang already in /tmp/site.
# The bench: `bench --physics-impls $IMPLS` (default warp,jax: both in the one call) of
# CentipedeSix raw stepping and NerveNet training (PROFILES, default fast; NUM_ENVS, default
# 4096; the shipped agents' network with the speed settings; BENCH_ARGS added, e.g.
# --skip-train) until DEADLINE (s from the call's start, default 560). Records under
# $OUT/throughput/, each raw-stepping number in the log ($OUT/warp_bench.log) as it is measured.
set -o pipefail
start=$(date +%s)
source experiments/device/warp_setup.sh || exit
[ "${STAGE:-1}" = 1 ] && exit
if [ "$STAGE" = 2 ]; then
    timeout -s KILL "${TEST_S:-240}" python3 -m pytest -v -p no:cacheprovider tests/test_warp.py \
        2>&1 | grep -E "PASS|FAIL|SKIP|ERROR|Error|assert|passed|failed" | tee "$OUT/test_warp.log"
fi
left=$(( ${DEADLINE:-560} - ($(date +%s) - start) ))
n=${NUM_ENVS:-4096}
# shellcheck disable=SC2086
timeout -s KILL "$left" python3 -m nervenet_jax.cli bench --envs CentipedeSix --models nervenet \
    --physics-impls "${IMPLS:-warp,jax}" --profiles "${PROFILES:-fast}" --num-envs "$n" \
    --reset-pool "${n%%,*}" --prop-steps 2 --message-passing senders \
    --matmul-precision bf16x3 --layout node --prop-loop unroll --iterations 5 --raw-steps 64 \
    ${BENCH_ARGS:-} --out "$OUT/throughput" 2>&1 | grep -v "Failed to import" \
    | tee -a "$OUT/warp_bench.log"
