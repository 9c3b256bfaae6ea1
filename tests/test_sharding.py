"""One run over several devices (``--devices``): the same key trains the same runs on one CPU
device and on four (``XLA_FLAGS=--xla_force_host_platform_device_count=4``, in a subprocess,
since the device count is fixed when JAX starts: two vmapped seeds, one per pair of devices,
each seed's envs split over its pair), and two processes joined by ``jax.distributed`` train
one run, its envs split over both."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap

import pytest

from nervenet_jax import sharding
from nervenet_jax.cli import main

# Seeds 0 and 1 vmapped, on 1 and on 4 forced CPU devices (a 2 x 2 mesh: runs and envs split).
SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    from nervenet_jax import TrainConfig
    from nervenet_jax.cli import main
    from nervenet_jax.driver import compile_runs
    from nervenet_jax.train import Hyper

    cfg = TrainConfig.from_flat(env="InvertedPendulum", model="nervenet", total_steps=2 * 8 * 16,
                                num_envs=8, unroll_length=16, num_minibatches=2,
                                update_epochs=2, prop_steps=1, profile="fast",
                                max_episode_steps=20, reset_pool=4)

    def go(devices, seeds, batching):
        rows = []
        keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
        c = compile_runs(cfg.replace(devices=devices), (keys, Hyper.per_run(cfg, len(seeds))),
                         lambda r, i, m, seconds=None: rows.append([r, i, m["episode_return"],
                                                                   m["kl"]]),
                         batching=batching, iterations_per_call=1)
        ts = c.go()
        leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(ts.params)]
        params = [np.concatenate([np.ravel(x[k]) for x in leaves]) for k in range(len(seeds))]
        where = ts.env_state.obs.sharding
        spec = [None if a is None else str(a) for a in getattr(where, "spec", ())]
        return {"params": [p.tolist() for p in params], "rows": rows,
                "obs_spec": spec, "obs_devices": len(where.device_set)}

    out = {"count": jax.device_count(), "one": go(1, [0, 1], "vmap"),
           "grid": go(4, [0, 1], "vmap")}
    out["odd_exit"] = main(["train", "--env", "SnakeThree", "--num-envs", "7", "--devices", "2",
                            "--total-steps", "100", "--out", sys.argv[2], "--no-progress"])
    open(sys.argv[1], "w").write(json.dumps(out))
""")


def _env(devices: int) -> dict[str, str]:
    """A CPU subprocess of ``devices`` devices that compiles cheaply (as ``quick_jit``)."""
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1")
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count="
                        f"{devices} --xla_backend_optimization_level=0 "
                        "--xla_llvm_disable_expensive_passes=true").strip()
    return env


@pytest.fixture(scope="module")
def forced(tmp_path_factory):
    d = tmp_path_factory.mktemp("sharding")
    out = d / "out.json"
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(out), str(d / "odd")],
                          env=_env(4), capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text()), proc.stderr


def test_four_devices_train_the_one_device_runs(forced):
    """Runs and envs split over a 2 x 2 mesh: the same parameters and metrics as on one
    device, and the two seeds differ."""
    import numpy as np

    res, _ = forced
    assert res["count"] == 4
    one, grid = res["one"], res["grid"]
    np.testing.assert_allclose(grid["params"], one["params"], atol=2e-5)
    np.testing.assert_allclose(np.array(sorted(grid["rows"]), float),
                               np.array(sorted(one["rows"]), float),
                               rtol=1e-4, atol=1e-5, equal_nan=True)
    assert not np.allclose(one["params"][0], one["params"][1])
    assert len(one["rows"]) == 4 and all(np.isfinite(r[2]) for r in one["rows"] if r[1] == 2)


def test_the_batch_lies_split(forced):
    """The rollout state: seeds on the mesh's runs axis, each seed's envs on its envs axis."""
    res, _ = forced
    assert res["one"]["obs_devices"] == 1
    assert res["grid"]["obs_devices"] == 4
    assert res["grid"]["obs_spec"][:2] == [sharding.RUNS, sharding.ENVS]


def test_batch_not_dividing_is_one_line(forced):
    res, err = forced
    assert res["odd_exit"] == 2
    line = [x for x in err.splitlines() if "error:" in x]
    assert len(line) == 1 and "multiple of 2" in line[0], err[-2000:]


def test_more_devices_than_present_is_one_line(tmp_path, capsys):
    code = main(["train", "--env", "SnakeThree", "--devices", "3", "--total-steps", "100",
                 "--out", str(tmp_path / "run"), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--devices 3" in err[-1] and "at most" in err[-1]


def test_layout_split_rules():
    assert sharding.split(4, 2, 8, vmapped=True) == (2, 2)
    assert sharding.split(4, 2, 8, vmapped=False) == (1, 4)
    assert sharding.split(2, 3, 8, vmapped=True) == (1, 2)
    with pytest.raises(ValueError, match="multiple of 4"):
        sharding.split(4, 1, 6, vmapped=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_train_one_run(tmp_path, forced):
    """Two processes of one CPU device each, joined by ``--coordinator``, train one run split
    over both; process 0 writes it, and it equals the run of one process on one device (the
    same settings as ``SCRIPT``'s)."""
    flags = ["--env", "InvertedPendulum", "--total-steps", "256", "--num-envs", "8",
             "--unroll-length", "16", "--num-minibatches", "2", "--update-epochs", "2",
             "--prop-steps", "1", "--profile", "fast", "--max-episode-steps", "20",
             "--reset-pool", "4", "--no-progress", "--compile-cache", "none"]
    port = _free_port()
    env = _env(1)
    procs = [subprocess.Popen(
        [sys.executable, "-m", "nervenet_jax.cli", "train", *flags, "--devices", "2",
         "--out", str(tmp_path / "two"), "--coordinator", f"localhost:{port}",
         "--num-processes", "2", "--process-id", str(k)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for k in (0, 1)]
    outs = [p.communicate(timeout=900) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    two = [json.loads(x) for x in
           (tmp_path / "two" / "seed0" / "metrics.jsonl").read_text().splitlines()]
    one = [r for r in forced[0]["one"]["rows"] if r[0] == 0]  # [run, iteration, return, kl]
    assert [r["iteration"] for r in two] == [r[1] for r in one] == [1, 2]
    assert abs(two[-1]["episode_return"] - one[-1][2]) < 1e-3
    assert abs(two[-1]["kl"] - one[-1][3]) < 1e-4 + 1e-3 * abs(one[-1][3])
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["devices"] == 2 and summary["env_shards"] == 2
