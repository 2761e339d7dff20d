"""scripts/study_v2.sh with a stand-in Python (no run is computed): what the chunk script calls, in which order,
and the periodic export that keeps a chunk cut off by a session's end in the file."""
from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "study_v2.sh"


def _fake_python(tmp_path: Path, sweep_seconds: float) -> Path:
    log = tmp_path / "calls.log"
    fake = tmp_path / "python"
    fake.write_text(f"""#!/usr/bin/env bash
echo "$(date +%s.%N) $*" >> {log}
case "$*" in *"rawslam_exp -m "*) sleep {sweep_seconds} ;; esac
""")
    fake.chmod(0o755)
    return fake


def _run(tmp_path: Path, chunk: str, every: int, sweep_seconds: float):
    env = {**os.environ, "PY": str(_fake_python(tmp_path, sweep_seconds)), "STUDY_DIR": str(tmp_path / "work"),
           "STUDY_OUT": str(tmp_path / "out.csv"), "STUDY_EXPORT_EVERY": str(every)}
    proc = subprocess.run(["bash", str(SCRIPT), chunk], env=env, capture_output=True, text=True, timeout=60)
    calls = [line.split(" ", 1)[1] for line in (tmp_path / "calls.log").read_text().splitlines()]
    return proc, calls


def test_a_chunk_exports_while_it_runs_and_once_at_its_end(tmp_path):
    proc, calls = _run(tmp_path, "gt_mapping", every=1, sweep_seconds=3.5)
    assert proc.returncode == 0, proc.stderr
    sweep = next(i for i, c in enumerate(calls) if "rawslam_exp -m " in c)
    exports = [i for i, c in enumerate(calls) if "report export" in c]
    assert "+sweep=gt_mapping" in calls[sweep] and "mlflow.experiment=rawslam-study-v2" in calls[sweep]
    assert len(exports) >= 3 and exports[-1] > sweep  # periodic ones during the sweep, then the final one
    assert all(f"--out {tmp_path / 'out.csv'}" in calls[i] for i in exports)
    n = len(calls)
    time.sleep(2.5)  # the periodic exporter ended with the chunk: nothing is called after it
    assert len((tmp_path / "calls.log").read_text().splitlines()) == n


def test_the_periodic_export_can_be_turned_off_and_an_unknown_chunk_is_refused(tmp_path):
    proc, calls = _run(tmp_path, "stressors", every=0, sweep_seconds=1.5)
    assert proc.returncode == 0, proc.stderr
    assert sum("report export" in c for c in calls) == 1 and "report export" in calls[-1]
    bad = subprocess.run(["bash", str(SCRIPT), "no_such_chunk"], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "PY": str(tmp_path / "python"), "STUDY_DIR": str(tmp_path / "w2"),
                              "STUDY_OUT": str(tmp_path / "none.csv")})
    assert bad.returncode == 2 and "unknown chunk 'no_such_chunk'" in bad.stderr


def test_a_chunk_returns_when_it_ends_even_with_the_exporter_asleep(tmp_path):
    # the periodic exporter is mid-nap (900 s) when the chunk ends: its exit trap must end the nap too, or the
    # sleeping child keeps the caller's pipes open and the caller waits out the nap
    env = {**os.environ, "PY": str(_fake_python(tmp_path, 1.0)), "STUDY_DIR": str(tmp_path / "work"),
           "STUDY_OUT": str(tmp_path / "out.csv"), "STUDY_EXPORT_EVERY": "900"}
    proc = subprocess.run(["bash", str(SCRIPT), "stressors"], env=env, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
