#!/usr/bin/env bash
# Device calls: MuJoCo Warp against MJX's JAX implementation (issue "faster physics", part 2).
# warp-lang travels in two parts (bash ../shared/tools/warp-wheels.sh writes .warp1/ and
# .warp2/ here); the machine keeps /tmp between calls that follow each other within its idle
# window, so run the two back to back:
#   STAGE=1  carry [".warp1"]:          leaves the first part in /tmp/wp
#   STAGE=2  carry [".warp2", ".whls"]: rebuilds warp-lang into /tmp/site, runs tests/test_warp.py
#            on the GPU ($OUT/test_warp.log), then `bench --physics-impls jax,warp` of
#            CentipedeSix raw stepping and NerveNet training (PROFILES, default fast; NUM_ENVS,
#            default 4096; the shipped agents' network with the speed settings) until DEADLINE
#            (s, default 560). Records under $OUT/throughput/, the log as $OUT/warp_bench.log.
set -o pipefail
if [ "${STAGE:-1}" = 1 ]; then
    mkdir -p /tmp/wp && cp .warp1/* /tmp/wp/ && ls -la /tmp/wp
    exit
fi
start=$(date +%s)
[ -f /tmp/wp/part.aa ] || { echo "no /tmp/wp/part.aa: run STAGE=1 first, on this machine"; exit 2; }
source experiments/device/setup.sh
bash .warp2/warp-install.sh || exit
python3 -m pytest -q -p no:cacheprovider tests/test_warp.py 2>&1 | tail -15 | tee "$OUT/test_warp.log"
left=$(( ${DEADLINE:-560} - ($(date +%s) - start) ))
timeout -s KILL "$left" python3 -m nervenet_jax.cli bench --envs CentipedeSix --models nervenet \
    --physics-impls jax,warp --profiles "${PROFILES:-fast}" --num-envs "${NUM_ENVS:-4096}" \
    --reset-pool "${NUM_ENVS:-4096}" --prop-steps 2 --message-passing senders \
    --matmul-precision bf16x3 --layout node --prop-loop unroll --iterations 5 --raw-steps 64 \
    --out "$OUT/throughput" 2>&1 | grep -v "Failed to import" | tee "$OUT/warp_bench.log"
