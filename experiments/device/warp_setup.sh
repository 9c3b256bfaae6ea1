#!/usr/bin/env bash
# Device calls: install MuJoCo Warp (warp-lang) on the held GPU machine, so that every later
# call on it trains with `physics_impl auto` = warp (experiments/device/setup.sh puts /tmp/site
# on the path). warp-lang travels in two parts: `bash ../shared/tools/warp-wheels.sh` writes
# .warp1/ and .warp2/ here; then move .warp2/warp_slim.zip and .warp2/mujoco_warp-*.whl into
# .warp1/, so that the second call also fits .whls/. The machine keeps /tmp between calls that
# follow each other within its idle window (30 s): run the two back to back, with checkpoints/
# and benchmarks/ parked outside the tree for the second (the tree must stay under 64 MiB):
#   STAGE=1  carry [".warp1"]:          leaves the first part in /tmp/wp
#   STAGE=2  carry [".warp2", ".whls"]: rebuilds warp-lang into /tmp/site and imports it
# Sourced by warp_bench.sh (STAGE 2 goes on to the tests and the bench there).
set -o pipefail
if [ "${STAGE:-1}" = 1 ]; then
    mkdir -p /tmp/wp && cp .warp1/* /tmp/wp/ && ls -la /tmp/wp
    return 0 2>/dev/null || exit 0
fi
[ -f /tmp/wp/part.aa ] || { echo "no /tmp/wp/part.aa: run STAGE=1 first, on this machine"
                            return 2 2>/dev/null || exit 2; }
source experiments/device/setup.sh
if [ "$STAGE" = 2 ]; then
    mkdir -p /tmp/wp/w/warp/bin  # the slim zip holds no entry for the emptied folder
    bash .warp2/warp-install.sh || { return 1 2>/dev/null || exit 1; }
fi
python3 -c "import warp; print('warp', warp.__version__)" || { return 1 2>/dev/null || exit 1; }
