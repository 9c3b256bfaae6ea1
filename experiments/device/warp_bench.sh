#!/usr/bin/env bash
# Device calls: MuJoCo Warp against MJX's JAX implementation (issue "faster physics", part 2).
# warp-lang travels in two parts (bash ../shared/tools/warp-wheels.sh writes .warp1/ and
# .warp2/ here; move .warp2/warp_slim.zip and .warp2/mujoco_warp-*.whl into .warp1/ so that the
# second call also fits .whls/). The machine keeps /tmp between calls that follow each other
# within its idle window (30 s), so run them back to back, with checkpoints/ and benchmarks/
# parked outside the tree (the tree must stay under 64 MiB with the parts):
#   STAGE=1  carry [".warp1"]:          leaves the first part in /tmp/wp
#   STAGE=2  carry [".warp2", ".whls"]: rebuilds warp-lang into /tmp/site, runs tests/test_warp.py
#            on the GPU (every family on both profiles; $OUT/test_warp.log, at most TEST_S s),
#            then the bench below
#   STAGE=3  carry [".whls"]:           the bench alone, warp-lang already in /tmp/site
# The bench: `bench --physics-impls $IMPLS` (default warp,jax: both in the one call) of
# CentipedeSix raw stepping and NerveNet training (PROFILES, default fast; NUM_ENVS, default
# 4096; the shipped agents' network with the speed settings; BENCH_ARGS added, e.g.
# --skip-train) until DEADLINE (s from the call's start, default 560). Records under
# $OUT/throughput/, each raw-stepping number in the log ($OUT/warp_bench.log) as it is measured.
set -o pipefail
if [ "${STAGE:-1}" = 1 ]; then
    mkdir -p /tmp/wp && cp .warp1/* /tmp/wp/ && ls -la /tmp/wp
    exit
fi
start=$(date +%s)
[ -f /tmp/wp/part.aa ] || { echo "no /tmp/wp/part.aa: run STAGE=1 first, on this machine"; exit 2; }
source experiments/device/setup.sh
if [ "$STAGE" = 2 ]; then
    mkdir -p /tmp/wp/w/warp/bin  # the slim zip holds no entry for the emptied folder
    sed 's#^cp /tmp/wp/warp.so#mkdir -p /tmp/wp/w/warp/bin; cp /tmp/wp/warp.so#' .warp2/warp-install.sh > /tmp/wp/install.sh
    bash /tmp/wp/install.sh || exit
    timeout -s KILL "${TEST_S:-240}" python3 -m pytest -v -p no:cacheprovider tests/test_warp.py \
        2>&1 | grep -E "PASS|FAIL|SKIP|ERROR|Error|assert|passed|failed" | tee "$OUT/test_warp.log"
fi
python3 -c "import warp; print('warp', warp.__version__)" || exit
left=$(( ${DEADLINE:-560} - ($(date +%s) - start) ))
n=${NUM_ENVS:-4096}
# shellcheck disable=SC2086
timeout -s KILL "$left" python3 -m nervenet_jax.cli bench --envs CentipedeSix --models nervenet \
    --physics-impls "${IMPLS:-warp,jax}" --profiles "${PROFILES:-fast}" --num-envs "$n" \
    --reset-pool "${n%%,*}" --prop-steps 2 --message-passing senders \
    --matmul-precision bf16x3 --layout node --prop-loop unroll --iterations 5 --raw-steps 64 \
    ${BENCH_ARGS:-} --out "$OUT/throughput" 2>&1 | grep -v "Failed to import" \
    | tee -a "$OUT/warp_bench.log"
