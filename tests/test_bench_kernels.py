"""``bench kernels``: the bit-for-bit comparison and the per-kernel timing on saved tracking renders, and the error
for a revision git does not know."""
import numpy as np
import pytest

from rawslam_exp.bench import kernels as bk
from rawslam_exp.engine.render import _kernels as kn


def _save_states(folder, n_states=2):
    import torch

    from rawslam_exp.bench.raster import make_scene
    from rawslam_exp.engine.render import fast

    folder.mkdir()
    for i in range(n_states):
        *inputs, K = make_scene(400, 64, 48, torch.float32, seed=i)
        m, q, s, o, c = fast.numpy_inputs(*inputs[:5], np.float32)
        np.savez(folder / f"s{i:05d}.npz", m=m, q=q, s=s, o=o, c=c, w=inputs[5].numpy().astype(np.float32),
                 cam=fast._cam_params(K, 64, 48, torch.float32), thr=np.float32(1 / 255), W=64, H=48)


class _Perturbed:
    """The kernels module with raster_fwd's colour output nudged: a version that differs."""

    def __init__(self):
        for k, v in vars(kn).items():
            if not k.startswith("__") and k != "raster_fwd":
                setattr(self, k, v)

    def raster_fwd(self, *args):
        kn.raster_fwd(*args)
        args[11][0, 0, 0] += 1e-3


def test_compare_finds_equal_versions_equal_and_a_changed_kernel_changed(tmp_path):
    _save_states(tmp_path / "states")
    cases = bk.load_cases(tmp_path / "states", kn, kn)
    assert len(cases) == 2
    same = bk.compare(kn, kn, cases, rounds=1, calls=1)
    assert set(same) == set(bk.KERNELS)
    assert all(r["bit_exact"] for r in same.values())
    assert all(r["pairs"] == 2 and r["old_ms"] > 0 and r["new_ms"] > 0 for r in same.values())
    other = _Perturbed()
    cases = bk.load_cases(tmp_path / "states", kn, other)
    diff = bk.compare(kn, other, cases, rounds=1, calls=1)
    assert not diff["raster_fwd"]["bit_exact"] and not diff["render"]["bit_exact"]   # the render composites too
    assert all(diff[k]["bit_exact"] for k in ("project_fwd", "raster_bwd_pose", "raster_bwd", "project_bwd_pose",
                                              "project_bwd"))


def test_unknown_revision_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit, match=r"_kernels.py at 'no-such-rev-xyz'"):
        bk.old_kernels_file("no-such-rev-xyz", tmp_path)


def test_old_kernels_file_is_the_revisions_file(tmp_path):
    import subprocess

    path = bk.old_kernels_file("HEAD", tmp_path)
    want = subprocess.run(["git", "-C", str(bk.REPO), "show", f"HEAD:{bk.KERNELS_PATH}"], check=True,
                          capture_output=True, text=True).stdout
    assert path.parent == tmp_path and path.name.startswith("kernels_") and path.read_text() == want


def test_the_kernels_are_timed_with_the_signatures_runs_use(tmp_path):
    """A writable constants or camera array is another numba signature, compiled on its own: the benchmark would
    time other code than the runs' (which get them read-only from ``fast._consts`` and ``fast._cam_params``)."""
    import numba
    import torch

    from rawslam_exp.bench.raster import make_scene
    from rawslam_exp.engine.render import fast

    _save_states(tmp_path / "states", n_states=1)
    case = bk.load_cases(tmp_path / "states", kn, kn)[0]
    *_, K = make_scene(400, 64, 48, torch.float32, seed=0)
    run_types = (numba.typeof(fast._consts(1 / 255, np.float32)), numba.typeof(fast._cam_params(K, 64, 48,
                                                                                                  torch.float32)))
    assert (numba.typeof(case["cst"][kn]), numba.typeof(case["st"].cam)) == run_types
