"""Issue 18: a sweep table per multirun launch, labels that say what ran, failures that show, exit codes.

The table builder is tested on a synthetic DataFrame in ``mlflow.search_runs`` layout (fast); the end-to-end
tests (marked slow) run real smoke multiruns through the CLI.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rawslam_exp.app import contract_params, is_crash, recorded_method
from rawslam_exp.compose import compose
from rawslam_exp.report import sweep as S

ROOT = Path(__file__).resolve().parents[1]


def _run(config_hash, seed, overrides, status="ok", ate=None, psnr=None, sweep_id="sw1", start=0, method="m"):
    rec = {"run_id": f"{config_hash}-{seed}-{start}", "status": "FINISHED" if status == "ok" else "FAILED",
           "start_time": start, "params.config_hash": config_hash, "params.seed": str(seed),
           "params.method": method, "tags.rawslam.role": "seed", "tags.rawslam.status": status,
           "tags.rawslam.sweep_id": sweep_id, "tags.rawslam.overrides": json.dumps(overrides)}
    if ate is not None:
        rec["metrics.ate_rmse_cm"] = ate
    if psnr is not None:
        rec["metrics.psnr"] = psnr
    return rec


def synthetic_sweep() -> pd.DataFrame:
    rows = []
    ates = {("l1", "linear"): [1.0, 1.2, 1.4], ("l1", "log"): [0.8, 0.9, 1.0],
            ("reinhard", "linear"): [2.0, 2.2, 2.4], ("reinhard", "log"): [0.5, 0.7, 0.9]}
    for k, ((loss, param), vals) in enumerate(ates.items()):
        ov = [f"loss={loss}", f"param={param}", "debug=smoke"]
        for seed, ate in enumerate(vals):
            failed = (loss, param) == ("reinhard", "log") and seed == 2
            rows.append(_run(f"h{k}", seed, ov, status="failed" if failed else "ok", ate=ate, psnr=20.0 + 5.0 * (k == 2) + seed,
                             start=10 * k + seed, method=f"ours_hdr+loss={loss}+param={param}"))
    rows.append(_run("h0", 0, ["loss=l1", "param=linear", "debug=smoke"], ate=99.0, sweep_id="other", start=1))
    superseded = _run("h1", 0, ["loss=l1", "param=log", "debug=smoke"], ate=50.0, start=0)
    superseded["tags.rawslam.superseded_by"] = "newer"
    rows.append(superseded)
    return pd.DataFrame(rows)


def test_sweep_table_rows_columns_spread_and_best():
    table = S.build_sweep(synthetic_sweep(), "sw1")
    f = table.frame
    assert table.keys == ["loss", "param"]  # debug=smoke is the same in every job: not a column
    assert list(f.columns[:5]) == ["loss", "param", "method", "n_ok", "n_failed"]
    assert {"ate_rmse_cm", "ate_rmse_cm_std", "psnr", "psnr_std"} <= set(f.columns)
    assert list(zip(f["loss"], f["param"])) == [("l1", "linear"), ("l1", "log"), ("reinhard", "linear"),
                                                ("reinhard", "log")]
    r = f.set_index(["loss", "param"])
    assert r.loc[("l1", "linear"), "ate_rmse_cm"] == pytest.approx(1.2)  # the other sweep's 99 is not in it
    assert r.loc[("l1", "log"), "ate_rmse_cm"] == pytest.approx(0.9)  # the older record of seed 0 is not in it
    assert r.loc[("l1", "linear"), "ate_rmse_cm_std"] == pytest.approx(np.std([1.0, 1.2, 1.4], ddof=1))
    assert (r.loc[("reinhard", "log"), "n_ok"], r.loc[("reinhard", "log"), "n_failed"]) == (2, 1)
    assert r.loc[("reinhard", "log"), "ate_rmse_cm"] == pytest.approx(0.6)  # surviving seeds only
    assert r.loc[("reinhard", "log"), "best"] == "ate_rmse_cm"  # lower ATE is better
    assert r.loc[("reinhard", "linear"), "best"] == "psnr"  # higher PSNR is better
    md = S.to_markdown(table)
    assert "| loss" in md and "**0.60 ± 0.14**" in md
    tex = S.to_latex(table)
    assert "\\textbf{0.60 $\\pm$ 0.14}" in tex and "\\begin{tabular}" in tex


def test_a_varied_method_is_shown_once():
    runs = pd.DataFrame([_run("a", 0, ["method=baseline_ldr", "scene=x"], ate=1.0, method="baseline_ldr"),
                         _run("b", 0, ["method=ours_hdr", "scene=x"], ate=2.0, method="ours_hdr+loss=l1")])
    table = S.build_sweep(runs, "sw1")
    assert table.keys == [] and list(table.frame["method"]) == ["baseline_ldr", "ours_hdr+loss=l1"]
    assert S.to_markdown(table).count("| method") == 1


def test_sweep_table_files_and_a_single_seed_without_spread(tmp_path):
    runs = pd.DataFrame([_run("a", 0, ["loss=l1"], ate=1.0, psnr=20.0), _run("b", 0, ["loss=reinhard"], ate=2.0)])
    table = S.build_sweep(runs, "sw1")
    assert np.isnan(table.frame.at[0, "ate_rmse_cm_std"])  # one seed: no spread, not a fake 0
    assert "± " not in S.to_markdown(table).split("\n", 2)[2]
    written = S.write_sweep(table, tmp_path)
    assert sorted(p.name for p in written) == ["sweep.csv", "sweep.md", "sweep.png", "sweep.tex"]
    back = pd.read_csv(tmp_path / "sweep.csv")
    assert list(back["loss"]) == ["l1", "reinhard"] and list(back["ate_rmse_cm"]) == [1.0, 2.0]
    assert S.write_sweep(S.build_sweep(runs, "nothing-here"), tmp_path / "empty") == []
    assert not (tmp_path / "empty").exists()


def test_a_resumed_launch_shows_the_seeds_it_resumed_over():
    """Launch sw2 reruns nothing of l1/linear (all 3 seeds recorded by sw1, tagged rawslam.reused_in) and runs
    one new seed of l1/log beside two reused ones: its table has both configurations, with n_reused."""
    runs = synthetic_sweep()
    reused = runs["tags.rawslam.sweep_id"].eq("sw1") & runs["params.config_hash"].isin(["h0", "h1"])
    runs.loc[reused, "tags.rawslam.reused_in"] = "sw0,sw2"
    runs.loc[reused & runs["params.config_hash"].eq("h1") & runs["params.seed"].eq("2"), "tags.rawslam.reused_in"] = ""
    runs = pd.concat([runs, pd.DataFrame([_run("h1", 2, ["loss=l1", "param=log", "debug=smoke"], ate=3.0,
                                               sweep_id="sw2", start=100)])], ignore_index=True)
    table = S.build_sweep(runs, "sw2")
    r = table.frame.set_index("method")
    assert len(r) == 2 and list(r["n_ok"]) == [3, 3] and list(r["n_reused"]) == [3, 2]
    assert r.at["ours_hdr+loss=l1+param=linear", "ate_rmse_cm"] == pytest.approx(1.2)  # sw1's, not "other"'s 99
    assert r.at["ours_hdr+loss=l1+param=log", "ate_rmse_cm"] == pytest.approx((0.8 + 0.9 + 3.0) / 3)
    assert "n_reused" in S.to_markdown(table) and "resumed over" in S.to_markdown(table)
    assert "n_reused" not in S.to_markdown(S.build_sweep(synthetic_sweep(), "sw1"))  # nothing reused: no column
    assert S.build_sweep(runs, "sw0").frame["n_reused"].tolist() == [3, 2]


def test_latest_sweep_id_and_fallback_keys():
    runs = synthetic_sweep()
    assert S.latest_sweep_id(runs) == "sw1"  # the newest seed run with an id
    plain = pd.DataFrame([{**_run("a", 0, []), "params.loss": "l1", "params.param": "log"},
                          {**_run("b", 0, []), "params.loss": "reinhard", "params.param": "log"}])
    plain["tags.rawslam.overrides"] = None  # records without overrides: the differing contract params
    assert S.build_sweep(plain, "sw1").keys == ["loss"]


# --- labels ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("overrides, label", [
    (["method=ours_hdr"], "ours_hdr"),
    (["method=ours_hdr", "loss=reinhard"], "ours_hdr"),  # what the preset sets anyway
    (["method=ours_hdr", "loss=l1", "param=log"], "ours_hdr+loss=l1"),
    (["method=ours_hdr", "loss=l1", "param=linear"], "ours_hdr+loss=l1+param=linear"),
    (["method=ours_hdr", "ssim_term=false"], "ours_hdr+ssim_term=false"),
    (["method=ours_hdr", "bitdepth=8"], "ours_hdr+bitdepth=8"),
    (["method=baseline_ldr", "loss=reinhard", "param=log"], "baseline_ldr+loss=reinhard+param=log"),
])
def test_recorded_method_is_the_preset_plus_the_changed_switches(overrides, label):
    assert recorded_method(compose(overrides)) == label


class _Scene:
    dataset, name, width, height, frames = "synthetic", "standard", 80, 45, [0] * 12


def test_contract_params_short_top_level_and_the_rest_under_cfg():
    cfg = compose(["method=ours_hdr", "loss=l1", "debug=smoke"])
    params = contract_params(cfg, config_hash="abc", scene=_Scene())
    short = [k for k in params if "." not in k]
    assert short == ["backbone", "dataset", "scene", "bitdepth", "loss", "param", "weighting", "ssim_term",
                     "method", "config_hash"]
    assert params["method"] == "ours_hdr+loss=l1" and params["loss"] == "l1"
    assert params["cfg.backbone.tracking.use_gt_poses"] == "false" and params["cfg.scene.synth"] == "defaults"
    assert params["cfg.engine.width"] == "80" and params["stream.n_frames"] == "12"
    assert all(k.startswith(("cfg.", "stream.")) for k in params if "." in k)
    assert not any(k.startswith(("cfg.mlflow", "cfg.seeds", "cfg.resume")) for k in params)


@pytest.mark.parametrize("table, sweep", [pytest.param("stressors", "stressors", marks=pytest.mark.slow),  # 36 composes
                                          ("gt_mapping", "gt_mapping")])
def test_specs_on_nested_params_still_fill_from_recorded_params(table, sweep):
    """The specs that match on cfg.* params find the runs their sweep records (contract_params itself)."""
    import itertools

    from rawslam_exp.report.load import match_runs
    from rawslam_exp.report.spec import load_spec

    hydra = compose([f"+sweep={sweep}"], return_hydra_config=True).hydra.sweeper.params
    axes = {k: [v.strip() for v in _split(str(vals))] for k, vals in hydra.items() if k != "scene"}
    runs = []
    for combo in itertools.product(*axes.values()):
        cfg = compose([f"+sweep={sweep}"] + [f"{k}={v}" for k, v in zip(axes, combo)])
        scene = type("Scene", (), {"dataset": "synthetic", "name": cfg.scene.name, "width": 80, "height": 45,
                                   "frames": [0]})()
        runs.append(contract_params(cfg, config_hash="x", scene=scene))
    runs = pd.DataFrame(runs)
    spec = load_spec(table)
    for row in spec.rows:
        for block in spec.blocks:
            match = {**row.match, **block.match, **row.block_match.get(block.name, {})}
            assert len(match_runs(runs, match)) >= 1, (table, row.key, block.name, match)


def _split(values: str) -> list[str]:
    """Hydra sweep values ``a,b`` or ``{x:1},{y:2}`` → items (commas inside braces kept)."""
    out, depth, cur = [], 0, ""
    for ch in values:
        depth += ch == "{"
        depth -= ch == "}"
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    return out + [cur]


def test_is_crash_tells_crashes_from_results():
    assert is_crash({"status": "failed", "reason": "crashed: RuntimeError: boom"})
    assert is_crash({"status": "failed", "reason": "killed by signal 9 (SIGKILL)"})
    assert not is_crash({"status": "failed", "reason": "ATE 12 cm above the 5 cm threshold"})  # the rule
    assert not is_crash({"status": "ok", "reason": None})
    assert not is_crash({"status": "skipped", "reason": "failed earlier"})


# --- end to end (slow): real smoke multiruns through the CLI -------------------------------------------------

def _cli(args, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_WAIT_POLICY": "PASSIVE"}
    return subprocess.run([sys.executable, "-m", "rawslam_exp", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)


SMOKE = ["debug=smoke", "backbone=static", "seeds=[0,1]", "mlflow.uri=sqlite:///mlflow.db", "mlflow.retries=1",
         "hydra.sweep.dir=multirun/s", "hydra.run.dir=outputs/r"]


@pytest.mark.slow
def test_smoke_multirun_writes_the_sweep_table_and_report_sweep_rebuilds_it(tmp_path):
    res = _cli(["-m", "loss=l1,reinhard", "param=linear,log", *SMOKE], tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    sweep_dir = tmp_path / "multirun" / "s"
    table = pd.read_csv(sweep_dir / "sweep.csv")
    assert len(table) == 4 and list(table.columns[:2]) == ["loss", "param"]
    assert set(zip(table["loss"], table["param"])) == {("l1", "linear"), ("l1", "log"), ("reinhard", "linear"),
                                                       ("reinhard", "log")}
    assert (table["n_ok"] == 2).all() and table["ate_rmse_cm"].notna().all()
    assert table["ate_rmse_cm_std"].notna().all()
    base = "ours_hdr+backbone=static"  # the preset with its backbone switched (the smoke test's fast backbone)
    assert set(table["method"]) == {f"{base}+loss=l1+param=linear", f"{base}+loss=l1", f"{base}+param=linear", base}
    assert (sweep_dir / "sweep.png").is_file() and "| loss" in (sweep_dir / "sweep.md").read_text()
    assert "| loss" in res.stderr  # printed at the end
    logs = list(sweep_dir.glob("*/__main__.log"))
    assert len(logs) == 4 and all("seed 0: ok" in p.read_text() for p in logs)  # the job log is not empty
    assert res.stderr.count("├── loss") == 1  # the config tree once per launch
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    rebuilt = subprocess.run([sys.executable, "-m", "rawslam_exp.report", "sweep", "--latest", "--experiment",
                              "rawslam-debug", "--out", str(tmp_path / "again")], cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=300)
    assert rebuilt.returncode == 0, rebuilt.stderr
    assert (tmp_path / "again" / "sweep.csv").read_text() == (sweep_dir / "sweep.csv").read_text()


@pytest.mark.slow
def test_a_resumed_multirun_writes_the_table_of_everything_it_covers(tmp_path):
    """The same multirun twice: the second runs nothing (resume) and still answers with every configuration,
    the seeds marked as resumed over, and `report sweep` rebuilds that table from the store."""
    args = ["-m", "loss=l1,reinhard", *SMOKE]
    assert _cli(args, tmp_path).returncode == 0
    first = pd.read_csv(tmp_path / "multirun" / "s" / "sweep.csv")
    again = _cli([*args[:-2], "hydra.sweep.dir=multirun/again", "hydra.run.dir=outputs/r"], tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stderr.count("skipped, already recorded") == 4
    second = pd.read_csv(tmp_path / "multirun" / "again" / "sweep.csv")
    assert list(second["n_reused"]) == [2, 2] and list(first["n_reused"]) == [0, 0]
    pd.testing.assert_frame_equal(first.drop(columns="n_reused"), second.drop(columns="n_reused"))
    sweep_id = (tmp_path / "multirun" / "again" / "sweep_id.txt").read_text().strip()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    rebuilt = subprocess.run([sys.executable, "-m", "rawslam_exp.report", "sweep", "--sweep-id", sweep_id,
                              "--experiment", "rawslam-debug", "--out", str(tmp_path / "rebuilt")], cwd=tmp_path,
                             env=env, capture_output=True, text=True, timeout=300)
    assert rebuilt.returncode == 0, rebuilt.stderr
    assert (tmp_path / "rebuilt" / "sweep.csv").read_text() == (tmp_path / "multirun" / "again" / "sweep.csv").read_text()


@pytest.mark.slow
def test_crashed_seeds_fail_the_run_and_resume_keeps_the_failed_record(tmp_path):
    import mlflow

    res = _cli(["fault=backbone_exception", *SMOKE], tmp_path)
    assert res.returncode == 1, res.stderr[-3000:]
    assert "every seed crashed" in res.stderr
    client = mlflow.MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    exp = client.get_experiment_by_name("rawslam-debug")
    seeds = client.search_runs([exp.experiment_id], "tags.`rawslam.role` = 'seed'")
    assert len(seeds) == 2 and {r.info.status for r in seeds} == {"FAILED"}
    assert all("injected fault" in r.data.tags["mlflow.note.content"] for r in seeds)
    assert sorted(r.info.run_name for r in seeds) == [f"ours_hdr+backbone=static · standard · seed {s}" for s in (0, 1)]
    parent = client.get_run(seeds[0].data.tags["mlflow.parentRunId"])
    assert parent.info.status == "FAILED" and parent.info.run_name == "ours_hdr+backbone=static · standard"
    # resume: the complete failed records are done (fault is not part of the configuration)
    again = _cli([*SMOKE], tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stderr.count("failed earlier") >= 2
    assert len(client.search_runs([exp.experiment_id], "tags.`rawslam.role` = 'seed'")) == 2


@pytest.mark.slow
def test_multirun_finishes_every_job_then_exits_non_zero_listing_the_crashes(tmp_path):
    # resume=false: fault is not part of config_hash, so the second job would find the first job's record
    res = _cli(["-m", "fault=none,backbone_exception", *SMOKE[:-2], "seeds=[0]", "resume=false",
                "hydra.sweep.dir=multirun/f"], tmp_path)
    assert res.returncode == 1, res.stderr[-3000:]
    assert "1 seed(s) crashed" in res.stderr and "injected fault" in res.stderr
    summaries = sorted((tmp_path / "multirun" / "f").glob("*/job_summary.json"))
    assert len(summaries) == 2  # both jobs ran
    table = pd.read_csv(tmp_path / "multirun" / "f" / "sweep.csv")  # one row per job, the crash counted
    assert list(table["fault"]) == ["backbone_exception", "none"] and list(table["n_failed"]) == [1, 0]
