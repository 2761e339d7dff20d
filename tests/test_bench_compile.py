"""``bench compile``: the cold-cache fill in two children against one, alternating, and its exit status when a
fill leaves something to compile."""
import json

import pytest

from rawslam_exp.bench import compile as bc


def _fake_fills(monkeypatch, left_over=0):
    calls = []

    def fill_once(dtypes, way):
        calls.append((dtypes, way))
        return {"dtypes": dtypes, "way": way, "seconds": 30.0 if way == "split" else 45.0,
                "compiled_after": left_over if way == "split" else 0}

    monkeypatch.setattr(bc, "fill_once", fill_once)
    return calls


def test_the_ways_alternate_by_round_and_the_medians_are_written(monkeypatch, tmp_path):
    calls = _fake_fills(monkeypatch)
    out = tmp_path / "c.json"
    assert bc.main(["--rounds", "2", "--json", str(out)]) == 0
    assert calls == [("float32", "split"), ("float32,float64", "split"), ("float32", "one"),
                     ("float32,float64", "one"), ("float32", "one"), ("float32,float64", "one"),
                     ("float32", "split"), ("float32,float64", "split")]
    doc = json.loads(out.read_text())
    assert doc["median_seconds"]["float32"] == {"split": 30.0, "one": 45.0} and len(doc["rows"]) == 8


def test_a_fill_that_leaves_a_signature_to_compile_fails_the_benchmark(monkeypatch):
    _fake_fills(monkeypatch, left_over=2)
    assert bc.main(["--rounds", "1", "--dtypes", "float32"]) == 1


def test_an_unknown_dtype_is_refused():
    with pytest.raises(SystemExit):
        bc.main(["--dtypes", "float16"])


@pytest.mark.slow
def test_a_real_fill_leaves_nothing_to_compile():
    for way in bc.WAYS:
        row = bc.fill_once("float32", way)
        assert row["compiled_after"] == 0 and row["seconds"] > 0
