#!/usr/bin/env bash
# Device call (issue 4): training in calls (as `nervenet-jax train` runs it) against
# make_train's one program, `fast` CentipedeSix at 4096 envs, and what JAX's persistent
# compilation cache saves on a GPU: calls of CALLS iterations in a fresh process with an empty
# cache, the same again in a second process (the cache now holds both programs), then the one
# program in a third. Each process writes its own records folder under $OUT/bench/. ITERS
# iterations timed (default 10), CALLS per call (default 5). carry [".whls"], checkpoints parked.
source experiments/device/setup.sh
export JAX_COMPILATION_CACHE_DIR=/tmp/nervenet-xla-cache
rm -rf "$JAX_COMPILATION_CACHE_DIR"
common=(--envs CentipedeSix --models nervenet --prop-steps 2 --message-passing senders
        --matmul-precision bf16x3 --layout node --prop-loop unroll --profiles fast
        --num-envs 4096 --reset-pool 4096 --seeds 1 --raw-steps 0 --iterations "${ITERS:-10}")
for run in calls_cold:"${CALLS:-5}" calls_warm:"${CALLS:-5}" one_program:0; do
  name=${run%%:*}; n=${run##*:}
  start=$SECONDS
  timeout "${RUN_S:-150}" python3 experiments/benchmark.py "${common[@]}" \
      --iterations-per-call "$n" --out "$OUT/bench/$name" 2>&1 \
      | grep -v "Failed to import warp" | tee "$OUT/$name.log"
  echo "$name: process $((SECONDS - start)) s, cache $(du -sh "$JAX_COMPILATION_CACHE_DIR" 2>/dev/null)"
done
