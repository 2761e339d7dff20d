"""``python -m rawslam_exp.bench kernels --against REV``: another commit's rasterizer kernels against the working
tree's, in one process, on the tracking renders of a real run, with every output compared bit for bit.

Why in one process: on the shared VMs this project is measured on, a run's speed drifts by up to 2× within
minutes (`docs/benchmarks.md`), so `bench slam` runs of two commits one after the other cannot resolve a kernel
change of 5–15 %. Here both versions run the same inputs in alternating order, a few milliseconds apart.

How: a `bench slam` run of ``ours_hdr`` (default size, ``--frames``) keeps the inputs of every ``--every``-th
tracking render (frozen map, pose, camera, constants) under ``.cache/bench_kernels/``. REV's
``rawslam_exp/engine/render/_kernels.py`` is written there as a module of its own (numba caches its kernels beside
it); its kernels must take the working tree's arguments. A child process first runs every case with both
versions, so that all their signatures are in numba's cache: kernels compiled in the process that runs them and
kernels loaded from the cache round differently (``runner.prepare_kernel_cache``), and every run loads them.

Reported for ``project_fwd``, ``raster_fwd``, ``raster_bwd_pose``, ``raster_bwd``, ``project_bwd_pose``,
``project_bwd`` (mapping's, from the full backward's reduced rows) and the whole tracking render
(``fast.forward_arrays`` + the pose-only ``fast.backward_arrays`` with the kernel module switched): each version's
median ms, the median and quartiles of the per-case new/old ratios, and whether every
output equalled the other version's bit for bit (the exit status is 1 when any output differs). The image
gradients of the backward cases are fixed random normals (the kernels' cost does not depend on their values).
"""
from __future__ import annotations

import argparse
import importlib
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rawslam_exp.console import console

REPO = Path(__file__).resolve().parents[2]
KERNELS_PATH = "rawslam_exp/engine/render/_kernels.py"
KERNELS = ("project_fwd", "raster_fwd", "raster_bwd_pose", "raster_bwd", "project_bwd_pose", "project_bwd", "render")


def old_kernels_file(rev: str, cache: Path) -> Path:
    """REV's ``_kernels.py`` as ``cache/kernels_<sha>.py`` (a clear error when git does not know REV)."""
    try:
        sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", f"{rev}^{{commit}}"], check=True,
                             capture_output=True, text=True).stdout.strip()
        text = subprocess.run(["git", "-C", str(REPO), "show", f"{sha}:{KERNELS_PATH}"], check=True,
                              capture_output=True, text=True).stdout
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        detail = getattr(exc, "stderr", "") or str(exc)
        raise SystemExit(f"bench kernels: cannot read {KERNELS_PATH} at {rev!r} from the git repository {REPO}: "
                         f"{detail.strip()}") from None
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"kernels_{sha}.py"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def import_kernels(path: Path):
    """The kernels module at ``path``, imported by name from its folder (numba's cache must find it again)."""
    if str(path.parent) not in sys.path:
        sys.path.insert(0, str(path.parent))
    return importlib.import_module(path.stem)


def capture_states(out: Path, *, scene: str, frames: int, every: int) -> int:
    """Run ``ours_hdr`` (``bench slam``'s default-size run) and save every ``every``-th tracking render's
    inputs as ``out/sNNNNN.npz``; returns how many."""
    from rawslam_exp.bench.slam import measure
    from rawslam_exp.engine.render import fast

    out.mkdir(parents=True, exist_ok=True)
    count = [0, 0]
    forward = fast.FrozenMapRenderer.forward

    def keeping(self, w2c):
        count[0] += 1
        if count[0] % every == 0:
            m, q, s, o, c = self.arrays
            np.savez(out / f"s{count[0]:05d}.npz", m=m, q=q, s=s, o=o, c=c, w=fast._np(w2c, self._dt),
                     cam=self.cam, thr=self.cst[fast.kn.C_THR], W=self.width, H=self.height)
            count[1] += 1
        return forward(self, w2c)

    fast.FrozenMapRenderer.forward = keeping
    try:
        measure("ours_hdr", "default", scene=scene, frames=frames)
    finally:
        fast.FrozenMapRenderer.forward = forward
    return count[1]


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def load_cases(states: Path, new, old) -> list[dict]:
    """Each saved render as the working tree's forward state plus both versions' constants and fixed image
    gradients."""
    from rawslam_exp.engine.render import fast

    cases = []
    for f in sorted(states.glob("s*.npz")):
        z = np.load(f)
        m = z["m"]
        width, height, thr = int(z["W"]), int(z["H"]), float(z["thr"])
        # read-only, as fast._consts and fast._cam_params hand them to the kernels in runs: a writable array is
        # another numba signature, compiled on its own (other code than the runs' would be timed)
        cst_new, cst_old, cam = _read_only(new.make_consts(thr, m.dtype)), _read_only(old.make_consts(thr, m.dtype)), \
            _read_only(z["cam"])
        args = (m, z["q"], z["s"], z["o"], z["c"], z["w"], np.zeros(3, m.dtype), cam)
        *_, st = fast.forward_arrays(*args[:7], args[7], cst_new, width, height)
        rng = np.random.default_rng(0)
        grads = tuple(rng.standard_normal(shape).astype(m.dtype)
                      for shape in ((3, height, width), (height, width), (height, width)))
        pairs = np.empty((st.tile_gids.shape[0], 10), m.dtype)
        new.raster_bwd_pose(st.p2d, st.ext, st.o, st.c, st.tile_offsets, st.tile_gids, width, height, cst_new,
                            st.coords, st.bg, st.T, st.nc, *grads, pairs)
        full_pairs = np.empty_like(pairs)
        new.raster_bwd(st.p2d, st.ext, st.o, st.c, st.tile_offsets, st.tile_gids, width, height, cst_new,
                       st.coords, st.bg, st.T, st.nc, *grads, full_pairs)
        g2d = np.empty((m.shape[0], 10), m.dtype)
        new.reduce_pairs(full_pairs, st.g_offsets, st.g_pairs, g2d)
        cases.append({"file": f.name, "args": args, "st": st, "grads": grads, "pairs": pairs, "g2d": g2d,
                      "cst": {new: cst_new, old: cst_old}, "W": width, "H": height})
    return cases


def run_kernel(mod, name: str, case: dict) -> list[np.ndarray]:
    """One call of ``mod``'s kernel ``name`` (or the whole tracking render) on ``case``; returns its outputs."""
    import numba

    from rawslam_exp.engine.render import fast

    st, cst, width, height = case["st"], case["cst"][mod], case["W"], case["H"]
    dt, n = st.p2d.dtype, st.m.shape[0]
    if name == "project_fwd":
        out = [np.empty((n, 7), dt), np.empty((n, 4), np.int32), np.empty(n, np.bool_), np.empty((n, 2), dt)]
        mod.project_fwd(st.m, st.q, st.s, st.o, st.w, st.cam, width, height, cst, *out)
        return out
    if name == "raster_fwd":
        out = [np.empty((3, height, width), dt), *(np.empty((height, width), dt) for _ in range(3)),
               np.empty((height, width), np.int32)]
        with numba.parallel_chunksize(fast._TILE_CHUNK):
            mod.raster_fwd(st.p2d, st.ext, st.o, st.c, st.tile_offsets, st.tile_gids, width, height, cst,
                           st.coords, st.bg, *out)
        return out
    if name in ("raster_bwd_pose", "raster_bwd"):
        pairs = np.empty((st.tile_gids.shape[0], 10), dt)
        with numba.parallel_chunksize(fast._TILE_CHUNK):
            getattr(mod, name)(st.p2d, st.ext, st.o, st.c, st.tile_offsets, st.tile_gids, width, height, cst,
                               st.coords, st.bg, st.T, st.nc, *case["grads"], pairs)
        if name == "raster_bwd_pose":
            pairs[:, 5:9] = 0                         # not written by the pose-only kernel
        return [pairs]
    if name == "project_bwd_pose":
        g2d, rows = np.empty((n, 10), dt), np.empty((n, 12), dt)
        sums = np.empty((mod.pose_chunks(n), 12), np.float64)
        mod.project_bwd_pose(st.m, st.q, st.s, st.w, st.cam, st.visible, cst, case["pairs"], st.g_offsets,
                             st.g_pairs, g2d, rows, sums)
        return [g2d, rows, sums]
    if name == "project_bwd":
        outs = [np.empty((n, 3), dt), np.empty((n, 4), dt), np.empty((n, 3), dt), np.empty((n, 12), dt),
                np.empty((mod.pose_chunks(n), 12), np.float64)]
        mod.project_bwd(st.m, st.q, st.s, st.w, st.cam, st.visible, cst, case["g2d"], *outs)
        return outs
    kernels = fast.kn
    fast.kn = mod
    try:
        a = case["args"]
        color, depth, alpha, _, rs = fast.forward_arrays(*a[:7], a[7], cst, width, height)
        g_w2c = fast.backward_arrays(rs, *case["grads"], full=False)[0]
    finally:
        fast.kn = kernels
    return [color, depth, alpha, g_w2c]


def _prime(old_path: str, states: str) -> None:
    """Child process: every case once with both versions, so that numba's cache holds all their signatures."""
    from rawslam_exp.engine.render import _kernels as new

    old = import_kernels(Path(old_path))
    for case in load_cases(Path(states), new, old):
        for name in KERNELS:
            run_kernel(old, name, case)
            run_kernel(new, name, case)


def compare(new, old, cases: list[dict], rounds: int, calls: int) -> dict:
    """Bit-for-bit check, then ``rounds`` × cases alternating pairs of ``calls``-call medians per kernel."""
    equal = {name: all(np.array_equal(x, y, equal_nan=True)
                       for case in cases for x, y in zip(run_kernel(old, name, case), run_kernel(new, name, case)))
             for name in KERNELS}
    ms = {name: {"old": [], "new": []} for name in KERNELS}
    for rnd in range(rounds):
        for i, case in enumerate(cases):
            for name in KERNELS:
                order = (("old", old), ("new", new)) if (rnd + i) % 2 == 0 else (("new", new), ("old", old))
                for label, mod in order:
                    ts = []
                    for _ in range(calls):
                        t0 = time.perf_counter()
                        run_kernel(mod, name, case)
                        ts.append(time.perf_counter() - t0)
                    ms[name][label].append(1e3 * statistics.median(ts))
    result = {}
    for name in KERNELS:
        ratios = [b / a for a, b in zip(ms[name]["old"], ms[name]["new"])]
        q1, q3 = np.percentile(ratios, [25, 75])
        result[name] = {"old_ms": statistics.median(ms[name]["old"]), "new_ms": statistics.median(ms[name]["new"]),
                        "ratio_median": statistics.median(ratios), "ratio_q1": float(q1), "ratio_q3": float(q3),
                        "pairs": len(ratios), "bit_exact": bool(equal[name])}
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rawslam_exp.bench kernels", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", required=True, help="git revision whose _kernels.py is the 'old' version")
    ap.add_argument("--scene", default="synthetic/standard")
    ap.add_argument("--frames", type=int, default=60, help="frames of the ours_hdr run the states come from")
    ap.add_argument("--every", type=int, default=150, help="keep every N-th tracking render (default 150)")
    ap.add_argument("--rounds", type=int, default=8, help="alternating rounds over all states (default 8)")
    ap.add_argument("--calls", type=int, default=10, help="calls per timing, their median taken (default 10)")
    ap.add_argument("--cache", default=str(REPO / ".cache" / "bench_kernels"))
    ap.add_argument("--json", help="write the results as JSON here")
    args = ap.parse_args(argv)
    if args.frames < 1 or args.every < 1 or args.rounds < 1 or args.calls < 1:
        ap.error("--frames, --every, --rounds and --calls must be at least 1")
    cache = Path(args.cache)
    old_path = old_kernels_file(args.against, cache)
    states = cache / f"states_{args.scene.replace('/', '_')}_{args.frames}f_every{args.every}"
    if not any(states.glob("s*.npz")):
        n = capture_states(states, scene=args.scene, frames=args.frames, every=args.every)
        if n == 0:
            ap.error(f"no tracking render kept: {args.frames} frames have fewer than {args.every} renders")
    from rawslam_exp.threads import spawn_context

    proc = spawn_context().Process(target=_prime, args=(str(old_path), str(states)), name="bench-kernels-prime")
    proc.start()
    proc.join()
    if proc.exitcode != 0:
        raise SystemExit(f"bench kernels: the child that loads both versions' kernels failed (exit {proc.exitcode}); "
                         f"do {args.against}'s kernels take the working tree's arguments?")
    from rawslam_exp.engine.render import _kernels as new

    old = import_kernels(old_path)
    cases = load_cases(states, new, old)
    result = compare(new, old, cases, args.rounds, args.calls)
    console.print(f"old: {args.against} ({old_path.stem}), new: the working tree; {len(cases)} tracking renders of "
                  f"ours_hdr on {args.scene}, {args.rounds} alternating rounds, median of {args.calls} calls each")
    for name, r in result.items():
        console.print(f"  {name:17s} old {r['old_ms']:.3f} ms  new {r['new_ms']:.3f} ms  new/old {r['ratio_median']:.3f} "
                      f"(quartiles {r['ratio_q1']:.3f}-{r['ratio_q3']:.3f})  "
                      f"{'bit for bit' if r['bit_exact'] else 'OUTPUTS DIFFER'}")
    if args.json:
        from rawslam_exp.bench.slam import threads_info

        with open(args.json, "w") as fh:
            json.dump({"against": args.against, "old_module": old_path.stem, "scene": args.scene,
                       "frames": args.frames, "every": args.every, "states": len(cases), "rounds": args.rounds,
                       "calls": args.calls, **threads_info(), "kernels": result}, fh, indent=2)
    return 0 if all(r["bit_exact"] for r in result.values()) else 1
