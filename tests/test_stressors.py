"""The stressor sweep: each realism knob off in turn, reaching the generator as a distinct scene."""
from rawslam_exp.compose import compose


def test_stressor_sweep_composes_to_108_jobs():
    cfg = compose(["+sweep=stressors"], return_hydra_config=True)
    params = cfg.hydra.sweeper.params
    n = 1
    for key in ("scene", "method"):
        n *= len(str(params[key]).split(","))
    from hydra.core.override_parser.overrides_parser import OverridesParser

    knobs = OverridesParser.create().parse_override(f"scene.synth={params['++scene.synth']}")
    n *= len(list(knobs.sweep_iterator()))
    assert n == 108
    assert cfg.sweep_name == "stressors"


def test_synth_knobs_reach_the_generator(tmp_path, monkeypatch):
    from rawslam_exp.runner import open_configured_scene

    monkeypatch.setenv("RAWSLAM_SYNTH_ROOT", str(tmp_path))
    base = ["scene=synthetic/dark_candles", "debug=smoke", "scene.synth_frames=3", "scene.max_frames=3",
            f"engine.cache_dir={tmp_path / 'cache'}"]
    plain = open_configured_scene(compose(base))
    quiet = open_configured_scene(compose(base + ["++scene.synth={sensor_noise:false}"]))
    assert plain.path != quiet.path and plain.digest != quiet.digest
    import json

    params = json.loads((quiet.path / "synth_params.json").read_text())["params"]
    assert params["sensor_noise"] is False


def test_every_stressor_knob_set_has_a_table_row():
    """The table's rows match the sweep's knob sets as the runs record them (app.synth_knobs)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    from rawslam_exp.app import synth_knobs
    from rawslam_exp.report.spec import load_spec

    params = compose(["+sweep=stressors"], return_hydra_config=True).hydra.sweeper.params
    sets = OverridesParser.create().parse_override(f"scene.synth={params['++scene.synth']}").sweep_iterator()
    recorded = {synth_knobs(OmegaConf.create({"scene": {"synth": s}})) for s in sets}
    rows = {r.match["cfg.scene.synth"] for r in load_spec("stressors").rows}
    assert recorded == rows and "defaults" in rows
