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
