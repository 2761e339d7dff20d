"""``python -m rawslam_exp.eval ate`` against the real ``evo_ape`` on real TUM trajectories."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from rawslam_exp.eval.__main__ import main

ROOT = Path(__file__).resolve().parents[1]
TESTDATA = Path(os.environ.get("RAWSLAM_TESTDATA", ROOT.parent / "shared" / "testdata"))
EVO = TESTDATA / "evo_tum"
EVO_APE = Path(sys.executable).parent / "evo_ape"
FR1_GT = EVO / "freiburg1_xyz-groundtruth.txt"
PAIRS = [
    (FR1_GT, EVO / "freiburg1_xyz-rgbdslam.txt"),
    (FR1_GT, EVO / "freiburg1_xyz-rgbdslam_drift.txt"),
    (EVO / "fr2_desk_groundtruth.txt", EVO / "fr2_desk_ORB.txt"),
]

pytestmark = pytest.mark.skipif(not EVO.is_dir(), reason=f"test data not found at {EVO} (set RAWSLAM_TESTDATA)")


@pytest.fixture(scope="module")
def evo_home(tmp_path_factory):
    # evo_ape writes $HOME/.evo/settings.json on first use; keep it out of the real home.
    home = tmp_path_factory.mktemp("evo_home")
    old = os.environ.get("HOME")
    os.environ["HOME"] = str(home)
    yield home
    if old is None:
        os.environ.pop("HOME", None)
    else:
        os.environ["HOME"] = old


def _evo_ape(home: Path, gt: Path, est: Path, *flags: str) -> tuple[float, dict]:
    """Run the real evo_ape → (rmse printed on stdout (6 decimals), full-precision stats from --save_results)."""
    res = home / f"res_{est.stem}_{'_'.join(f.strip('-') for f in flags) or 'noalign'}.zip"
    proc = subprocess.run([str(EVO_APE), "tum", str(gt), str(est), *flags, "--save_results", str(res),
                           "--no_warnings"], env={**os.environ, "HOME": str(home)}, capture_output=True, text=True,
                          timeout=60, check=True)
    printed = float(re.search(r"^\s*rmse\s+([0-9.eE+-]+)\s*$", proc.stdout, re.M).group(1))
    with zipfile.ZipFile(res) as z:
        stats = json.loads(z.read("stats.json"))
    return printed, stats


def _ours(capsys, *argv: str) -> dict[str, str]:
    rc = main(["ate", *argv])
    out = capsys.readouterr().out
    assert rc == 0, out
    lines = out.strip().splitlines()
    assert lines[0].startswith("ate_rmse_cm: ")
    return dict(line.split(": ", 1) for line in lines)


@pytest.mark.skipif(not EVO_APE.is_file(), reason=f"{EVO_APE} not installed")
@pytest.mark.parametrize("gt,est", PAIRS, ids=[p[1].stem for p in PAIRS])
def test_ate_cli_equals_evo_ape_a(evo_home, capsys, gt, est):
    printed, stats = _evo_ape(evo_home, gt, est, "-a")
    ours = _ours(capsys, "--gt", str(gt), "--est", str(est))
    rmse_m = float(ours["ate_rmse_cm"]) / 100.0
    assert rmse_m == pytest.approx(stats["rmse"], rel=1e-9)
    assert round(rmse_m, 6) == pytest.approx(printed, abs=1e-12)
    for k in ("mean", "median", "std", "min", "max"):
        assert float(ours[f"ate_{k}_cm"]) / 100.0 == pytest.approx(stats[k], rel=1e-9), k
    assert float(ours["ate_sse_m2"]) == pytest.approx(stats["sse"], rel=1e-9)
    assert ours["align"] == "se3" and int(ours["n"]) > 100


@pytest.mark.skipif(not EVO_APE.is_file(), reason=f"{EVO_APE} not installed")
def test_monocular_keyframes_sim3_plausible_and_differs_from_se3(evo_home, capsys):
    est = EVO / "freiburg1_xyz-ORB_kf_mono.txt"
    sim3 = _ours(capsys, "--gt", str(FR1_GT), "--est", str(est), "--align", "sim3")
    se3 = _ours(capsys, "--gt", str(FR1_GT), "--est", str(est))
    r_sim3, r_se3 = float(sim3["ate_rmse_cm"]), float(se3["ate_rmse_cm"])
    assert int(sim3["n"]) == 32 and sim3["align"] == "sim3"
    assert 0.0 < r_sim3 < 5.0  # a working ORB-SLAM keyframe trajectory on fr1/xyz: around a centimetre
    assert r_sim3 < r_se3 and abs(r_se3 - r_sim3) > 0.1
    _, stats = _evo_ape(evo_home, FR1_GT, est, "-as")
    assert r_sim3 / 100.0 == pytest.approx(stats["rmse"], rel=1e-9)


def test_module_entry_point_runs(evo_home):
    gt, est = PAIRS[0]
    proc = subprocess.run([sys.executable, "-m", "rawslam_exp.eval", "ate", "--gt", str(gt), "--est", str(est),
                           "--align", "none"], capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, "HOME": str(evo_home)})
    assert proc.returncode == 0, proc.stderr
    first = proc.stdout.splitlines()[0]
    assert re.fullmatch(r"ate_rmse_cm: [0-9.eE+-]+", first)
    if EVO_APE.is_file():  # --align none equals evo_ape without -a
        _, stats = _evo_ape(evo_home, gt, est)
        assert float(first.split(": ")[1]) / 100.0 == pytest.approx(stats["rmse"], rel=1e-9)


def test_rawslam_format_via_cli(tmp_path, capsys):
    from rawslam_exp.data.poses import read_tum_trajectory, write_rawslam_groundtruth

    ts, c2w = read_tum_trajectory(FR1_GT)
    write_rawslam_groundtruth(tmp_path / "groundtruth.txt", list(range(len(ts))), ts, c2w)
    tum = _ours(capsys, "--gt", str(FR1_GT), "--est", str(PAIRS[0][1]))
    raw = _ours(capsys, "--gt", str(tmp_path / "groundtruth.txt"), "--gt-format", "rawslam", "--est",
                str(PAIRS[0][1]))
    assert raw["n"] == tum["n"]
    assert float(raw["ate_rmse_cm"]) == pytest.approx(float(tum["ate_rmse_cm"]), rel=1e-6)


@pytest.mark.parametrize("case", ["missing", "malformed_columns", "malformed_value", "empty", "no_overlap"])
def test_bad_input_one_line_error_naming_the_file_exit_2(tmp_path, capsys, case):
    bad = tmp_path / f"{case}.txt"
    lines = FR1_GT.read_text().splitlines()[3:13]
    if case == "malformed_columns":
        bad.write_text("\n".join(lines[:5] + ["1305031098.7 1 2 3"] + lines[5:]) + "\n")
    elif case == "malformed_value":
        bad.write_text("\n".join(lines[:5] + ["1305031098.7 1 2 3 0 0 x 1"] + lines[5:]) + "\n")
    elif case == "empty":
        bad.write_text("# nothing\n")
    elif case == "no_overlap":
        bad = EVO / "fr2_desk_ORB.txt"  # another sequence: no timestamp within 0.01 s
    rc = main(["ate", "--gt", str(FR1_GT), "--est", str(bad)])
    cap = capsys.readouterr()
    assert rc == 2
    assert cap.out == ""
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(bad) in err[0]


def test_bad_arguments_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["ate", "--gt", str(FR1_GT), "--est", str(FR1_GT), "--align", "sim4"])
    assert e.value.code == 2
