"""The benchmark grid: one record per configuration, with the fields issue 4 names."""

from __future__ import annotations

import json
import types

import jax.numpy as jnp
import pytest

from nervenet_jax import bench
from nervenet_jax import records as bench_records_lib

FIELDS = ("device", "env", "model", "profile", "num_envs", "seeds", "raw_env_steps_per_s",
          "train_env_steps_per_s", "compile_s", "peak_memory_bytes")


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    plan = bench.BenchPlan(envs=("InvertedPendulum",), models=("mlp",), profiles=("fast",),
                           num_envs=(2,), seeds=(1, 2), unroll_length=4, iterations=1,
                           raw_steps=4, reset_pool=2)
    heard = []
    recs = bench.run(plan, out, progress=lambda what, result: heard.append((what, result)))
    # the raw-stepping number is heard before the training beside it, then each record
    assert [w for w, _ in heard] == ["raw", "record", "record"]
    assert heard[0][1]["raw_env_steps_per_s"] == recs[0]["raw_env_steps_per_s"]
    assert [r for _, r in heard[1:]] == recs
    return recs, out


def test_one_record_per_configuration_written_as_json(records):
    recs, out = records
    assert [(r["model"], r["seeds"]) for r in recs] == [("mlp", 1), ("mlp", 2)]
    files = sorted(out.glob("*.json"))
    assert [p.name.endswith(f"_InvertedPendulum_mlp_pool2_fast_n2_s{s}.json") for p, s in
            zip(files, (1, 2), strict=True)] == [True, True]
    for rec, path in zip(recs, files, strict=True):
        assert json.loads(path.read_text()) == rec
        for field in FIELDS[:-1]:
            assert rec[field] is not None, field
        assert rec["raw_env_steps_per_s"] > 0 and rec["train_env_steps_per_s"] > 0
        assert rec["compile_s"] > 0 and rec["unroll_length"] == 4 and rec["reset_pool"] == 2


def test_multi_seed_record_has_its_wall_ratio(records):
    one, two = records[0]
    assert "wall_ratio_vs_one_seed" not in one
    assert two["wall_ratio_vs_one_seed"] == pytest.approx(two["train_wall_s"] / one["train_wall_s"])
    table = bench_records_lib.render([one, two])
    assert table.count("\n") == 3 and "InvertedPendulum" in table


def test_training_in_calls_is_timed_as_the_cli_runs_it(tmp_path, monkeypatch):
    """``--iterations-per-call``: the CLI's driver (``driver.compile_runs``, run for real in
    tests/test_train_cli.py) compiled once and run twice, warm then timed; its own file."""
    from nervenet_jax import driver

    compiled, loops = [], []

    def compile_runs(config, args, callback=None, on_params=None, setup=None,
                     iterations_per_call=10, batching=None):
        compiled.append((config.num_iterations, iterations_per_call, len(args[0]),
                         config.env.name, callback))
        go = lambda: loops.append(iterations_per_call) or types.SimpleNamespace(  # noqa: E731
            params=jnp.zeros(2))
        return driver.Compiled(go, 0.5)

    monkeypatch.setattr(driver, "compile_runs", compile_runs)
    plan = bench.BenchPlan(envs=("SnakeThree",), models=("mlp",), num_envs=(2,), seeds=(2,),
                           unroll_length=4, iterations=3, raw_steps=0, iterations_per_call=5)
    (rec,) = bench.run(plan, tmp_path)
    assert compiled == [(3, 5, 2, "SnakeThree", None)] and loops == [5, 5]
    assert rec["iterations_per_call"] == 3  # no more than the run has
    assert rec["train_env_steps_per_s"] > 0 and rec["mujoco_mjx"]
    (path,) = tmp_path.glob("*.json")
    assert path.name.endswith("_SnakeThree_mlp_calls3_fast_n2_s2.json")
    from nervenet_jax import cli

    args = cli.build_parser().parse_args(["bench", "--iterations-per-call", "5"])
    assert bench.BenchPlan.from_args(args).iterations_per_call == 5


def test_raw_steps_zero_times_training_alone(tmp_path, monkeypatch):
    """The grid's bookkeeping without raw stepping; ``training`` itself runs in ``records``."""
    calls = []

    def training(cfg, seeds, iterations_per_call=0):
        calls.append((cfg.env.name, cfg.network.model, cfg.run.num_envs, cfg.perf.reset_pool,
                      seeds))
        return {"train_env_steps_per_s": 100.0, "compile_s": 2.0, "train_wall_s": 0.5}

    def no_raw(*args, **kwargs):
        raise AssertionError("raw_steps=0 must not step the envs")

    monkeypatch.setattr(bench, "training", training)
    monkeypatch.setattr(bench, "raw_stepping", no_raw)
    plan = bench.BenchPlan(envs=("SnakeThree",), models=("mlp",), profiles=("fast",),
                           num_envs=(2,), seeds=(1,), unroll_length=4, iterations=1,
                           raw_steps=0, reset_pool=2)
    (rec,) = bench.run(plan, tmp_path)
    assert calls == [("SnakeThree", "mlp", 2, 2, 1)]
    assert rec["raw_env_steps_per_s"] is None and "train_over_raw" not in rec
    assert rec["train_env_steps_per_s"] == 100.0 and rec["compile_s"] == 2.0
    assert json.loads(next(tmp_path.glob("*.json")).read_text()) == rec
    assert "SnakeThree" in bench_records_lib.render([rec])
    with pytest.raises(ValueError, match="measures nothing"):
        bench.run(bench.BenchPlan(raw_steps=0, skip_train=True), None)


def test_prop_loops_are_a_grid_axis_for_the_gnns_only(tmp_path, monkeypatch):
    calls = []

    def training(cfg, seeds, iterations_per_call=0):
        calls.append((cfg.network.model, cfg.perf.prop_loop))
        return {"train_env_steps_per_s": 100.0, "compile_s": 2.0, "train_wall_s": 0.5}

    monkeypatch.setattr(bench, "training", training)
    plan = bench.BenchPlan(envs=("SnakeThree",), models=("nervenet", "mlp"), num_envs=(2,),
                           raw_steps=0, prop_loop=("scan", "unroll"))
    recs = bench.run(plan, tmp_path)
    assert calls == [("nervenet", "scan"), ("nervenet", "unroll"), ("mlp", "scan")]
    assert [r.get("prop_loop") for r in recs] == ["scan", "unroll", None]
    assert len(list(tmp_path.glob("*.json"))) == 3


def test_rk4_loops_are_a_grid_axis_for_rk4_profiles_only(tmp_path, monkeypatch):
    from nervenet_jax import cli

    raws, trains = [], []

    def raw_stepping(env, profile, n, steps, mode, pool, rk4_loop, physics_impl="jax"):
        raws.append((profile, rk4_loop))
        return {"raw_env_steps_per_s": 50.0, "raw_compile_s": 1.0, "batch_mode": "vmap",
                "reset_pool": pool}

    def training(cfg, seeds, iterations_per_call=0):
        trains.append((cfg.env.profile, cfg.perf.rk4_loop))
        return {"train_env_steps_per_s": 40.0, "compile_s": 2.0, "train_wall_s": 0.5}

    monkeypatch.setattr(bench, "raw_stepping", raw_stepping)
    monkeypatch.setattr(bench, "training", training)
    plan = bench.BenchPlan(envs=("SnakeThree",), models=("mlp",), num_envs=(2,), raw_steps=1,
                           profiles=("faithful", "fast"), rk4_loop=("rolled", "mjx"))
    recs = bench.run(plan, tmp_path)
    expected = [("faithful", "rolled"), ("faithful", "mjx"), ("fast", "rolled")]
    assert raws == trains == expected  # Euler (fast) is timed once, whatever the RK4 loop
    assert [r.get("rk4_loop") for r in recs] == ["rolled", "mjx", None]
    names = sorted(f.name for f in tmp_path.glob("*.json"))
    assert len(names) == 3 and sum("_rolled_faithful_" in n for n in names) == 1
    assert bench.BenchPlan.from_args(cli.build_parser().parse_args(
        ["bench", "--rk4-loop", "mjx,rolled"])).rk4_loop == ("mjx", "rolled")


def test_physics_impls_are_a_grid_axis_timed_in_one_process(tmp_path, monkeypatch):
    from nervenet_jax import cli, envs

    raws, trains = [], []

    def raw_stepping(env, profile, n, steps, mode, pool, rk4_loop, physics_impl="jax"):
        raws.append(physics_impl)
        return {"raw_env_steps_per_s": 50.0, "raw_compile_s": 1.0, "batch_mode": "vmap",
                "reset_pool": pool}

    def training(cfg, seeds, iterations_per_call=0):
        trains.append(cfg.env.physics_impl)
        return {"train_env_steps_per_s": 40.0, "compile_s": 2.0, "train_wall_s": 0.5}

    monkeypatch.setattr(bench, "raw_stepping", raw_stepping)
    monkeypatch.setattr(bench, "training", training)
    monkeypatch.setattr(envs.base, "warp_installed", lambda: True)  # nothing is stepped here
    plan = bench.BenchPlan.from_args(cli.build_parser().parse_args(
        ["bench", "--envs", "SnakeThree", "--models", "mlp", "--num-envs", "2",
         "--raw-steps", "1", "--physics-impls", "jax,warp"]))
    recs = bench.run(plan, tmp_path)
    assert raws == trains == ["jax", "warp"]
    assert [r["physics_impl"] for r in recs] == ["jax", "warp"]
    names = sorted(f.name for f in tmp_path.glob("*.json"))
    assert [n.split("_", 1)[1] for n in names] == ["SnakeThree_mlp_fast_n2_s1.json",
                                                    "SnakeThree_mlp_warp_fast_n2_s1.json"]


def test_gnn_variants_get_their_own_file_names(tmp_path):
    rec = {"device": "NVIDIA H100 80GB HBM3", "env": "CentipedeSix", "model": "nervenet",
           "profile": "fast", "num_envs": 4096, "seeds": 1, "message_passing": "dense",
           "prop_steps": 2}
    assert bench._write(rec, tmp_path).name == \
        "nvidia-h100-80gb-hbm3_CentipedeSix_nervenet_dense_t2_fast_n4096_s1.json"
    rec.update(message_passing="segment", prop_steps=4)
    assert bench._write(rec, tmp_path).name == \
        "nvidia-h100-80gb-hbm3_CentipedeSix_nervenet_fast_n4096_s1.json"
    rec.update(matmul_precision="bf16x3", typed_matmul="select", reset_pool=4096)
    assert bench._write(rec, tmp_path).name == \
        "nvidia-h100-80gb-hbm3_CentipedeSix_nervenet_bf16x3_select_pool4096_fast_n4096_s1.json"
    assert "bf16x3_select_pool4096" in bench_records_lib.render([rec])
    rec.update(batch_mode="map")  # a lax.map record does not overwrite the vmap one
    assert bench._write(rec, tmp_path).name.endswith("_pool4096_map_fast_n4096_s1.json")
    rec.update(batch_mode="vmap", prop_loop="unroll")  # nor an unrolled one the scanned one
    assert bench._write(rec, tmp_path).name.endswith("_select_unroll_pool4096_fast_n4096_s1.json")


def test_render_puts_the_records_between_markers_and_plots_them(records, tmp_path):
    """``bench --render``: the table replaces its previous version; other JSON is skipped."""
    from nervenet_jax import cli

    recs, out = records
    folder = tmp_path / "results"
    folder.mkdir()
    for p in out.glob("*.json"):
        (folder / p.name).write_text(p.read_text())
    (folder / "zero_shot_table.json").write_text(json.dumps({"rows": []}))  # not a record
    raw = {"device": "NVIDIA H100 80GB HBM3", "env": "SnakeThree", "profile": "fast",
           "num_envs": 4096, "raw_env_steps_per_s": 2.0e5, "batch_mode": "vmap",
           "mujoco_mjx": "4.2.0"}
    (folder / "mjx-4.2").mkdir()  # another MJX's records, in a subfolder
    (folder / "mjx-4.2" / "env_raw.json").write_text(json.dumps(raw))
    assert len(bench_records_lib.bench_records(folder)) == 3

    series = bench_records_lib.throughput_series(bench_records_lib.bench_records(folder))
    train = [k for k in series if "mlp x1 seeds" in k]
    assert len(train) == 1 and series[train[0]] == ([2], [recs[0]["train_env_steps_per_s"]])
    raw_lines = [k for k in series if "raw stepping" in k]
    assert sorted(series[k][0][0] for k in raw_lines) == [2, 4096]  # 8-seed raw not repeated
    warp = dict(raw, physics_impl="warp")  # Warp's raw stepping is a line of its own
    labels = [bench_records_lib.series_label(r, "raw_env_steps_per_s") for r in (raw, warp)]
    assert labels[0] != labels[1] and labels[1].endswith("vmap, warp, MJX 4.2.0")

    doc = tmp_path / "bench.md"
    doc.write_text("# Benchmarks\n\nhand-written notes\n")
    plot = tmp_path / "pics" / "throughput.png"
    args = ["bench", "--render", str(folder), "--doc", str(doc), "--plot", str(plot)]
    assert cli.main(args) == 0
    first = doc.read_text()
    assert plot.stat().st_size > 0 and "](pics/throughput.png)" in first
    assert first.startswith("# Benchmarks\n\nhand-written notes\n")
    assert first.count(bench_records_lib.RENDER_START) == 1 and "3 records." in first
    assert "| NVIDIA H100 80GB HBM3 | 4.2.0 | SnakeThree |" in first
    (folder / "mjx-4.2" / "env_raw.json").unlink()
    assert cli.main(args) == 0
    second = doc.read_text()
    assert second.count(bench_records_lib.RENDER_START) == 1 and "2 records." in second
    assert "hand-written notes" in second and "3 records." not in second

    assert cli.main(["bench", "--render", str(tmp_path / "pics"), "--doc", str(doc)]) == 2
    assert doc.read_text() == second
