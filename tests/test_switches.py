"""Every HDR-module switch, on and off, drives a MonoGS run to the end under debug=smoke (seeds=[0]).

The default suite toggles each switch once from the all-off baseline; the full 48-combination grid
(loss × param × weighting × ssim_term × bitdepth) is the slow test, composed and run in one process.
"""
import itertools

import pytest
from conftest import run_smoke_seed

from rawslam_exp.compose import compose
from rawslam_exp.runner import run_seed

OFF = {"loss": "l1", "param": "linear", "weighting": "none", "ssim_term": "false", "bitdepth": "8"}
ON = {"loss": "reinhard", "param": "log", "weighting": "scharr", "ssim_term": "true", "bitdepth": "16"}
SMOKE = ["debug=smoke", "backbone=monogs", "scene.max_frames=8", "seeds=[0]"]


def overrides(switches: dict) -> list[str]:
    return SMOKE + [f"{k}={v}" for k, v in switches.items()]


def check_run(tmp_path, switches: dict, name: str):
    out, _ = run_smoke_seed(tmp_path, ["backbone=monogs", *[f"{k}={v}" for k, v in switches.items()]], name)
    assert out.metrics["ate_rmse_cm"] < 5.0  # smoke budget on the easy scene; static scores worse (see below)
    assert "psnr" in out.metrics
    assert ("psnr_mu" in out.metrics) == (switches["bitdepth"] == "16")
    return out


@pytest.mark.parametrize("switch", list(OFF) + ["param_mlp"])
def test_each_switch_on_from_baseline(tmp_path, switch):
    switches = dict(OFF)
    if switch == "param_mlp":
        switches["param"] = "mlp"
    else:
        switches[switch] = ON[switch]
    check_run(tmp_path, switches, switch)


def test_all_switches_on(tmp_path):
    out = check_run(tmp_path, ON, "all_on")
    static = run_seed(compose(overrides(ON) + ["backbone=static"]), 0, tmp_path / "static", progress=False)
    # tracking must do better than standing still on a moving camera
    assert out.metrics["ate_rmse_cm"] < static.metrics["ate_rmse_cm"]


GRID = {"loss": ("l1", "reinhard"), "param": ("linear", "log", "mlp"), "weighting": ("none", "scharr"),
        "ssim_term": ("false", "true"), "bitdepth": ("8", "16")}


@pytest.mark.slow
def test_full_switch_grid(tmp_path):
    combos = list(itertools.product(*GRID.values()))
    assert len(combos) == 48
    for values in combos:
        check_run(tmp_path, dict(zip(GRID, values)), "-".join(values))
