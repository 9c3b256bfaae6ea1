#!/usr/bin/env bash
# Device calls: the Walker agents of Table 5.2 (and the single-walker agents that Table 5.3
# perturbs). JOBS lists training runs as MODEL=BODY entries (BODY a walker, or Walkers: the five
# at once, one policy), e.g. JOBS="nervenet=WalkerHopper mlp=WalkerHopper mlp-sharing=Walkers";
# MODEL nervenet-a4 is NerveNet by appendix A.4's multi-task recipe (A4 below).
# Every job is its own process, all started at once and sharing the GPU (their compiles run in
# parallel on the host's cores), 3 vmapped seeds each, the recipe below, STEPS env steps per
# seed and body (default 5e6), until DEADLINE (s from the call's start, default 550).
# Runs live in RUNS/MODEL/BODY (RUNS default /tmp/runs), which a held machine keeps from one call to the next:
# a job whose run exists there resumes it (on to the steps it was started for). Each call ends
# by packing RUNS (runs, and each job's log beside its run) into $OUT/runs.tgz.NN parts of at
# most 15 MiB; unpack with `cat runs.tgz.* | tar xz`.
# EVAL lists finished runs in RUNS (MODEL/BODY entries) to score on the host's CPUs beside the
# jobs (JAX on CPU, C MuJoCo, faithful physics, 100 episodes a cell): experiments/multitask.py
# (Table 5.2; Walkers also zero-shot on WalkerKangaroo) and, for a single walker,
# experiments/robustness.py (Table 5.3), records under RUNS/records/, the log RUNS/records/eval.log.
# STAGE (1, 2, 3) installs or reuses MuJoCo Warp as experiments/device/warp_setup.sh says
# (STAGE=2 also runs tests/test_warp.py beside the jobs, for at most TEST_S s, into
# $OUT/test_warp.log); without STAGE the jobs use MJX's JAX step. carry [".whls"] (STAGE=2:
# [".warp2", ".whls"], checkpoints/ and benchmarks/ parked outside the tree).
# RANDOMIZE (e.g. mass=0.75:1.25,gear=0.8:1.2,friction=0.5:1.5) trains new runs under domain
# randomisation (under STAGE, Warp's step with batched model fields). A fresh machine
# unpacks runs carried in .wruns/ (an earlier call's runs.tgz.NN parts) into RUNS and goes on.
set -o pipefail
start=$(date +%s)
if [ -n "${STAGE:-}" ]; then
    source experiments/device/warp_setup.sh || exit
    [ "$STAGE" = 1 ] && exit
else
    source experiments/device/setup.sh
fi
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # several processes share the card
deadline=${DEADLINE:-550}
runs=${RUNS:-/tmp/runs}
steps=${STEPS:-5e6}
mkdir -p "$runs"
if compgen -G ".wruns/runs.tgz.*" > /dev/null && [ ! -e "$runs/.carried" ]; then
    cat .wruns/runs.tgz.* | tar xzf - -C "$runs" && touch "$runs/.carried" && echo "carried in runs"
fi
WALKERS=WalkerHalfHumanoid,WalkerHopper,WalkerOstrich,WalkerWolf,WalkerHorse
PPO=(--num-envs 256 --unroll-length 8 --num-minibatches 8 --update-epochs 4 --profile fast
     --reset-pool 256 --checkpoint-every 20 --no-progress --seeds 0,1,2 --total-steps "$steps")
GNN=(--prop-steps 2 --message-passing dense --matmul-precision bf16x3 --edge-direction directed
     --obs-norm kind)
# appendix A.4's multi-task NerveNet (table A.5): NerveNet-1, 4 steps, node state 64, an output
# MLP per kind, one message function for every edge type, 10 epochs, no KL penalty
A4=(--prop-steps 4 --hidden 64 --value shared --output per_kind --no-edge-types
    --update-epochs 10 --kl-coef 0 --no-adaptive-kl-coef --obs-norm entry)

if [ "${STAGE:-}" = 2 ]; then
    timeout -s KILL "${TEST_S:-300}" python3 -m pytest -v -p no:cacheprovider tests/test_warp.py \
        2>&1 | grep -E "PASS|FAIL|SKIP|ERROR|Error|assert|passed|failed" > "$OUT/test_warp.log" &
fi
pids=()
for job in ${JOBS:-}; do
    model=${job%%=*}
    body=${job#*=}
    env=$body
    [ "$body" = Walkers ] && env=$WALKERS
    run="$runs/$model/$body"
    mkdir -p "$runs/$model"
    case "$model" in
        nervenet) net=("${GNN[@]}") ;;
        treenet) net=(--prop-steps 2 --obs-norm entry) ;;
        nervenet-a4) net=("${A4[@]}") ;;
        *) net=(--obs-norm entry) ;;
    esac
    left=$(( deadline - ($(date +%s) - start) - 30 ))
    if [ -f "$run/config.json" ]; then
        args=(--resume "$run" --no-progress)
    else
        args=(--env "$env" --model "${model%-a4}" "${PPO[@]}" "${net[@]}" --out "$run")
        [ -n "${RANDOMIZE:-}" ] && args+=(--randomize "$RANDOMIZE")
    fi
    echo "[$(date +%T)] $model on $body: ${args[*]}"
    timeout -s KILL "$left" python3 -m nervenet_jax.cli train "${args[@]}" \
        >> "$run.log" 2>&1 &
    pids+=($!)
done
mkdir -p "$runs/records"
stop=$(( start + deadline - 30 ))  # every evaluation ends by then, so the runs are packed
until_stop() { local t=$(( stop - $(date +%s) )); (( t > 0 )) || t=1; timeout -s KILL "$t" "$@"; }
for e in ${EVAL:-}; do
    body=${e#*/}
    zs=()
    [ "$body" = Walkers ] && zs=(--zero-shot WalkerKangaroo)
    (
        export JAX_PLATFORMS=cpu
        until_stop python3 experiments/multitask.py "$runs/$e" "${zs[@]}" \
            --out "$runs/records/multitask"
        [ "$body" = Walkers ] || until_stop python3 experiments/robustness.py "$runs/$e" \
            --workers 3 --out "$runs/records/robustness"
    ) >> "$runs/records/eval.log" 2>&1 &
    pids+=($!)
done
wait "${pids[@]}"
pkill -KILL -f "multiprocessing.spawn" || true  # workers of a sweep cut off at the stop
for log in "$runs"/*/*.log; do
    echo "== $log"; grep -v "Failed to import" "$log" | grep -E "compil|steps/s|Error|error" | tail -3
done
tar czf - -C "$runs" . | split -b 15m -d - "$OUT/runs.tgz."
ls -la "$OUT"
wait
