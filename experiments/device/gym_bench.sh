#!/usr/bin/env bash
# Device call: bench records of the Gymnasium HalfCheetah and Ant (issue "any body"): raw
# stepping and MLP / NerveNet training at 2048 envs, Gymnasium's own physics (faithful) and the
# fast profile, each training beside raw stepping of the same model and batch. Records under
# $OUT/throughput/, the log as $OUT/gym_bench.log. ENVS, MODELS, PROFILES, IMPLS (default jax),
# NUM_ENVS.   carry [".whls"]
source experiments/device/setup.sh
python3 -m nervenet_jax.cli bench --envs "${ENVS:-HalfCheetah,Ant}" --models "${MODELS:-mlp,nervenet}" \
    --profiles "${PROFILES:-faithful}" --physics-impls "${IMPLS:-jax}" --num-envs "${NUM_ENVS:-2048}" --unroll-length 16 \
    --iterations 5 --raw-steps 128 --prop-steps 2 --iterations-per-call 5 \
    --out "$OUT/throughput" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/gym_bench.log"
