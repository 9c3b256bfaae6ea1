#!/usr/bin/env bash
# Device call (issue 4): the propagation steps looped by lax.scan against unrolled (a Python
# loop, no stacked residuals), CentipedeSix at 4096 envs, raw stepping and training in one process
# (the train / raw target); then the update of each, traced per kernel with XLA's command buffers
# off (with them on, a trace shows only command_buffer_N, not the kernels inside).
#   carry [".whls"] with checkpoints/ parked; BENCH_S caps the bench; MP picks the message passing;
#   LOOPS the loops timed; RK4 the RK4 loops under faithful (rolled, mjx; session 45);
#   CALLS=N times training in calls of N iterations, as `train` runs it (default 0: make_train's
#   one program); PROFILE_IF_BEFORE=0 skips the trace; PROFILE_VARIANTS replaces the
#   traced variants (profile_update.py's --variants). STAGE=faithful times the `faithful` profile
#   instead (no trace); STAGE=seeds 1 against 8 vmapped seeds at 512 envs each.
#   Session 38's bench_senders.sh call is `MP=senders,dense LOOPS=scan PROFILE_VARIANTS=
#   senders:2:bf16x3:gather:node:dot:scan,dense:2:bf16x3:gather:node:dot:scan,dense:0:bf16x3:gather:node:dot:scan`
#   (there with command buffers on, so its trace showed only command_buffer_N).
source experiments/device/setup.sh
mkdir -p "$OUT/bench" "$OUT/profile"
common=(--envs CentipedeSix --models nervenet --prop-steps 2
        --message-passing "${MP:-senders}" --matmul-precision bf16x3 --layout node
        --prop-loop "${LOOPS:-scan,unroll}" --rk4-loop "${RK4:-rolled}" --out "$OUT/bench"
        --iterations-per-call "${CALLS:-0}")
case "${STAGE:-fast}" in
  fast) args=(--profiles fast --num-envs 4096 --reset-pool 4096 --seeds 1) ;;
  faithful) args=(--profiles faithful --num-envs 4096 --reset-pool 4096 --seeds 1); PROFILE_IF_BEFORE=0 ;;
  seeds) args=(--profiles fast --num-envs 512 --reset-pool 512 --seeds 1,8); PROFILE_IF_BEFORE=0 ;;
  *) echo "unknown STAGE ${STAGE}: choose fast, faithful or seeds" >&2; exit 2 ;;
esac
timeout "${BENCH_S:-420}" python3 experiments/benchmark.py "${common[@]}" "${args[@]}" 2>&1 \
    | grep -v "Failed to import warp" | tee "$OUT/bench.log"
if [ "$SECONDS" -lt "${PROFILE_IF_BEFORE:-480}" ]; then
  mp="${MP:-senders}"; mp="${mp%%,*}"
  XLA_FLAGS=--xla_gpu_enable_command_buffer= timeout $((590 - SECONDS)) \
    python3 experiments/profile_update.py --env CentipedeSix --num-envs 4096 --trace \
      --variants "${PROFILE_VARIANTS:-$mp:2:bf16x3:gather:node:dot:unroll,$mp:2:bf16x3:gather:node:dot:scan}" \
      --out "$OUT/profile" 2>&1 | grep -v "Failed to import warp" | tee "$OUT/profile.log"
  rm -f "$OUT"/profile/*.gz
fi
