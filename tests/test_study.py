"""Issue 9 reports: the stressor table and plot, the synthetic ablation and GT-pose tables, and the
synthetic_study folder (run-paired intervals, Kendall tau, basin curves), from seed runs built in memory and,
end to end, from a smoke stressor sweep plus a smoke basin diagnostic."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from rawslam_exp.report import build_table, write_table
from rawslam_exp.report.aggregate import default_runs
from rawslam_exp.report.spec import load_spec
from rawslam_exp.report.study import (compare, findings, plot_comparisons, run_pairs, runs_summary,
                                     runs_summary_markdown, study_comparisons)

SWITCHES = {  # (bitdepth, loss, param, weighting, ssim_term)
    "baseline_ldr": ("8", "l1", "linear", "none", "true"),
    "ours_ldr": ("8", "reinhard", "log", "scharr", "true"),
    "vanilla_hdr": ("16", "l1", "linear", "none", "false"),
    "hdr_module": ("16", "l1", "log", "none", "false"),
    "mlp_hdr": ("16", "l1", "mlp", "none", "false"),
    "ours_hdr": ("16", "reinhard", "log", "scharr", "true"),
    "ablation_hdr_reinhard_log": ("16", "reinhard", "log", "none", "false"),
    "ablation_hdr_weight_reinhard_log": ("16", "reinhard", "log", "scharr", "false"),
}


def run(method, scene, seed, ate, *, synth="defaults", gt="false", psnr_mu=None, status="ok"):
    bits, loss, param, weighting, ssim = SWITCHES[method]
    rec = {"run_id": f"{method}-{scene}-{seed}-{synth}-{gt}", "status": status, "dataset": "synthetic",
           "scene": scene, "seed": str(seed), "backbone": "monogs", "bitdepth": bits, "loss": loss, "param": param,
           "weighting": weighting, "ssim_term": ssim, "method": method, "scene.synth": synth,
           "backbone.tracking.use_gt_poses": gt, "ate_rmse_cm": ate, "psnr": 20.0, "ssim": 0.8}
    if bits == "16":
        rec["psnr_mu"] = psnr_mu if psnr_mu is not None else 25.0
    return rec


HARD = ["sunlit_window", "dark_candles", "high_contrast"]


def test_paired_interval_excludes_zero_only_for_a_consistent_gain():
    # ours_hdr is 1 cm better than vanilla_hdr in every (preset, seed), up to a little seed noise
    rng = np.random.default_rng(0)
    recs = []
    for s in HARD:
        for seed in range(3):
            base = 6.0 + rng.normal(0, 0.5)
            recs += [run("vanilla_hdr", s, seed, base), run("ours_hdr", s, seed, base - 1.0 + rng.normal(0, 0.1)),
                     run("hdr_module", s, seed, base + rng.normal(0, 0.3))]
    res = build_table("synthetic_ablation", pd.DataFrame(recs))
    better = compare(res, "r8_full", "r1_base", "ate_rmse_cm", HARD, block="HDR")
    assert better.n_pairs == 9 and better.diff == pytest.approx(-1.0, abs=0.1)
    assert better.ci_high < 0 and better.verdict == "better"
    noisy = compare(res, "r2_log", "r1_base", "ate_rmse_cm", HARD, block="HDR")
    assert noisy.ci_low < 0 < noisy.ci_high and noisy.verdict == "interval includes 0"


def test_run_pairs_use_only_cells_both_rows_completed():
    recs = [run("vanilla_hdr", "standard", 0, 1.0), run("vanilla_hdr", "standard", 1, 2.0),
            run("ours_hdr", "standard", 0, 0.5), run("ours_hdr", "standard", 1, 9.0, status="failed")]
    res = build_table("synthetic_ablation", pd.DataFrame(recs))
    e = next(x for x in res.entries if x.row.key == "r8_full")
    ref = next(x for x in res.entries if x.row.key == "r1_base" and x.block.name == "HDR")
    assert run_pairs(e, ref, "ate_rmse_cm").tolist() == [-0.5]


def test_stressor_variants_and_gt_pose_runs_stay_out_of_the_ordinary_tables():
    recs = [run("vanilla_hdr", "standard", 0, 1.0), run("vanilla_hdr", "standard", 0, 50.0, synth="adc_bits=16"),
            run("vanilla_hdr", "standard", 0, 0.0, gt="true")]
    df = pd.DataFrame(recs)
    assert default_runs(load_spec("synthetic_ablation"), df)["ate_rmse_cm"].tolist() == [1.0]
    assert len(default_runs(load_spec("stressors"), df)) == 2  # it matches on scene.synth
    assert len(default_runs(load_spec("gt_mapping"), df)) == 2  # it matches on use_gt_poses
    res = build_table("synthetic_ablation", df)
    assert next(e for e in res.entries if e.row.key == "r1_base").summary["ate_rmse_cm"] == 1.0


def test_gt_mapping_pairs_each_stream_with_its_own_reference(tmp_path):
    """The 8-bit rows' PSNR is measured against the LDR ground truth: with GT poses they are compared with the
    8-bit baseline (the group's reference), the 16-bit rows with vanilla HDR (the table's), and the MLP colours
    also with log colours."""
    recs = []
    for s in ("standard", "dark_candles"):
        for seed in range(3):
            for m, psnr in (("baseline_ldr", 22.0), ("ours_ldr", 23.5), ("vanilla_hdr", 18.0), ("hdr_module", 18.5),
                            ("mlp_hdr", 18.2)):
                recs.append({**run(m, s, seed, 0.0, gt="true"), "psnr": psnr + 0.01 * seed})
    res = build_table("gt_mapping", pd.DataFrame(recs))
    assert res.spec.reference_for(next(r for r in res.spec.rows if r.key == "ours_ldr")) == "baseline_ldr"
    comps = {(c.row, c.reference): c for c in study_comparisons({"gt_mapping": res})
             if c.metric == "psnr" and c.scenes == "all"}
    assert comps[("ours_ldr", "baseline_ldr")].diff == pytest.approx(1.5)
    assert comps[("hdr_module", "vanilla_hdr")].diff == pytest.approx(0.5)
    assert not any(ref == "vanilla_hdr" and row in ("baseline_ldr", "ours_ldr") for row, ref in comps)
    # and the MLP colours against the log parameterisation they are the alternative to (FACTOR_CONTRASTS)
    assert comps[("mlp_hdr", "hdr_module")].diff == pytest.approx(-0.3)
    assert comps[("mlp_hdr", "vanilla_hdr")].diff == pytest.approx(0.2)
    write_table(res, tmp_path)
    stats = pd.read_csv(tmp_path / "gt_mapping.stats.csv")
    ldr = stats[(stats.method == "ours_ldr") & (stats.metric == "psnr")]
    assert ldr["reference"].tolist() == ["baseline_ldr"] and ldr["diff_to_reference"].iloc[0] == pytest.approx(1.5)


def test_a_group_reference_must_be_a_row(tmp_path):
    import shutil

    from rawslam_exp.report.spec import REPORTS_DIR, SpecError

    for f in ("gt_mapping.yaml", "metrics.yaml"):
        shutil.copy(REPORTS_DIR / f, tmp_path / f)
    spec = tmp_path / "gt_mapping.yaml"
    spec.write_text(spec.read_text().replace("reference: baseline_ldr", "reference: nonesuch"))
    with pytest.raises(SpecError, match=r"groups\.LDR\.reference 'nonesuch'"):
        load_spec("gt_mapping", tmp_path)


def test_study_tables_read_their_own_sweeps_only():
    """The study's sweeps share one experiment at different lengths: a stressor sweep's all-on run (150 frames,
    scene.synth = defaults) of the same (preset, seed), recorded later, must not replace the ablation's 300-frame
    run, and the stressor table's all-on row must not take the ablation's."""
    t0 = pd.Timestamp("2026-12-24 10:00", tz="UTC")
    ablation = {**run("baseline_ldr", "high_contrast", 0, 4.7), "sweep": "synthetic_ablation", "start_time": t0}
    stressor = {**run("baseline_ldr", "high_contrast", 0, 2.7), "sweep": "stressors", "cfg.scene.max_frames": "150",
                "start_time": t0 + pd.Timedelta(hours=3), "run_id": "stressor-run"}
    df = pd.DataFrame([ablation, stressor])
    abl = build_table("synthetic_ablation", df)
    base = next(e for e in abl.entries if e.row.key == "r1_base" and e.block.name == "LDR")
    assert base.runs["ate_rmse_cm"].tolist() == [4.7]
    st = build_table("stressors", df)
    defaults = next(e for e in st.entries if e.row.key == "defaults" and e.block.name == "MonoGS LDR")
    assert defaults.runs["ate_rmse_cm"].tolist() == [2.7]
    # frames without a sweep record (older stores) keep every run, as before
    assert len(default_runs(load_spec("synthetic_ablation"), df.drop(columns="sweep"))) == 2


def test_stressor_table_has_a_row_per_knob_set_and_a_plot(tmp_path):
    recs = []
    for s in HARD:
        for knobs, ate in (("defaults", 8.0), ("sensor_noise=false", 3.0), ("adc_bits=16", 7.5)):
            for m in ("baseline_ldr", "ours_hdr"):
                recs.append(run(m, s, 0, ate if m == "baseline_ldr" else ate / 2, synth=knobs))
    res = build_table("stressors", pd.DataFrame(recs))
    keys = {(e.row.key, e.block.name) for e in res.entries}
    assert ("no_sensor_noise", "MonoGS LDR") in keys and ("adc_16bit", "Ours HDR") in keys
    assert ("no_motion_blur", "MonoGS LDR") not in keys  # no runs: omitted, not zero
    written = write_table(res, tmp_path)
    assert (tmp_path / "stressors.png") in written and (tmp_path / "stressors.png").stat().st_size > 5000
    csv = pd.read_csv(tmp_path / "stressors.csv")
    assert set(csv["method"]) == {"defaults", "no_sensor_noise", "adc_16bit"}
    stats = pd.read_csv(tmp_path / "stressors.stats.csv")
    row = stats[(stats.method == "no_sensor_noise") & (stats.metric == "ate_rmse_cm")]
    assert row["diff_to_reference"].min() == pytest.approx(-5.0)  # against the all-on row of the same block


def test_stressor_plot_names_the_presets_and_methods_that_ran():
    """A stressor sweep run on one preset for one method so far: the title names that preset, not the spec's
    three, the panels give no bar slot to the methods without runs, and the dots show the seeds."""
    from rawslam_exp.report.table_plots import plotted_blocks, plotted_dots, plotted_scenes

    recs = [run("baseline_ldr", "high_contrast", seed, 3.0, synth=k) for k in ("defaults", "sensor_noise=false")
            for seed in range(2)]
    res = build_table("stressors", pd.DataFrame(recs))
    assert plotted_scenes(res) == ["high_contrast"]
    assert [b.name for b in plotted_blocks(res, "ate_rmse_cm")] == ["MonoGS LDR"]
    assert plotted_blocks(res, "psnr_mu") == []
    # one preset: the dots are the seeds (the spread the one-preset interval rests on), not the one mean
    recs = [run("baseline_ldr", "high_contrast", seed, 3.0 + seed) for seed in range(3)]
    recs += [run("baseline_ldr", s, 0, 5.0) for s in ("sunlit_window", "dark_candles")]
    res = build_table("stressors", pd.DataFrame(recs[:3]))
    assert sorted(plotted_dots(res.entries[0], "ate_rmse_cm")) == [3.0, 4.0, 5.0]
    res = build_table("stressors", pd.DataFrame(recs))
    assert sorted(plotted_dots(res.entries[0], "ate_rmse_cm")) == [4.0, 5.0, 5.0]  # per-preset means


def test_calibration_counts_frames_of_its_own_scenes_only():
    from rawslam_exp.report.study import calibration

    recs = [{**run("baseline_ldr", "high_contrast", 0, 6.0), "n_frames": 300.0},
            {**run("baseline_ldr", "standard", 0, 0.5), "n_frames": 60.0}]
    hard, std = calibration(build_table("synthetic_ablation", pd.DataFrame(recs)))
    assert "(300 frames)" in hard and "(60 frames)" in std


def test_findings_say_what_is_missing():
    lines = findings({}, pd.DataFrame())
    assert any("no paired runs" in s and "+sweep=synthetic_ablation" in s for s in lines)
    assert any("diagnose basin" in s for s in lines)


def test_study_cli_errors_on_an_empty_store(tmp_path):
    import mlflow

    uri = f"sqlite:///{tmp_path}/m.db"
    mlflow.MlflowClient(uri).create_experiment("rawslam")
    from rawslam_exp.report.__main__ import main

    assert main(["synthetic_study", "--tracking-uri", uri, "--out", str(tmp_path / "out")]) == 2


@pytest.mark.slow
def test_stressor_sweep_and_study_end_to_end_under_smoke(tmp_path):
    """Two knob sets × two methods of the stressor sweep on one hard preset, a basin run, then the study.

    Slow (55–110 s on 2 cores, the longest test of the default suite was this one): its parts run there on their
    own, the stressor sweep's composition (``test_stressors.py``), a multirun's table written by the callback
    (``test_scaleout.py``'s fault sweep), the basin CLI (``test_diagnose.py``) and the study from runs
    (``test_report_export.py``, ``test_results_files.py``); only the stressor table's plot from real runs is
    this test's alone."""
    py = lambda *a: subprocess.run([sys.executable, *a], cwd=tmp_path, capture_output=True, text=True,  # noqa: E731
                                   timeout=900)
    sweep = py("-m", "rawslam_exp", "-m", "+sweep=stressors", "debug=smoke", "scene=synthetic/high_contrast",
               "method=baseline_ldr,ours_hdr", "++scene.synth={},{sensor_noise:false}", "seeds=[0]",
               "scene.synth_frames=8", "scene.max_frames=6")
    assert sweep.returncode == 0, sweep.stdout[-3000:] + sweep.stderr[-3000:]
    # the multirun callback rebuilt the sweep's tables, the plot included
    built = tmp_path / "reports" / "out" / "stressors"
    assert (built / "stressors.md").is_file() and (built / "stressors.png").is_file()
    csv = pd.read_csv(built / "stressors.csv")
    assert set(csv["method"]) == {"defaults", "no_sensor_noise"}
    basin = py("-m", "rawslam_exp.diagnose", "basin", "synthetic/high_contrast", "--trials", "1", "--magnitudes",
               "2", "--map-frames", "2", "debug=smoke", "scene.synth_frames=8")
    assert basin.returncode == 0, basin.stdout[-3000:] + basin.stderr[-3000:]
    rep = py("-m", "rawslam_exp.report", "synthetic_study", "--experiment", "rawslam-debug")
    assert rep.returncode == 0, rep.stdout[-3000:] + rep.stderr[-3000:]
    out = tmp_path / "reports" / "out" / "synthetic_study"
    doc = (out / "synthetic_study.md").read_text()
    assert "## Findings" in doc and "## Stressor sweep" in doc and "## Tracking basin" in doc
    assert "+sweep=synthetic_ablation" in doc  # that section has no runs and says how to fill it
    b = pd.read_csv(out / "basin.csv")
    assert len(b) == 4 * 2 and set(b.t_cm) == {1.0, 2.0}  # quick grid: 4 settings × 2 offsets
    assert (out / "basin_synthetic_high_contrast.png").is_file()
    assert (out / "stressors.png").is_file() and (out / "comparisons.csv").is_file()


def test_calibration_verdicts_follow_the_thresholds():
    from rawslam_exp.report.study import calibration

    easy = [run("baseline_ldr", s, 0, 1.0) for s in HARD] + [run(m, "standard", 0, 0.5) for m in SWITCHES]
    lines = calibration(build_table("synthetic_ablation", pd.DataFrame(easy)))
    assert "NOT met" in lines[0] and "(met)" in lines[1]
    hard = [run("baseline_ldr", "dark_candles", 0, 7.0), run("baseline_ldr", "sunlit_window", 0, 1.0),
            run("vanilla_hdr", "standard", 0, 2.5), run("ours_hdr", "standard", 0, 0.4)]
    lines = calibration(build_table("synthetic_ablation", pd.DataFrame(hard)))
    assert "not trivial on dark_candles" in lines[0]
    assert "r1_base (HDR)" in lines[1] and "NOT met" in lines[1]
    # one failed seed on standard breaks "< 2 cm for every configuration" even when the other seed is fine
    failed_seed = [run("ours_hdr", "standard", 0, 0.4), run("ours_hdr", "standard", 1, 0.0, status="failed")]
    lines = calibration(build_table("synthetic_ablation", pd.DataFrame(failed_seed)))
    assert "r8_full (HDR)" in lines[-1] and "NOT met" in lines[-1]


def test_a_cell_keeps_the_latest_run_of_each_scene_and_seed():
    """An edited preset keeps its name: its new runs replace, not join, the old ones in a table cell."""
    old = {**run("baseline_ldr", "high_contrast", 0, 0.3), "start_time": 1, "run_id": "old"}
    new = {**run("baseline_ldr", "high_contrast", 0, 5.4), "start_time": 2, "run_id": "new"}
    other_seed = {**run("baseline_ldr", "high_contrast", 1, 5.0), "start_time": 0, "run_id": "s1"}
    res = build_table("synthetic_ablation", pd.DataFrame([new, old, other_seed]))
    e = next(x for x in res.entries if x.row.key == "r1_base" and x.block.name == "LDR")
    assert sorted(e.runs["run_id"]) == ["new", "s1"]
    assert e.summary["ate_rmse_cm"] == pytest.approx(5.2)
    assert any("older run" in n for n in res.notes)


# --- issue 15 item 10 / issue 16 item 3: presets as the unit, seeds nested; tau with p over complete rows ------

def test_nested_bootstrap_resamples_presets_and_weighs_each_preset_once():
    from rawslam_exp.report.study import nested_bootstrap, preset_mean

    # nine seeds say -1 on one preset, one seed says +1 on another: two presets, not ten independent runs
    by_scene = {"dark_candles": np.full(9, -1.0), "high_contrast": np.array([1.0])}
    assert preset_mean(by_scene) == pytest.approx(0.0)
    lo, hi = nested_bootstrap(by_scene)
    assert lo == pytest.approx(-1.0) and hi == pytest.approx(1.0)  # (A, A), (A, B), (B, B) → −1, 0, +1
    flat = np.concatenate(list(by_scene.values()))
    assert flat.mean() == pytest.approx(-0.8)  # what pooling the runs would have claimed
    # seed noise inside a preset widens the interval too (the second stage)
    lo1, hi1 = nested_bootstrap({"a": np.array([-1.0, -1.0, -1.0])})
    lo2, hi2 = nested_bootstrap({"a": np.array([-2.0, -1.0, 0.0])})
    assert lo1 == hi1 == -1.0 and lo2 < -1.0 < hi2


def test_comparison_says_presets_seeds_and_runs_without_a_partner():
    recs = [run("vanilla_hdr", s, seed, 6.0 + seed) for s in HARD for seed in range(3)]
    recs += [run("ours_hdr", s, seed, 5.0 + seed) for s in HARD for seed in range(3) if (s, seed) != (HARD[0], 2)]
    recs += [run("ours_hdr", HARD[0], 2, 1.0, status="failed")]
    res = build_table("synthetic_ablation", pd.DataFrame(recs))
    c = compare(res, "r8_full", "r1_base", "ate_rmse_cm", HARD, block="HDR")
    assert (c.n_presets, c.n_seeds, c.n_pairs, c.n_unpaired) == (3, 3, 8, 1)
    assert c.diff == pytest.approx(-1.0) and c.verdict == "better"
    lines = findings({"synthetic_ablation": res}, pd.DataFrame())
    line = next(s for s in lines if s.startswith("ours_hdr − vanilla_hdr"))
    assert "3 presets × 3 seeds (8 paired runs, 1 run(s) without a partner left out)" in line
    one = compare(res, "r8_full", "r1_base", "ate_rmse_cm", [HARD[1]], block="HDR")
    assert one.n_presets == 1 and "seeds only" in one.verdict


def test_kendall_tau_has_its_p_value_and_uses_only_rows_complete_on_every_preset():
    from scipy.stats import kendalltau

    from rawslam_exp.report.published import paper_value
    from rawslam_exp.report.study import kendall_complete

    ate = {"vanilla_hdr": 6.0, "hdr_module": 5.0, "ours_hdr": 4.0}
    recs = [run(m, s, 0, v + HARD.index(s)) for m, v in ate.items() for s in HARD]
    res = build_table("synthetic_ablation", pd.DataFrame(recs))
    k = kendall_complete(res, HARD).set_index(["block", "metric"]).loc[("HDR", "ate_rmse_cm")]
    hdr = [e for e in res.entries if e.block.name == "HDR"]
    want = kendalltau([e.summary["ate_rmse_cm"] for e in hdr], [paper_value(res.published, e, "ate_rmse_cm")
                                                                for e in hdr])
    assert k["n_rows"] == 3 and k["n_presets"] == 3 and k["rows_left_out"] == ""
    assert k["kendall_tau"] == pytest.approx(want.statistic) and k["p_value"] == pytest.approx(want.pvalue)
    # hdr_module misses a preset: its mean is over other scenes, so it leaves the ordering
    partial = [r for r in recs if not (r["method"] == "hdr_module" and r["scene"] == HARD[2])]
    res = build_table("synthetic_ablation", pd.DataFrame(partial))
    k = kendall_complete(res, HARD).set_index(["block", "metric"]).loc[("HDR", "ate_rmse_cm")]
    assert k["n_rows"] == 2 and k["rows_left_out"] == "r2_log" and np.isfinite(k["p_value"])
    # a second seed everywhere but hdr_module's on the last preset: a row still running its seeds stays out too
    seeds2 = recs + [run(m, s, 1, v + HARD.index(s) + 0.1) for m, v in ate.items() for s in HARD
                     if (m, s) != ("hdr_module", HARD[2])]
    res = build_table("synthetic_ablation", pd.DataFrame(seeds2))
    k = kendall_complete(res, HARD).set_index(["block", "metric"]).loc[("HDR", "ate_rmse_cm")]
    assert k["n_rows"] == 2 and k["rows_left_out"] == "r2_log"


def _grid_basin(success_of, drop=()):
    """A basin frame of the full grid on one scene: success per size from ``success_of(setting dict, t_cm)``."""
    from rawslam_exp.diagnose import basin

    rows = []
    for s in basin.settings("full"):
        name = basin.setting_name(s)
        if name in drop:
            continue
        for t in (1.0, 2.0, 4.0):
            rows.append({"scene": "synthetic/high_contrast", "setting": name, "t_cm": t,
                         "success_rate": success_of(s, t), "iters": 50.0, "basin_width_cm": 4.0 if s["param"] == "log" else 2.0})
    return pd.DataFrame(rows)


def test_basin_factor_effects_pair_settings_that_differ_only_in_the_factor(tmp_path):
    from rawslam_exp.diagnose import basin
    from rawslam_exp.report.study import basin_factor_effects, plot_basin_factors

    rng = np.random.default_rng(0)
    noise = {}  # the SSIM term adds noise only, the same for each param level (a pair differs by the factor)
    def success(s, t):
        key = (s["loss"], s["weighting"], s["bitdepth"], t)
        if key not in noise:
            noise[key] = 0.05 * rng.standard_normal()
        # log colours add 20 points at every size
        return 0.4 + 0.2 * (s["param"] == "log") + (noise[key] if s["ssim_term"] == "true" else 0.0)

    frame = _grid_basin(success)
    eff = basin_factor_effects(frame).set_index(["factor", "level"])
    log = eff.loc[("param", "log")]
    assert log.n_pairs == 16 and log.d_success_pp == pytest.approx(20.0) and log.verdict == "higher"
    assert log.d_width_cm == pytest.approx(2.0)
    assert eff.loc[("param", "mlp")].d_success_pp == pytest.approx(0.0)
    ssim = eff.loc[("ssim_term", "true")]
    assert ssim.n_pairs == 24 and ssim.ci_low < 0 < ssim.ci_high and ssim.verdict == "interval includes 0"
    # a setting missing on one side leaves its pair out instead of pairing it with something else
    missing = basin.setting_name({"loss": "l1", "param": "log", "weighting": "none", "ssim_term": "false",
                                  "bitdepth": "8"})
    eff2 = basin_factor_effects(_grid_basin(lambda s, t: 0.5, drop=(missing,))).set_index(["factor", "level"])
    assert eff2.loc[("param", "log")].n_pairs == 15 and eff2.loc[("loss", "reinhard")].n_pairs == 23
    plot_basin_factors(frame, tmp_path / "f.png")
    basin.plot_curves(frame, tmp_path / "heat.png")  # 48 settings: the heatmap
    assert (tmp_path / "f.png").stat().st_size > 1000 and (tmp_path / "heat.png").stat().st_size > 1000


def test_study_comparisons_hold_every_scope_a_finding_quotes():
    """comparisons.csv: over all presets, over the hard ones, and on each preset alone (the per-preset lines
    equal compare() on that preset), so a README interval is always one of its lines."""
    recs = [run("vanilla_hdr", s, seed, 3.0 + seed) for s in ["standard", *HARD] for seed in range(3)]
    recs += [run("ours_hdr", s, seed, 2.0 + seed + 0.1 * i) for i, s in enumerate(["standard", *HARD])
             for seed in range(3)]
    res = build_table("synthetic_ablation", pd.DataFrame(recs))
    comps = [c for c in study_comparisons({"synthetic_ablation": res})
             if (c.row, c.block, c.metric) == ("r8_full", "HDR", "ate_rmse_cm")]
    assert sorted(c.scenes for c in comps) == sorted(["all", "+".join(HARD), "standard", *HARD])
    one = next(c for c in comps if c.scenes == "dark_candles")
    ref = compare(res, "r8_full", "r1_base", "ate_rmse_cm", ["dark_candles"], block="HDR")
    assert (one.diff, one.ci_low, one.ci_high, one.n_pairs) == (ref.diff, ref.ci_low, ref.ci_high, 3)
    assert one.diff == pytest.approx(-0.8)  # preset index 2: ours 2.2 + seed against 3 + seed


def test_runs_summary_lists_ok_seeds_failures_and_the_ate_range_per_sweep_and_knobs():
    recs = [run("baseline_ldr", "high_contrast", s, a) for s, a in [(0, 1.0), (1, 3.0), (2, 9.0)]]
    recs[2]["status"] = "failed"
    recs += [run("ours_hdr", "high_contrast", 0, 2.5, synth="adc_bits=16", psnr_mu=30.0)]
    frame = pd.DataFrame(recs)
    frame["sweep"] = ["synthetic_ablation"] * 3 + ["stressors"]
    summary = runs_summary(frame)
    base = summary[summary.method == "baseline_ldr"].iloc[0]
    assert (base.seeds, base.n_failed, base.ate_mean_cm, base.ate_min_cm, base.ate_max_cm) == ("0,1", 1, 2.0, 1.0,
                                                                                                3.0)
    md = runs_summary_markdown(summary)
    assert "| `high_contrast` | `baseline_ldr` | 0,1 (1 failed) | 2.00 (1.00–3.00) | 20.00 | — |" in md
    # the stressor sweep's table names the knob set; the ablation's has no such column
    assert "| `high_contrast` | `ours_hdr` | `adc_bits=16` | 0 | 2.50 | 20.00 | 30.00 |" in md
    assert md.index("**stressors**") < md.index("**synthetic_ablation**")


def test_factor_contrasts_pair_the_rows_that_differ_in_one_component():
    """The weighting without SSIM is r6 against r5 (not against the reference): a planted +1 cm shows as +1 cm,
    whatever the reference row does."""
    recs = []
    for i, s in enumerate(HARD):
        for seed in range(3):
            base = 4.0 + i + 0.1 * seed
            recs += [run("vanilla_hdr", s, seed, base - 3.0), run("ablation_hdr_reinhard_log", s, seed, base),
                     run("ablation_hdr_weight_reinhard_log", s, seed, base + 1.0)]
    res = build_table("synthetic_ablation", pd.DataFrame(recs))
    comps = [c for c in study_comparisons({"synthetic_ablation": res})
             if (c.row, c.reference, c.metric, c.scenes) == ("r6_weight_no_ssim", "r5_no_ssim", "ate_rmse_cm", "all")]
    assert len(comps) == 1 and comps[0].block == "HDR"
    assert comps[0].diff == pytest.approx(1.0) and comps[0].verdict == "worse" and comps[0].n_pairs == 9
    against_reference = compare(res, "r6_weight_no_ssim", "r1_base", "ate_rmse_cm", block="HDR")
    assert against_reference.diff == pytest.approx(4.0)


def test_the_forest_plot_draws_each_hard_preset_and_the_pooled_interval_of_the_ablation(tmp_path):
    """comparisons.png: per contrast, each hard preset alone and the hard presets pooled, the same numbers as
    comparisons.csv; `standard` and the all-presets scope stay out (the ablation's presets are the hard ones)."""
    recs = [run("vanilla_hdr", s, seed, 3.0 + seed, psnr_mu=25.0 + seed) for s in ["standard", *HARD]
            for seed in range(3)]
    recs += [run("ours_hdr", s, seed, 2.0 + seed + 0.1 * i, psnr_mu=26.0 + seed) for i, s in
             enumerate(["standard", *HARD]) for seed in range(3)]
    res = build_table("synthetic_ablation", pd.DataFrame(recs))
    comps = study_comparisons({"synthetic_ablation": res})
    drawn = plot_comparisons(comps, tmp_path / "comparisons.png")
    assert (tmp_path / "comparisons.png").stat().st_size > 0
    ate = drawn[drawn.metric == "ate_rmse_cm"]
    assert sorted(ate.scope) == sorted([*HARD, "hard presets"]) and set(ate.contrast) == {"r8_full − r1_base"}
    pooled = next(c for c in comps if (c.row, c.metric, c.scenes) == ("r8_full", "ate_rmse_cm", "+".join(HARD)))
    row = ate[ate.scope == "hard presets"].iloc[0]
    assert (row["diff"], row.ci_low, row.ci_high) == (pooled.diff, pooled.ci_low, pooled.ci_high)
    assert set(drawn.metric) == {"ate_rmse_cm", "psnr_mu"}   # the HDR block's panels
    assert not len(plot_comparisons([], tmp_path / "none.png")) and not (tmp_path / "none.png").exists()
