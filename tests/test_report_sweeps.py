"""Sweeps (sweeps/*.yaml, the Hydra group ``sweep``): each composes, every job of it composes, and the runs it
produces fill exactly the rows of the tables it feeds (recognised by recorded params, as the report does)."""
from __future__ import annotations

import functools
import itertools

import pytest

from rawslam_exp.compose import compose
from rawslam_exp.report.load import match_runs
from rawslam_exp.report.spec import load_spec

SWEEPS = ["main", "tum", "across_models", "ablation", "mlp", "smoke"]
RAWSLAM = ["bottles", "boxes", "cabin", "candles", "christmas", "coat_rack", "coffee", "kitchen", "nerdy_robot",
           "small_city"]


@functools.lru_cache(maxsize=None)  # a compose costs ~0.25 s here
def sweep_params(name: str) -> dict[str, list[str]]:
    cfg = compose([f"+sweep={name}"], return_hydra_config=True)
    return {k: [v.strip().strip("'\"") for v in str(vals).split(",")] for k, vals in cfg.hydra.sweeper.params.items()}


def recorded(cfg) -> dict[str, str]:
    """The contract params a job records (records/seed_log via app.contract_params)."""
    val = lambda x: getattr(x, "value", x)  # noqa: E731 - enums record their value
    return {"backbone": str(cfg.backbone.name), "bitdepth": str(cfg.bitdepth.bits), "loss": str(val(cfg.loss.name)),
            "param": str(val(cfg.param.name)), "weighting": str(val(cfg.weighting.name)),
            "ssim_term": str(bool(cfg.ssim_term)).lower(), "method": str(cfg.method),
            "dataset": str(val(cfg.scene.dataset)), "scene": str(cfg.scene.name)}


def job_configs(name: str, *, all_scenes: bool = False) -> list:
    """One composed job per combination of the non-scene axes (the first scene only unless ``all_scenes``)."""
    params = sweep_params(name)
    axes = {k: (v if (k != "scene" or all_scenes) else v[:1]) for k, v in params.items()}
    keys = list(axes)
    return [compose([f"+sweep={name}"] + [f"{k}={v}" for k, v in zip(keys, combo)])
            for combo in itertools.product(*(axes[k] for k in keys))]


@pytest.fixture(scope="module")
def jobs() -> dict[str, list]:
    return {s: job_configs(s) for s in SWEEPS}


@pytest.mark.parametrize("name", SWEEPS)
def test_sweep_composes_and_tags(name, jobs):
    assert jobs[name], name
    for job in jobs[name]:
        assert job.sweep_name == name  # becomes the rawslam.sweep tag


def test_sweep_sizes():
    n = {s: len(list(itertools.product(*sweep_params(s).values()))) for s in SWEEPS}
    assert n["smoke"] <= 8
    assert n["main"] == 6 * 10 and n["tum"] == 2 * 3 and n["across_models"] == 5 * 2 * 10
    assert n["ablation"] == 14 * 10 and n["mlp"] == 5 * 8
    assert [s.split("/")[1] for s in sweep_params("main")["scene"]] == RAWSLAM
    assert sorted(s.split("/")[1] for s in sweep_params("mlp")["scene"]) == sorted(
        set(RAWSLAM) - {"kitchen", "coat_rack"})
    assert sweep_params("tum")["scene"] == ["tum/fr1_desk", "tum/fr2_xyz", "tum/fr3_office"]


def test_smoke_sweep_is_a_tiny_debug_ablation(jobs):
    for job in jobs["smoke"]:
        assert list(job.seeds) == [0]
        assert job.mlflow.experiment == "rawslam-debug"
        assert job.engine.iteration_scale < 1  # debug=smoke
        assert (str(job.scene.dataset.value), job.scene.name) == ("synthetic", "standard")


def test_ablation_runs_7_distinct_configurations_per_bit_depth(jobs):
    seen: dict[str, set] = {"8": set(), "16": set()}
    for job in jobs["ablation"]:
        r = recorded(job)
        assert r["backbone"] == "monogs"
        seen[r["bitdepth"]].add((r["loss"], r["param"], r["weighting"], r["ssim_term"]))
    assert len(seen["8"]) == 7 and len(seen["16"]) == 7
    assert len(jobs["ablation"]) == 14


def _fill(table: str, sweep_jobs: list) -> dict[tuple[str, str], int]:
    """(row, block) -> how many distinct sweep configurations it matches."""
    import pandas as pd

    spec = load_spec(table)
    runs = pd.DataFrame([recorded(j) for j in sweep_jobs]).drop_duplicates()
    out = {}
    for row in spec.rows:
        for block in spec.blocks:
            m = {**row.match, **block.match, **row.block_match.get(block.name, {})}
            out[(row.key, block.name)] = len(match_runs(runs, m))
    return out


@pytest.mark.parametrize("table,sweep", [("main", "main"), ("tum", "tum"), ("across_models", "across_models"),
                                         ("ablation", "ablation"), ("ablation_per_scene", "ablation"),
                                         ("mlp", "mlp")])
def test_sweep_fills_every_row_of_its_table_exactly_once(table, sweep, jobs):
    fill = _fill(table, jobs[sweep])
    assert all(n == 1 for n in fill.values()), {k: n for k, n in fill.items() if n != 1}


def test_ablation_duplicate_rows_share_a_configuration(jobs):
    import pandas as pd

    spec = load_spec("ablation")
    runs = pd.DataFrame([recorded(j) for j in jobs["ablation"]])
    by = {}
    for row in spec.rows:
        for block in spec.blocks:
            m = {**row.match, **block.match, **row.block_match.get(block.name, {})}
            by[(row.key, block.name)] = tuple(match_runs(runs, m)["method"])
    assert by[("r4_reinhard_log", "LDR")] == by[("r7_ssim", "LDR")] == ("ablation_ldr_reinhard_log",)
    assert by[("r4_reinhard_log", "HDR")] == by[("r5_no_ssim", "HDR")] == ("ablation_hdr_reinhard_log",)
    assert len(set(by.values())) == 14


def test_smoke_fills_ablation_rows(jobs):
    fill = _fill("ablation", jobs["smoke"])
    filled = {k for k, n in fill.items() if n}
    assert {("r4_reinhard_log", "LDR"), ("r7_ssim", "LDR"), ("r4_reinhard_log", "HDR"), ("r5_no_ssim", "HDR"),
            ("r1_base", "LDR"), ("r8_full", "HDR")} <= filled


def test_every_swept_scene_has_a_config():
    # each job composes with the first scene (above); the other scenes are options of the same group
    from rawslam_exp.config import CONF_DIR

    for name in SWEEPS:
        for scene in sweep_params(name).get("scene", []):
            assert (CONF_DIR / "scene" / f"{scene}.yaml").is_file(), (name, scene)
