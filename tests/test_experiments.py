"""The experiment scripts' host-side helpers (no device; one tiny compile)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_pretrain_archive_stays_below_the_size_limit(tmp_path):
    pretrain = _script("pretrain")
    run = tmp_path / "runs" / "nervenet-SnakeThree-small"
    for seed in (0, 1):
        (run / f"seed{seed}").mkdir(parents=True)
        (run / f"seed{seed}" / "checkpoint.npz").write_bytes(os.urandom(20_000))
        (run / f"seed{seed}" / "metrics.jsonl").write_text('{"env_steps": 1}\n')
        for step in range(6):  # incompressible snapshots: 12 x 20 kB
            snap = run / f"seed{seed}" / "snapshots" / f"step{step:010d}"
            snap.mkdir(parents=True)
            (snap / "checkpoint.npz").write_bytes(os.urandom(20_000))
    archive = tmp_path / "runs-x.tar.gz"
    assert pretrain.pack_run(run, archive, limit=10**6) == 0  # fits: everything goes in
    with tarfile.open(archive) as tar:
        assert sum(n.endswith("checkpoint.npz") for n in tar.getnames()) == 14
    left_out = pretrain.pack_run(run, archive, limit=150_000)
    assert 0 < left_out < 12 and archive.stat().st_size <= 150_000
    with tarfile.open(archive) as tar:
        names = tar.getnames()
    prefix = "runs/nervenet-SnakeThree-small"
    for seed in (0, 1):  # the final checkpoints and the metrics are never left out
        assert f"{prefix}/seed{seed}/checkpoint.npz" in names
        assert f"{prefix}/seed{seed}/metrics.jsonl" in names
    snaps = [n for n in names if "/snapshots/step" in n and n.endswith(".npz")]
    assert len(snaps) == 12 - left_out


def _fake_checkpoint(folder: Path, rng: np.random.Generator) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "checkpoint.npz", **{"params/w": rng.normal(size=2000),
                                           "optimizer/mu/w": rng.normal(size=4000),
                                           "meta": np.array('{"format": 1}')})


def test_pretrain_splits_many_seeds_and_slims_snapshots(tmp_path):
    pretrain = _script("pretrain")
    rng = np.random.default_rng(0)
    run = tmp_path / "runs" / "nervenet-CentipedeSix-x"
    for seed in range(5):
        _fake_checkpoint(run / f"seed{seed}", rng)
        (run / f"seed{seed}" / "metrics.jsonl").write_text('{"env_steps": 1}\n')
        for step in (512, 1024):
            _fake_checkpoint(run / f"seed{seed}" / "snapshots" / f"step{step:010d}", rng)
    _fake_checkpoint(run / "best", rng)
    (run / "summary.json").write_text("{}")
    snap = Path("seed3") / "snapshots" / "step0000001024" / "checkpoint.npz"
    weights = np.load(run / snap)["params/w"]
    out = tmp_path / "out"
    out.mkdir()
    left = pretrain.pack_job(run, out, per_archive=2)
    assert sorted(left) == [f"runs-nervenet-CentipedeSix-x-part{k}.tar.gz" for k in range(3)]
    assert set(left.values()) == {0}
    members = {}
    for name in left:
        with tarfile.open(out / name) as tar:
            members[name] = [m for m in tar.getnames() if m.endswith((".npz", ".json", ".jsonl"))]
            tar.extractall(tmp_path / "back", filter="data")
    prefix = "runs/nervenet-CentipedeSix-x"
    part0, part2 = members["runs-nervenet-CentipedeSix-x-part0.tar.gz"], \
        members["runs-nervenet-CentipedeSix-x-part2.tar.gz"]
    assert f"{prefix}/best/checkpoint.npz" in part0 and f"{prefix}/summary.json" in part0
    assert not any("/best/" in m or m.endswith("summary.json") for m in part2)
    assert {m.split("/")[2] for m in part2} == {"seed4"}
    back = tmp_path / "back" / prefix
    originals = sorted(p.relative_to(run) for p in run.rglob("*") if p.is_file())
    assert sorted(p.relative_to(back) for p in back.rglob("*") if p.is_file()) == originals
    with np.load(back / snap) as z:  # the optimiser state is gone, the weights are kept
        assert sorted(z.files) == ["meta", "params/w"]
        np.testing.assert_array_equal(z["params/w"], weights)
    with np.load(back / "seed3" / "checkpoint.npz") as z:  # the final one keeps it, to resume
        assert "optimizer/mu/w" in z.files
    assert pretrain.slim_snapshots(run) == 0  # already slim: nothing rewritten


def test_pretrain_records_a_job_stopped_at_the_deadline(tmp_path):
    pretrain = _script("pretrain")
    out = tmp_path / "out"
    run = out / "runs" / "nervenet-SnakeThree-x"
    (out / "records").mkdir(parents=True)
    partial = {"run": run.name, "device": "NVIDIA H100 80GB HBM3", "compile_s": 50.0,
               "config": {"num_envs": 4, "unroll_length": 8}}
    (out / "records" / f"{run.name}.partial.json").write_text(json.dumps(partial))
    for seed, last in ((0, 300.0), (1, None)):  # a resumed run: counting starts at 1,000
        rows = [{"env_steps": 1000 + 32 * k, "wall_s": 0.5 * k,
                 "episode_return": last if k == 3 else None} for k in range(1, 4)]
        (run / f"seed{seed}").mkdir(parents=True)
        (run / f"seed{seed}" / "metrics.jsonl").write_text(
            "\n".join(json.dumps(r) for r in rows) + "\n")
        _fake_checkpoint(run / f"seed{seed}", np.random.default_rng(seed))
    _fake_checkpoint(run / "best", np.random.default_rng(2))  # pack() need not finalize it
    pretrain.pack(out)
    [rec] = json.loads((out / "records.json").read_text())
    assert rec["stopped_at_deadline"] and rec["device"] == "NVIDIA H100 80GB HBM3"
    assert rec["env_steps"] == 2 * 3 * 32 and rec["wall_s"] == 1.5
    assert rec["train_env_steps_per_s"] == pytest.approx(192 / 1.5)
    assert rec["final_return"] == {"0": 300.0, "1": None} and rec["compile_s"] == 50.0
    assert not list((out / "records").glob("*.partial.json"))


def test_pretrain_plans_hold_valid_configs_and_name_jobs_that_exist():
    from nervenet_jax.train import TrainConfig

    pretrain = _script("pretrain")
    names = {spec["name"] for plan in pretrain.PLANS.values() for spec in plan}
    for plan, specs in pretrain.PLANS.items():
        assert len({s["name"] for s in specs}) == len(specs), plan  # one run folder per job
        for spec in specs:
            TrainConfig.from_dict(spec["config"]).validate()
            assert spec.get("resume_name", spec["name"]) in names, (plan, spec["name"])


def test_pretrain_resume_prefers_the_jobs_own_runs_then_the_named_ones(tmp_path):
    pretrain = _script("pretrain")
    [spec] = pretrain.PLANS["snake-directed-32x64-faithful"]
    assert spec["config"]["profile"] == "faithful" and spec["resume_name"] != spec["name"]

    def runs(name: str, steps: int) -> Path:
        for seed in spec["seeds"]:
            folder = tmp_path / "runs" / name / f"seed{seed}"
            folder.mkdir(parents=True)
            np.savez(folder / "checkpoint.npz",
                     meta=np.array(json.dumps({"format": 1, "env_steps": steps})))
        return tmp_path / "runs" / name

    assert pretrain.with_resume(spec, str(tmp_path)) == spec  # nothing there: from the start
    named = runs(spec["resume_name"], 12_000_000)
    first = pretrain.with_resume(spec, str(tmp_path))
    assert first["resume"] == str(named) and first["config"]["total_steps"] == 2_500_000
    assert first["config"]["gae_lambda"] == 1.0  # the job's own settings, not the named run's
    own = runs(spec["name"], 13_000_000)  # a later call goes on from this job's own runs
    second = pretrain.with_resume(spec, str(tmp_path))
    assert second["resume"] == str(own) and second["config"]["total_steps"] == 1_500_000
    [straight] = pretrain.PLANS["snake-directed-32x64-faithful-a"]  # the stage after the first
    runs(straight["resume_name"], 6_000_000)
    assert pretrain.with_resume(straight, str(tmp_path))["config"]["total_steps"] == 2_500_000
    [four] = pretrain.PLANS["snake-directed-four-32x64-faithful-a"]  # SnakeFour's, from its own
    assert four["resume_name"] == pretrain.PLANS["snake-directed-four-32x64"][0]["name"]
    assert four["config"]["env"] == "SnakeFour" != straight["config"]["env"]
    runs_done = runs(spec["name"] + "-done", 14_500_000)
    assert pretrain.with_resume(dict(spec, name=runs_done.name), str(tmp_path)) is None


def test_zero_shot_cache_follows_the_checkpoint_file(tmp_path, monkeypatch):
    zero_shot = _script("zero_shot")
    calls = []

    def fake_evaluate(policy, episodes, seed):
        calls.append(policy)
        return {"reward_mean": float(len(calls)), "length_mean": 10.0, "episodes": episodes}

    monkeypatch.setattr(zero_shot.checkpoint, "load", lambda path: path)
    monkeypatch.setattr(zero_shot.evaluate, "policy_for", lambda ck, *a: ck)
    monkeypatch.setattr(zero_shot.evaluate, "evaluate", fake_evaluate)
    ck = tmp_path / "nervenet" / "SnakeThree" / "seed0" / "checkpoint.npz"
    ck.parent.mkdir(parents=True)
    ck.write_bytes(b"first")
    cache: dict = {}

    def cell(refresh: bool = False) -> float:
        return zero_shot.evaluate_cell("NerveNet", "SnakeThree", "SnakeFour", tmp_path, 3,
                                       cache, lambda key: None, refresh)["reward"]

    assert cell() == 1.0 and cell() == 1.0 and len(calls) == 1  # cached
    ck.write_bytes(b"retrained")
    assert cell() == 2.0 and len(calls) == 2  # a changed checkpoint is evaluated again
    (entry,) = cache.values()
    assert entry["mujoco"] == zero_shot.mujoco.__version__
    assert cell(refresh=True) == 2.0 and len(calls) == 2  # same file, same MuJoCo: kept
    del entry["mujoco"]  # a cell measured before cells recorded their MuJoCo
    del entry["checkpoint_sha1"]
    assert cell() == 2.0 and len(calls) == 2  # reused unless refreshed
    assert cell(refresh=True) == 3.0 and cell() == 3.0 and len(calls) == 3
    cache[next(iter(cache))]["mujoco"] = "3.1.0"  # another MuJoCo's number
    assert cell() == 3.0 and cell(refresh=True) == 4.0 and len(calls) == 4
    ck.write_bytes(b"once more")  # a column shown from the cache only: no stale cell
    assert zero_shot.evaluate_cell("NerveNet", "SnakeThree", "SnakeFour", tmp_path, 3, cache,
                                   lambda key: None, evaluate_missing=False) is None
    assert len(calls) == 4


def test_zero_shot_runs_sharing_a_record_keep_each_others_cells(tmp_path):
    """Two runs refreshing different cells of one record: neither undoes the other's."""
    zero_shot = _script("zero_shot")
    record = tmp_path / "zero_shot_snake.json"
    stale = {"a": {"reward_mean": 0.0}, "b": {"reward_mean": 0.0}, "c": {"reward_mean": 7.0}}
    record.write_text(json.dumps({"cells": stale}))
    first, second = json.loads(record.read_text())["cells"], json.loads(record.read_text())["cells"]
    first["a"] = {"reward_mean": 1.0}
    zero_shot.save_record(record, "snake", first, {"a"})
    second["b"] = {"reward_mean": 2.0}
    zero_shot.save_record(record, "snake", second, {"b"})  # its stale "a" must not win
    first["new"] = {"reward_mean": 3.0}
    zero_shot.save_record(record, "snake", first, {"a", "new"})  # nor the first's stale "b"
    cells = json.loads(record.read_text())["cells"]
    assert {k: v["reward_mean"] for k, v in cells.items()} == {"a": 1.0, "b": 2.0, "c": 7.0,
                                                               "new": 3.0}
    assert not list(tmp_path.glob("*.tmp"))


def test_zero_shot_block_goes_into_a_fresh_docs_folder(tmp_path):
    zero_shot = _script("zero_shot")
    md = tmp_path / "new" / "results.md"
    zero_shot.write_block(md, "snake", "<!-- zero-shot:snake -->\nA\n<!-- /zero-shot:snake -->")
    zero_shot.write_block(md, "snake", "<!-- zero-shot:snake -->\nB\n<!-- /zero-shot:snake -->")
    text = md.read_text()
    assert text.startswith("# Results") and "B" in text and "\nA\n" not in text


def test_finetune_bins_carry_gaps_and_read_both_record_kinds(tmp_path):
    fb = _script("finetune_bins")
    x, y = fb.carried([(2048, None), (4096, 10.0), (6144, None), (8192, 30.0)])
    assert list(x) == [2048, 4096, 6144, 8192]
    assert np.isnan(y[0]) and list(y[1:]) == [10.0, 10.0, 30.0]
    # bins of 5,000 steps: [0, 5000) holds 2048 (nan) and 4096 (10); [5000, 10000) 10 and 30
    assert fb.bins(x, y, 5000, 10000) == [10.0, 20.0]
    record = {"seeds": [0, 1], "rows": [{"scheme": "nervenet", "target": "CentipedeTen",
                                          "finetune": {"curve": [], "curves": [
                                              [(2048, 1.0)], [(2048, 3.0)]], "seeds": [0, 1],
                                              "scratch_curve": [(2048, -5.0)]}}]}
    (tmp_path / "transfer.json").write_text(json.dumps(record))
    families = fb.record_curves(tmp_path / "transfer.json")
    assert [len(seeds) for _, seeds in families] == [2, 1]
    assert "from scratch" in families[1][0] and families[0][1][1][0] == "seed1"
    run = tmp_path / "scratch"
    (run / "seed0").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"config": {"env": "SnakeSix", "model": "mlp"}}))
    (run / "seed0" / "metrics.jsonl").write_text(
        '{"env_steps": 2048, "episode_return": 2.0}\n{"env_steps": 4096, "episode_return": 4.0}\n')
    [(label, [(seed, xs, ys)])] = fb.record_curves(run)
    assert label.startswith("mlp from scratch on SnakeSix") and list(ys) == [2.0, 4.0]


def _one_seed_table(seed: int, reward: float, curve: list, with_seeds: bool = True) -> dict:
    row = {"target": "CentipedeTen", "scheme": "treenet", "reward_mean": reward,
           "length_mean": 10.0 * seed, "env": "CentipedeTen", "deterministic": False,
           "finetune": {"curve": curve, "curves": [curve], "seeds": [seed]}}
    table = {"source": "CentipedeSix", "model": "treenet", "profile": "faithful",
             "episodes": 10, "rows": [row, {"target": "CentipedeTen", "scheme": "random",
                                            "reward_mean": -30.0}]}
    if with_seeds:
        table["seeds"] = [seed]
    else:  # an older record: one curve, no seeds
        row["finetune"] = {"curve": curve}
    return table


def test_merge_transfer_tables_is_one_multi_seed_table(tmp_path, monkeypatch):
    from nervenet_jax.transfer import merge_tables

    a = _one_seed_table(1, 30.0, [(2048, 1.0), (4096, 5.0), (6144, 9.0)], with_seeds=False)
    b = _one_seed_table(0, 10.0, [(2048, None), (4096, 3.0)])
    for k, t in enumerate((a, b)):
        (tmp_path / f"t{k}.json").write_text(json.dumps(t))
    merge = _script("merge_transfer")
    out = str(tmp_path / "m.json")
    monkeypatch.setattr(sys, "argv", ["merge", str(tmp_path / "t0.json"), "--out", out])
    with pytest.raises(SystemExit, match="--missing-seed"):
        merge.main()
    monkeypatch.setattr(sys, "argv", ["merge", str(tmp_path / "t0.json"),
                                      str(tmp_path / "t1.json"), "--out", out,
                                      "--missing-seed", "1"])
    merge.main()
    merged = json.loads((tmp_path / "m.json").read_text())
    assert merged["seeds"] == [1, 0]
    row, rand = merged["rows"]
    assert row["reward_mean"] == 20.0 and row["reward_seed_std"] == 10.0
    assert [r["seed"] for r in row["per_seed"]] == [1, 0] and row["length_mean"] == 5.0
    ft = row["finetune"]
    assert ft["seeds"] == [1, 0] and len(ft["curves"]) == 2 and len(ft["curve"]) == 2
    # the mean leaves out a run without a return yet: 1.0 alone, then (5 + 3) / 2
    assert [y for _, y in ft["curve"]] == [1.0, 4.0] and rand["reward_mean"] == -30.0
    b["seeds"] = [1]
    with pytest.raises(ValueError, match="repeat"):
        merge_tables([dict(a, seeds=[1]), b])
    with pytest.raises(ValueError, match="different 'source'"):
        merge_tables([dict(a, seeds=[2]), dict(b, source="CentipedeFour")])


def test_pick_checkpoints_lists_candidates_from_a_step_and_picks_per_seed(tmp_path):
    pick = _script("pick_checkpoints")
    for seed in (0, 1):
        for step in (1_000_000, 2_048_000, 3_072_000):
            (tmp_path / f"seed{seed}" / "snapshots" / f"step{step:010d}").mkdir(parents=True)
    cands = pick.candidates(tmp_path, 2_000_000)
    assert list(cands) == ["seed0", "seed1"]
    assert [p.name for p in cands["seed0"]] == ["seed0", "step0002048000", "step0003072000"]
    scores = {str(p): {"reward_mean": float(i)} for i, p in enumerate(cands["seed0"])}
    scores |= {str(p): {"reward_mean": -float(i)} for i, p in enumerate(cands["seed1"])}
    assert pick.pick(scores, cands) == {"seed0": str(cands["seed0"][2]),
                                        "seed1": str(tmp_path / "seed1")}
    with pytest.raises(ValueError, match="no seed"):
        pick.candidates(tmp_path / "seed0", 0)


def test_interpret_finds_the_period_and_phases_of_a_synthetic_gait():
    """Hip states that circle with period 12 steps, same-side neighbours half a cycle apart
    and the right hips a quarter behind the left: the analysis reads the period and the
    phases within a side back."""
    interpret = _script("interpret")
    names = ["torso_0"] + [f"{'left' if k % 2 == 0 else 'right'}hip_{k}" for k in range(6)]
    t = np.arange(600)
    rng = np.random.default_rng(0)
    basis = rng.normal(size=(2, 16))
    states = np.zeros((len(t), len(names), 16))
    for k in range(6):
        shift = 0.5 * (k // 2) + (0.25 if k % 2 else 0.0)
        ang = 2 * np.pi * (t / 12.0 - shift)
        states[:, 1 + k] = np.stack([np.cos(ang), np.sin(ang)], 1) @ basis
    res = interpret.analyse(states + 0.01 * rng.normal(size=states.shape), names, skip=50)
    assert abs(res["period_steps"] - 12.0) < 0.3
    assert all(abs(x - 0.5) < 0.05 for x in res["phase_same_side"])
    assert all(abs(x - 0.5 * (k // 2) % 1.0) < 0.05 for k, x in
               enumerate(res["phase_vs_front_leg"]))
    assert res["between_leg_variance"]["left"] < 0.01  # every leg on one circle
    assert sum(res["explained_variance"]["left"]) > 0.95


def test_time_to_walk_recipes_build_valid_configs_and_overrides_parse():
    from nervenet_jax import TrainConfig

    ttw = _script("time_to_walk")
    for name, flags in ttw.RECIPES.items():
        cfg = TrainConfig.from_flat(**flags)
        cfg.validate()
        assert len(cfg.run.seeds) == 3, name  # the issue's protocol: a mean over 3 seeds
    assert ttw.parse_set(["total_steps=6e6", "num_envs=1024", "seeds=0,1", "lr_schedule=linear",
                          "learning_rate=3e-4"]) == {
        "total_steps": 6_000_000, "num_envs": 1024, "seeds": (0, 1), "lr_schedule": "linear",
        "learning_rate": 3e-4}
    with pytest.raises(SystemExit, match="name=value"):
        ttw.parse_set(["total_steps"])
    with pytest.raises(SystemExit, match="unknown recipe"):
        ttw.run("no-such-recipe", {}, 1, 2500.0, Path("unused"))


def test_table52_ratio_compares_training_returns_at_equal_steps(tmp_path, monkeypatch):
    """The multi-task run's last 40 iterations against the single-walker run's 40 that end at
    the same env steps, both means over seeds; rewards come from the multitask records."""
    t52 = _script("table52")
    monkeypatch.setattr(t52, "RESULTS", tmp_path)
    monkeypatch.setattr(t52, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(t52, "SETS", {"MLP": ("mlp-sharing", "multi", "mlp")})
    steps = 2048

    def write(run: str, rows_per_seed: list[list[dict]]) -> None:
        for s, rows in enumerate(rows_per_seed):
            d = tmp_path / "runs" / run / f"seed{s}"
            d.mkdir(parents=True)
            (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))

    multi = [[{"env_steps": steps * (i + 1),
               **{f"{w}/episode_return": 10.0 * (s + 1) for w in t52.WALKERS}}
              for i in range(50)] for s in range(2)]  # seeds 10 and 20: mean 15
    write("multi", multi)
    for w in t52.WALKERS:  # 100 iterations: 30 up to the multi run's end, then 60
        write(f"h200-mlp-{w}-fast", [[{"env_steps": steps * (i + 1),
                                      "episode_return": 30.0 if i < 50 else 60.0}
                                     for i in range(100)]])
    (tmp_path / "multitask").mkdir()
    (tmp_path / "multitask" / "mlp-sharing-Walkers.json").write_text(json.dumps(
        {"env_steps_per_body": 50 * steps, "mean": {w: 1.0 for w in t52.WALKERS}}))
    table = t52.build()["MLP"]
    cell = table["walkers"]["WalkerHopper"]
    assert cell["multi_train_return"] == pytest.approx(15.0)
    assert cell["single_train_return"] == pytest.approx(30.0)  # not the later 60
    assert cell["ratio"] == pytest.approx(0.5) and cell["at_env_steps"] == 50 * steps
    assert cell["multi_reward"] == 1.0 and cell["single_reward"] is None  # no single record
    assert "| mlp-sharing / mlp, at 0.10M steps per walker | 50.0%" in t52.markdown(
        {"MLP": table})
    assert set(t52.sets()) == {"MLP"}  # no TreeNet or MLP-aggregation runs: no rows
    for run in ("h200-treenet-Walkers-fast-1.0M", "h200-treenet-Walkers-fast-2.0M"):
        (tmp_path / "runs" / run).mkdir()
    assert t52.sets()["TreeNet"] == ("treenet", "h200-treenet-Walkers-fast-2.0M", "treenet")
    assert "MLP-aggregation" not in t52.sets()
    write("h200-treenet-Walkers-fast-2.0M", multi)  # no single-walker TreeNet runs: no ratio
    tree = t52.build()["TreeNet"]["walkers"]["WalkerHopper"]
    assert tree["multi_train_return"] == pytest.approx(15.0) and tree["ratio"] is None
    assert "| treenet / treenet, at 0.10M steps per walker | - | - |" in t52.markdown(
        {"TreeNet": t52.build()["TreeNet"]})
    for w in t52.WALKERS:  # single-walker runs shorter than the multi-task run (30 of 50
        # iterations): both compared at the single runs' end
        write(f"h100-treenet-{w}-fast", [[{"env_steps": steps * (i + 1), "episode_return": 5.0}
                                         for i in range(30)]])
    tree = t52.build()["TreeNet"]
    cell = tree["walkers"]["WalkerWolf"]
    assert cell["ratio"] == pytest.approx(3.0) and cell["at_env_steps"] == 30 * steps
    assert "| treenet, one walker each (0.1M steps) |" in t52.markdown({"TreeNet": tree})
    t52.plot(tmp_path / "curves.png")  # the missing runs are left out of the picture
    assert (tmp_path / "curves.png").stat().st_size > 0


def test_table53_averages_each_walkers_record_beside_the_paper(tmp_path, monkeypatch):
    t53 = _script("table53")
    monkeypatch.setattr(t53, "RECORDS", tmp_path)
    for k, w in enumerate(t53.WALKERS):
        (tmp_path / f"nervenet-{w}.json").write_text(json.dumps(
            {"mass_mean": 0.5 + 0.1 * k, "strength_mean": 0.2, "base_reward": 100.0,
             "episodes": 50}))
    table = t53.build()
    assert table["NerveNet/mass"]["mean"] == pytest.approx(0.7)
    assert table["NerveNet/mass"]["episodes"] == [50]
    assert table["MLP/mass"]["mean"] is None  # no MLP records: no mean
    assert np.mean(list(table["NerveNet/mass"]["paper"].values())) == pytest.approx(0.857,
                                                                                    abs=1e-3)
    assert not any("randomised" in key for key in table)  # no records of randomised agents
    (tmp_path / "mlp-randomized-WalkerHopper.json").write_text(json.dumps(
        {"mass_mean": 0.9, "strength_mean": 0.4, "base_reward": 80.0, "episodes": 50}))
    table = t53.build()
    row = table["MLP, randomised/strength"]
    assert row["walkers"] == {"WalkerHopper": 0.4} and row["mean"] is None and row["paper"] is None
    assert "NerveNet, randomised/mass" not in table
    text = t53.markdown(table)
    assert "| MLP, randomised/strength | - | 40.0% |" in text
    assert "MLP, randomised/strength, the paper" not in text


def test_robustness_names_a_record_by_its_set_and_randomised_agents_as_their_own_set():
    rob = _script("robustness")
    name = rob.record_name
    assert name(Path("checkpoints/mlp/WalkerHopper"), "WalkerHopper", "") == "mlp-WalkerHopper.json"
    assert name(Path("c/nervenet/CentipedeSix"), "CentipedeSix", "", "limb") == \
        "nervenet-CentipedeSix-limb.json"
    spec = "mass=0.75:1.25"
    for folder in ("/tmp/runs/mlp/WalkerWolf", "checkpoints/mlp-randomized/WalkerWolf"):
        assert name(Path(folder), "WalkerWolf", spec) == "mlp-randomized-WalkerWolf.json"


def test_robustness_refuses_a_list_it_cannot_finish_before_sweeping(tmp_path):
    """A folder of several bodies (without --env) or without seed checkpoints stops the run
    before the first sweep, not after the folders listed before it."""
    rob = _script("robustness")
    single, multi = (ROOT / "checkpoints/nervenet" / n for n in ("WalkerHopper", "Walkers"))
    assert rob.check_folders([single], None) is None
    assert "drives 5 bodies" in rob.check_folders([single, multi], None)
    assert rob.check_folders([single, multi], "WalkerHopper") is None
    assert "holds no seed" in rob.check_folders([single, tmp_path], None)


def test_figure51_train_resumes_a_killed_pair_and_leaves_a_finished_one(tmp_path, monkeypatch):
    """``figure51.py train`` on a folder that holds a pair's checkpoints goes on from them to
    the steps asked for, with the checkpoint's own config; a pair already there is not
    trained again; a new pair trains by the recipe."""
    from types import SimpleNamespace

    from nervenet_jax import checkpoint, driver
    from nervenet_jax.config import TrainConfig

    fig = _script("figure51")
    calls = []
    monkeypatch.setattr(driver, "use_compile_cache", lambda path: path)
    monkeypatch.setattr(driver, "run_training", lambda config, folder, **kw: calls.append(
        (config, kw)) or {"seeds": {}})
    old = TrainConfig.from_flat(env="Reacher", model="mlp", total_steps=10_000, seeds=(0, 1),
                                **fig.RECIPE)
    done = {}
    monkeypatch.setattr(checkpoint, "seed_files", lambda folder: dict.fromkeys(done, "f"))
    monkeypatch.setattr(driver, "load_resume", lambda folder, seeds: {
        s: SimpleNamespace(meta={"env_steps": done[s]}, config=old) for s in seeds})

    fig.train("Reacher", "mlp", 10_000, [0, 1], tmp_path)  # nothing there: a fresh run
    config, kw = calls.pop()
    assert config.run.total_steps == 10_000 and kw["resume"] is None
    assert config.run.num_envs == 32 and config.ppo.update_epochs == 10
    fig.train("Reacher", "mlp", 10_000, [0, 1], tmp_path / "gpu", recipe="gpu")
    config, _ = calls.pop()  # the longer budget's wide batch, the same physics
    assert (config.run.num_envs, config.run.unroll_length) == (2048, 16)
    assert (config.ppo.num_minibatches, config.ppo.update_epochs) == (8, 4)
    assert config.env.profile == "faithful"
    done.update({0: 4096, 1: 6144})  # killed part way: on from the seed furthest behind
    fig.train("Reacher", "mlp", 10_000, [0, 1], tmp_path)
    config, kw = calls.pop()
    assert config.run.total_steps == 10_000 - 4096 and sorted(kw["resume"]) == [0, 1]
    assert kw["target_steps"] == 10_000
    done.update({0: 10_240, 1: 10_240})  # finished
    fig.train("Reacher", "mlp", 10_000, [0, 1], tmp_path)
    assert calls == []


def test_figure51_gpu_recipe_has_its_own_steps_runs_and_records(monkeypatch):
    """``train --recipe gpu`` defaults to 20M steps per seed, ``runs/figure51-gpu`` and the
    ``gpu/`` records; the paper's recipe keeps 1M, ``runs/figure51`` and the records folder."""
    fig = _script("figure51")
    seen = []
    monkeypatch.setattr(fig, "train", lambda task, model, steps, seeds, runs, recipe:
                        seen.append((steps, runs, recipe)) or runs)
    monkeypatch.setattr(fig, "record_of", lambda folder: {"folder": folder})
    monkeypatch.setattr(fig, "write", lambda rec, out: seen.append(out) or out)
    for argv in (["--recipe", "gpu"], [], ["--recipe", "gpu", "--steps", "3e6"]):
        monkeypatch.setattr(sys, "argv", ["figure51.py", "train", "--tasks", "Hopper",
                                          "--models", "mlp", *argv])
        fig.main()
    assert seen == [(20_000_000, Path("runs/figure51-gpu"), "gpu"), fig.RECORDS / "gpu",
                    (1_000_000, Path("runs/figure51"), "paper"), fig.RECORDS,
                    (3_000_000, Path("runs/figure51-gpu"), "gpu"), fig.RECORDS / "gpu"]


def test_figure51_curve_carries_each_seeds_return_over_updates_with_no_episode():
    """Swimmer's episodes all end together every 1,000 steps: most updates have no return for
    any seed. Each seed's last return carries over them (as ``nervenet-jax plot`` does), so the
    plot draws a line; before any seed's first episode there is nothing to draw."""
    fig = _script("figure51")
    curves = {"0": [[100, None], [200, 10.0], [300, None], [400, 30.0]],
              "1": [[100, None], [200, 20.0], [300, None], [400, None]]}
    x, mean, std = fig.mean_curve(curves)
    np.testing.assert_array_equal(x, [100, 200, 300, 400])
    assert np.isnan(mean[0])
    np.testing.assert_allclose(mean[1:], [15.0, 15.0, 25.0])
    np.testing.assert_allclose(std[1:], [5.0, 5.0, 5.0])


def test_figure51_names_nervenets_value_variants_by_their_value_head(tmp_path, monkeypatch):
    """Figure 5.11's NerveNet-1 (one GNN for policy and value) and NerveNet-2 (a second GNN
    for the value) train as NerveNet with that value head, and a run's record names them back;
    the default NerveNet (an MLP value) stays ``nervenet``."""
    from nervenet_jax import driver

    fig = _script("figure51")
    calls = []
    monkeypatch.setattr(driver, "use_compile_cache", lambda path: path)
    monkeypatch.setattr(driver, "run_training", lambda config, folder, **kw: calls.append(
        config) or {"seeds": {}})
    for name, value in (("nervenet-1", "shared"), ("nervenet-2", "gnn"), ("nervenet", "mlp")):
        fig.train("Reacher", name, 4096, [0], tmp_path)
        net = calls.pop().network
        assert (net.model, net.value) == ("nervenet", value)
        assert fig.name_of({"model": "nervenet", "value": value}) == name
    assert fig.name_of({"model": "mlp", "value": "mlp"}) == "mlp"
    with pytest.raises(ValueError, match="unknown model"):
        fig.settings_of("nervenet-3")


def test_appendix_a3_cells_change_only_the_propagation_steps_and_node_size(tmp_path,
                                                                           monkeypatch):
    """Each grid cell is the shipped CentipedeSix recipe with T and H (the kind embedding H/2)
    changed; a cell killed part way goes on from its checkpoints to the steps asked for; a
    cell whose run finished is not trained again."""
    from nervenet_jax import TrainConfig, driver

    a3 = _script("appendix_a3")
    ttw = _script("time_to_walk")
    base = TrainConfig.from_flat(**ttw.RECIPES["centipede-six"])
    calls = []
    monkeypatch.setattr(driver, "use_compile_cache", lambda path: path)
    monkeypatch.setattr(driver, "run_training", lambda config, folder, **kw: calls.append(
        (config, folder, kw)) or {"seeds": {}})
    a3.train(5, 32, 100_000, tmp_path)
    config, folder, kw = calls.pop()
    assert folder == tmp_path / "t5-h32"
    assert (config.network.prop_steps, config.network.hidden, config.network.kind_embed) == (
        5, 32, 16)
    assert config.run.total_steps == 100_000
    same = config.replace(prop_steps=2, hidden=64, kind_embed=32,
                          total_steps=base.run.total_steps,
                          checkpoint_every=base.run.checkpoint_every)
    assert same == base
    assert kw["resume"] is None
    monkeypatch.setattr(driver, "resume_point", lambda folder, seeds: (
        dict.fromkeys(seeds, "ck"), 40_960))
    a3.train(5, 32, 100_000, tmp_path)
    config, folder, kw = calls.pop()
    assert config.run.total_steps == 100_000 - 40_960 and kw["target_steps"] == 100_000
    assert sorted(kw["resume"]) == [0, 1, 2]
    monkeypatch.setattr(driver, "resume_point", lambda folder, seeds: (
        dict.fromkeys(seeds, "ck"), 100_352))  # at the planned steps: nothing left to train
    a3.train(5, 32, 100_000, tmp_path)
    assert calls == []
    folder.mkdir()
    (folder / "summary.json").write_text("{}")
    a3.train(5, 32, 100_000, tmp_path)
    assert calls == []


def test_appendix_a3_table_lays_the_records_out_by_steps_and_size():
    """Rows are propagation steps, columns node sizes; a missing cell is '-', a cell scored
    over fewer episodes than the rest says how many."""
    a3 = _script("appendix_a3")

    def rec(t, h, six, eight, twenty, episodes=100):
        return {"prop_steps": t, "hidden": h, "episodes": episodes,
                "reward_mean": {"CentipedeSix": six, "CentipedeEight": eight,
                                "CentipedeTwenty": twenty}}

    recs = [rec(1, 32, 1000.0, 500.0, 100.0), rec(2, 64, 2000.0, 1500.0, 300.0, 50),
            rec(1, 64, 1200.0, 700.0, 200.0)]
    ts, hs, vals = a3.grid(recs, "CentipedeEight")
    assert (ts, hs) == ([1, 2], [32, 64])
    np.testing.assert_array_equal(vals, [[500.0, 700.0], [np.nan, 1500.0]])
    lines = a3.table(recs).splitlines()
    assert lines[2] == "| 1 | 1,000 / 500 / 100 | 1,200 / 700 / 200 |"
    assert lines[3] == "| 2 | - | 2,000 / 1,500 / 300 (50 episodes) |"


def test_multitask_beside_puts_each_body_next_to_the_single_body_agents():
    """A multi-body record's means sit beside the single-body agents' zero-shot cells of the
    same target (their seeds' mean, 100-episode cells only); '-' where none was measured, the
    best of a row in bold."""
    mt = _script("multitask")
    rec = {"trained_on": ["CentipedeFour", "CentipedeSix"], "seeds": {"0": {}, "1": {}},
           "mean": {"CentipedeSix": 3000.0, "CentipedeTen": 500.0}}
    cells = {"NerveNet|CentipedeSix|CentipedeSix|seed0|100": {"reward_mean": 2000.0},
             "NerveNet|CentipedeSix|CentipedeSix|seed3|100": {"reward_mean": 3000.0},
             "NerveNet|CentipedeSix|CentipedeTen|seed0|100": {"reward_mean": 900.0},
             "NerveNet|CentipedeSix|CentipedeTen|seed0|20": {"reward_mean": 1.0},
             "MLP-Bind|CentipedeSix|CentipedeTen|seed0|100": {"reward_mean": 600.0}}
    lines = mt.beside(rec, cells, "CentipedeSix").splitlines()
    assert lines[0].startswith("| body | Four+Six (2 seeds) | NerveNet CentipedeSix alone")
    assert lines[2] == "| CentipedeSix (trained on) | **3,000.0** | 2,500.0 | - |"
    assert lines[3] == "| CentipedeTen (zero-shot) | 500.0 | **900.0** | 600.0 |"


def test_figure51_plot_writes_its_table_into_its_marked_block_only(tmp_path, monkeypatch):
    """``figure51.py plot`` draws the records and puts the table between the figure's own
    markers of the docs file (through ``zero_shot.write_block``), leaving the rest as it was."""
    fig = _script("figure51")
    records = tmp_path / "records"
    records.mkdir()
    curves = {"0": [[2048, 10.0], [4096, 20.0]], "1": [[2048, 12.0], [4096, 22.0]]}
    (records / "nervenet-1-Reacher.json").write_text(json.dumps(
        {"task": "Reacher", "model": "nervenet-1", "curves": curves, "env_steps_per_seed": 4096,
         "final_return_mean": 21.0, "final_return_std": 1.0, "eval_return_mean": 19.5}))
    doc = tmp_path / "results.md"
    doc.write_text("intro\n<!-- figure:5.11 -->\nold\n<!-- /figure:5.11 -->\n"
                   "<!-- figure:5.1 -->\nkeep\n<!-- /figure:5.1 -->\noutro\n")
    monkeypatch.setattr(sys, "argv", ["figure51.py", "plot", "--figure", "5.11", "--records",
                                      str(records), "--out", str(tmp_path / "f.png"),
                                      "--docs", str(doc)])
    fig.main()
    text = doc.read_text()
    assert text.startswith("intro\n<!-- figure:5.11 -->\n| task |") and "old" not in text
    assert "| Reacher | 0.0041M | - | 21.0 +- 1.0 / 19.5 | - |" in text
    assert text.endswith("<!-- /figure:5.11 -->\n<!-- figure:5.1 -->\nkeep\n"
                         "<!-- /figure:5.1 -->\noutro\n")
    assert (tmp_path / "f.png").stat().st_size > 0
    gpu = tmp_path / "gpu"  # the longer budget: its own block, appended where there is none
    gpu.mkdir()
    (gpu / "mlp-Hopper.json").write_text(json.dumps(
        {"task": "Hopper", "model": "mlp", "curves": curves, "env_steps_per_seed": 2e7,
         "final_return_mean": 3000.0, "final_return_std": 10.0, "eval_return_mean": 3100.0}))
    monkeypatch.setattr(sys, "argv", ["figure51.py", "plot", "--figure", "5.1-gpu", "--records",
                                      str(gpu), "--out", str(tmp_path / "g.png"),
                                      "--docs", str(doc)])
    fig.main()
    after = doc.read_text()
    assert after.startswith(text.rstrip()) and "keep" in after
    assert "<!-- figure:5.1-gpu -->\n| task | steps per seed | mlp (train / eval)" in after
    assert "| Hopper | 20M | 3000.0 +- 10.0 / 3100.0 | - | - |" in after


@pytest.mark.parametrize("script", sorted((ROOT / "experiments" / "device").glob("*.sh")),
                         ids=lambda p: p.name)
def test_device_scripts_parse(script):
    """Each device script is valid bash (a syntax error would only show on a lent machine)."""
    done = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
