"""Every option of every config group composes; bad values fail at compose time naming the key."""
import pytest
from hydra.errors import ConfigCompositionException
from omegaconf.errors import ConfigKeyError, ValidationError

from rawslam_exp.app import validate_config
from rawslam_exp.compose import compose
from rawslam_exp.config import CONF_DIR, normalize_overrides

GROUPS = ["loss", "param", "weighting", "bitdepth", "backbone", "scene", "method", "debug"]


def options(group: str) -> list[str]:
    root = CONF_DIR / group
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))


@pytest.mark.parametrize("group,option", [(g, o) for g in GROUPS for o in options(g)])
def test_every_option_composes(group, option):
    cfg = compose([f"{group}={option}"])
    validate_config(cfg)
    if group == "scene":
        assert cfg.scene.name == option.split("/")[-1]


def test_groups_have_the_required_options():
    assert set(options("loss")) == {"l1", "reinhard"}
    assert set(options("param")) == {"linear", "log", "mlp"}
    assert set(options("weighting")) == {"none", "scharr"}
    assert set(options("bitdepth")) == {"8", "16"}
    assert {"baseline_ldr", "vanilla_hdr", "ours_ldr", "ours_hdr"} <= set(options("method"))
    assert {"synthetic/standard", "synthetic/sunlit_window", "synthetic/dark_candles",
            "synthetic/high_contrast", "tum/fr1_rpy_test", "tum/fr1_desk", "rawslam/bottles"} <= set(options("scene"))


def test_default_run_is_ours_hdr_on_standard():
    cfg = compose()
    assert cfg.method == "ours_hdr"
    assert (cfg.loss.name.value, cfg.param.name.value, cfg.weighting.name.value) == ("reinhard", "log", "scharr")
    assert cfg.ssim_term is True and cfg.bitdepth.bits == 16
    assert cfg.scene.dataset.value == "synthetic" and cfg.scene.name == "standard"
    assert cfg.engine.width == 160 and cfg.engine.height is None
    assert cfg.mlflow.uri == "sqlite:///mlflow.db" and cfg.mlflow.experiment == "rawslam"
    assert list(cfg.seeds) == [0, 1, 2]


def test_hydra_does_not_chdir():
    cfg = compose(return_hydra_config=True)
    assert cfg.hydra.job.chdir is False


@pytest.mark.parametrize("preset,expected", [
    ("baseline_ldr", ("l1", "linear", "none", True, 8)),
    ("vanilla_hdr", ("l1", "linear", "none", False, 16)),
    ("hdr_module", ("l1", "log", "none", False, 16)),
    ("ours_ldr", ("reinhard", "log", "scharr", True, 8)),
    ("ours_hdr", ("reinhard", "log", "scharr", True, 16)),
    ("mlp_hdr", ("l1", "mlp", "none", False, 16)),
])
def test_method_presets_set_the_switches(preset, expected):
    cfg = compose([f"method={preset}"])
    got = (cfg.loss.name.value, cfg.param.name.value, cfg.weighting.name.value, cfg.ssim_term, cfg.bitdepth.bits)
    assert got == expected
    assert cfg.method == preset


def test_command_line_choices_override_the_preset():
    cfg = compose(["method=ours_hdr", "loss=l1", "bitdepth=8", "ssim_term=false"])
    assert cfg.loss.name.value == "l1" and cfg.bitdepth.bits == 8 and cfg.ssim_term is False
    assert cfg.param.name.value == "log"  # untouched switches keep the preset's value


def test_bitdepth_choice_threshold():
    assert compose(["bitdepth=8"]).bitdepth.alpha_threshold == pytest.approx(1 / 255)
    assert compose(["bitdepth=16"]).bitdepth.alpha_threshold == pytest.approx(1 / 65535)


def test_numeric_group_choices_are_quoted():
    assert normalize_overrides(["bitdepth=8,16", "loss=l1", "+bitdepth=8"]) == [
        "bitdepth='8','16'", "loss=l1", "+bitdepth='8'"]


def test_smoke_debug_is_small_and_logs_elsewhere():
    cfg = compose(["debug=smoke"])
    assert cfg.engine.width == 80 and cfg.scene.max_frames <= 20
    assert cfg.mlflow.experiment == "rawslam-debug"


@pytest.mark.parametrize("override,needle", [
    ("engine.rasterizer=foo", "engine.rasterizer"),
    ("engine.widht=3", "widht"),
    ("loss.name=l2", "loss.name"),
    ("engine.device=tpu", "engine.device"),
    ("fault=explode", "fault"),
])
def test_bad_values_fail_naming_the_key(override, needle):
    with pytest.raises((ConfigCompositionException, ValidationError, ConfigKeyError)) as err:
        compose([override])
    assert needle in str(err.value) + str(err.value.__cause__)


def test_unknown_group_option_fails():
    with pytest.raises(ConfigCompositionException) as err:
        compose(["scene=rawslam/nowhere"])
    assert "rawslam/nowhere" in str(err.value)


def test_cross_key_validation_names_the_key():
    cfg = compose(["bitdepth=8", "bitdepth.alpha_threshold=0.001"])
    with pytest.raises(ValueError, match="bitdepth.alpha_threshold"):
        validate_config(cfg)
