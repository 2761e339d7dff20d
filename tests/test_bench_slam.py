"""``bench slam --repeats``: the ABBA order and the medians it reports (the timings themselves are not tested)."""
import json

import pytest

from rawslam_exp.bench.slam import abba_order, main, summarise


def test_rounds_alternate_the_method_order():
    methods = ["ours_hdr", "vanilla_hdr"]
    assert [abba_order(methods, r) for r in range(4)] == [methods, methods[::-1], methods, methods[::-1]]
    assert abba_order(["a"], 1) == ["a"]


def _case(method, rnd, fps, size="default"):
    return {"method": method, "size": size, "repeat": rnd, "fps": fps}


def test_summary_is_the_median_of_each_method_and_of_the_paired_rounds():
    cases = [_case("ours_hdr", 0, 1.0), _case("vanilla_hdr", 0, 2.0),     # round 0: 0.5
             _case("vanilla_hdr", 1, 1.0), _case("ours_hdr", 1, 0.9),     # round 1: 0.9 (a slow spell)
             _case("ours_hdr", 2, 1.8), _case("vanilla_hdr", 2, 2.0),     # round 2: 0.9
             _case("ours_hdr", 0, 9.0, size="smoke")]
    s = summarise(cases)
    d = s["default"]
    assert d["methods"]["ours_hdr"] == {"fps": [1.0, 0.9, 1.8], "median_fps": 1.0}
    assert d["methods"]["vanilla_hdr"]["median_fps"] == 2.0
    assert d["ratios"] == pytest.approx([0.5, 0.9, 0.9]) and d["ratio_median"] == pytest.approx(0.9)
    # the ratio of medians (0.5) is not what a round measures: each ratio pairs two adjacent runs
    assert "ratios" not in s["smoke"] and s["smoke"]["methods"]["ours_hdr"]["median_fps"] == 9.0


def test_repeats_below_one_is_an_error(capsys):
    with pytest.raises(SystemExit):
        main(["--repeats", "0"])
    assert "--repeats must be at least 1" in capsys.readouterr().err


def test_command_line_overrides_reach_every_methods_configuration():
    from rawslam_exp.bench.slam import run_overrides
    from rawslam_exp.compose import compose

    knobs = ("loss.clamp_render=true", "loss.normalize=kept_pixels", "scene.requantize=false")
    for method in ("ours_hdr", "vanilla_hdr"):
        cfg = compose(run_overrides(method, "default", scene="synthetic/standard", frames=60, extra=knobs))
        assert cfg.method == method
        assert cfg.loss.clamp_render is True and cfg.loss.normalize == "kept_pixels"
        assert cfg.scene.requantize is False and cfg.scene.max_frames == 60
        assert compose(run_overrides(method, "default", scene="synthetic/standard", frames=60)).loss.clamp_render \
            is False


def test_main_passes_the_overrides_to_each_run_and_records_them(monkeypatch, tmp_path):
    from rawslam_exp.bench import slam

    seen = []

    def fake_measure(method, size, *, scene, frames, profile, extra):
        seen.append((method, extra))
        return {"method": method, "size": size, "width": 1, "height": 1, "n_frames": 1, "fps": 1.0,
                "tracking_ms_per_frame": 0.0, "mapping_ms_per_frame": 0.0, "ate_rmse_cm": None}

    monkeypatch.setattr(slam, "measure", fake_measure)
    out = tmp_path / "b.json"
    assert main(["--sizes", "default", "--json", str(out), "loss.clamp_render=true"]) == 0
    assert seen == [("ours_hdr", ("loss.clamp_render=true",)), ("vanilla_hdr", ("loss.clamp_render=true",))]
    assert json.loads(out.read_text())["overrides"] == ["loss.clamp_render=true"]


def test_an_override_without_a_value_is_an_error(capsys):
    with pytest.raises(SystemExit):
        main(["--sizes", "default", "clamp_render"])
    assert "overrides must be key=value" in capsys.readouterr().err


@pytest.mark.slow
def test_smoke_bench_with_two_rounds_writes_the_summary(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["--sizes", "smoke", "--repeats", "2", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["repeats"] == 2
    assert [(c["method"], c["repeat"]) for c in d["cases"]] == [
        ("ours_hdr", 0), ("vanilla_hdr", 0), ("vanilla_hdr", 1), ("ours_hdr", 1)]
    smoke = d["summary"]["smoke"]
    assert len(smoke["ratios"]) == 2 and all(r > 0 for r in smoke["ratios"])
    assert smoke["methods"]["ours_hdr"]["fps"] == [c["fps"] for c in d["cases"] if c["method"] == "ours_hdr"]


class _Recorder:
    """A backbone that logs (method, frame) and stops where told."""

    def __init__(self, name, log, stop_at=None):
        self.name, self.log, self.stop_at = name, log, stop_at

    def process(self, frame):
        from backbones import BackboneStopped

        self.log.append((self.name, frame))
        if frame == self.stop_at:
            raise BackboneStopped("diverged")


def test_interleaved_runs_feed_one_frame_each_in_alternating_order(monkeypatch):
    from types import SimpleNamespace

    from rawslam_exp.bench import slam

    log = []
    frames = {"a": [0, 1, 2, 3], "b": [0, 1, 2, 3]}
    stops = {"a": None, "b": 2}

    def prepared(method, size, **_):
        return None, SimpleNamespace(frames=frames[method]), _Recorder(method, log, stops[method])

    monkeypatch.setattr(slam, "_prepared", prepared)
    monkeypatch.setattr(slam, "_case", lambda m, scene, size, sc, bb, wall, early, prof: {"method": m, "early": early})
    cases = slam.measure_interleaved(["a", "b"], "smoke", scene="x", frames=None)
    # A B, B A, A B (b stops at its frame 2), then a alone
    assert log == [("a", 0), ("b", 0), ("b", 1), ("a", 1), ("a", 2), ("b", 2), ("a", 3)]
    assert cases == [{"method": "a", "early": None}, {"method": "b", "early": "diverged"}]


def test_an_interleaved_run_computes_what_it_computes_alone():
    """Lockstep changes when a frame runs, never what it computes: each backbone keeps its own state and RNG."""
    from rawslam_exp.bench.slam import measure, measure_interleaved

    methods = ["ours_hdr", "vanilla_hdr"]
    together = measure_interleaved(methods, "smoke", scene="synthetic/standard", frames=None, profile=True)
    for case in together:
        alone = measure(case["method"], "smoke", scene="synthetic/standard", frames=None, profile=True)
        assert case["n_frames"] == alone["n_frames"] > 3
        assert case["ate_rmse_cm"] == alone["ate_rmse_cm"] and case["n_gaussians"] == alone["n_gaussians"]
        # each profile recorded its own method's iterations and renders, no more and no fewer
        for phase in ("tracking", "mapping"):
            got, want = case["profile"][phase], alone["profile"][phase]
            assert got["iterations"] == want["iterations"] > 0
            assert got["renders_per_iteration"] == want["renders_per_iteration"]
    assert together[0]["method"] == "ours_hdr" and together[1]["method"] == "vanilla_hdr"
