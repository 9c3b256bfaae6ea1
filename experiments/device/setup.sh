# Sourced by the device scripts: install the carried wheels (.whls/, experiments/device/slim_wheels.py)
# and put them and src/ on the path; prints the card so every record's log names it.
# Since session 31 the tracked tree (checkpoints included) plus .whls/ is over the 64 MiB a call
# carries (the check appears to count disk blocks): none of these scripts reads checkpoints/, so park it
# outside the tree for the call (mv checkpoints /tmp/ckpt_hold; run; mv /tmp/ckpt_hold checkpoints).
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/site .whls/*.whl && export PYTHONPATH=/tmp/site:$PWD/src || exit
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv
python3 -c "import importlib.metadata as m; print('mujoco', m.version('mujoco'), 'mujoco-mjx', m.version('mujoco-mjx'))"
