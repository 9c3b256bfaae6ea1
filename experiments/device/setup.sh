# Sourced by the device scripts: install the carried wheels (.whls/, experiments/device/slim_wheels.py)
# and put them and src/ on the path; prints the card so every record's log names it.
# The tracked tree without checkpoints/ and benchmarks/ (about 7 MB; with them about 66 MB)
# plus .whls/ fits the 64 MiB a call carries: park the two outside the tree for a call that
# does not read them.
# Under a lock: scripts of one call that source this side by side would otherwise collide in
# pip's moves into /tmp/site (and the later one stop at its error).
lock=(); command -v flock > /dev/null && lock=(flock /tmp/site.lock)
"${lock[@]}" python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir \
    --upgrade --target /tmp/site .whls/*.whl && export PYTHONPATH=/tmp/site:$PWD/src || exit
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv
python3 -c "import importlib.metadata as m; print('mujoco', m.version('mujoco'), 'mujoco-mjx', m.version('mujoco-mjx'))"
python3 -c "from nervenet_jax import envs; print('physics_impl auto ->', envs.pick_physics_impl('auto'))" 2>&1 | grep -v "Failed to import"
