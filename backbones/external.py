"""``backbone=external`` (and presets on it such as ``backbone=droid_w``): an outside SLAM system run as a
subprocess, recorded like any in-repo backbone.

Offline by nature: the outside system reads the whole scene folder itself, so ``process(frame)`` only
collects what the result needs (index, timestamp, frame id, frame 0's pose) and the subprocess runs once, in
``result`` (after the last frame). Its wall time is the run's tracking time (mapping 0): FPS is the whole
system's throughput, start-up included.

The command is ``backbone.command``, a template split like a shell line (``shlex``) with these placeholders
filled per token (so paths with spaces stay one argument; no shell is involved):

``{python} {script} {checkout} {scene_dir} {stream} {stream_dir} {out_dir} {bitdepth} {seed} {width}
{height} {n_frames} {dataset} {scene}`` plus every key of ``backbone.vars``.

- ``scene_dir``: ``backbone.scene_dir`` if set, else the folder of ``cfg.scene`` resolved as the loader does
  (``rawslam_exp.data.scene.open_source``; the backbone interface hands over frames, not paths).
- ``stream``: ``rgb`` for TUM, else ``hdr`` (16-bit) or ``ldr`` (8-bit); ``backbone.stream`` overrides it.
- ``width``/``height``: the stream's grid (the outside system may run at its own resolution).

Read back from ``out_dir`` (``backbone.out_dir``, or a fresh temporary folder, removed after a success unless
``backbone.keep_out_dir``; kept and named in the message after a failure):

- ``backbone.trajectory`` — TUM format (``timestamp tx ty tz qx qy qz qw``, camera-to-world, seconds on the
  scene's clock: TUM rgb timestamps, RawSLAM ``timestamp_ms / 1000``). Each stream frame takes the pose with
  the nearest timestamp within ``backbone.match_tolerance_s``; frames without one are missing, and a run
  that misses frames ends as an early termination naming the count. With ``backbone.anchor_first`` the
  trajectory is moved rigidly so its first matched pose equals that frame's GT pose, as the in-repo backbones
  anchor frame 0 (ATE aligns anyway; figures become comparable).
- ``backbone.keyframes`` (optional): one timestamp per line, matched the same way; absent → no keyframes
  (``ate_rmse_kf_cm`` absent, with the reason).
- renders (optional): ``backbone.render_color`` / ``backbone.render_depth`` templates with ``{frame_id}``,
  colour PNG 8- or 16-bit (normalised by its dtype's maximum, so linear when the system renders linear),
  depth PNG uint16 / ``backbone.render_depth_scale`` metres (default: the scene's own depth scale), both
  downsampled to the stream's grid as the loader does. Evaluation scores colour and depth together, so a
  frame counts only when both files exist.

A non-zero exit, a timeout (``backbone.timeout_s``; the process group is killed) or a missing trajectory
raise :class:`ExternalSystemError` naming the command, exit code and the tail of stderr; the runner records
the seed as failed with that message. ``backbone.requires_checkout`` (droid_w) makes an unset or missing
``backbone.checkout`` fail at construction, saying how to configure it.
"""
from __future__ import annotations

import os
import shlex
import shutil
import signal
import string
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterable

import cv2
import numpy as np
from omegaconf import OmegaConf

from backbones import Backbone, BackboneResult
from rawslam_exp.data.frame import Frame
from rawslam_exp.data.poses import nearest_timestamps, read_tum_trajectory

STDERR_TAIL = 2000  # characters of the outside system's stderr quoted in a failure message


class ExternalSystemError(RuntimeError):
    """The outside system failed (exit code, timeout, missing or unusable output)."""


def match_timestamps(query: np.ndarray, ref: np.ndarray, tol: float) -> np.ndarray:
    """For each query timestamp the index of the nearest ``ref`` timestamp within ``tol`` s, else -1."""
    idx, dist = nearest_timestamps(query, ref)
    return np.where(dist <= tol, idx, -1)


def read_render(color_path: Path, depth_path: Path, width: int, height: int, depth_scale: float
                ) -> dict[str, np.ndarray]:
    """Colour PNG (8/16-bit, normalised by its dtype's maximum) and depth PNG (uint16 / scale) on the grid."""
    img = cv2.imread(str(color_path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ExternalSystemError(f"external render {color_path}: not a readable image")
    if img.dtype not in (np.uint8, np.uint16):
        raise ExternalSystemError(f"external render {color_path}: expected an 8- or 16-bit PNG, got {img.dtype}")
    scale = 255.0 if img.dtype == np.uint8 else 65535.0
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    rgb = cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2RGB).astype(np.float32) / scale
    depth = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
    if depth is None or depth.ndim != 2:
        raise ExternalSystemError(f"external render depth {depth_path}: expected a single-channel PNG")
    depth = depth.astype(np.float32) / float(depth_scale)
    # the loader's own downsampling, so a render at the input resolution is compared like for like
    from rawslam_exp.data.scene import resize_depth, resize_image

    rgb = resize_image(rgb, width, height)
    depth = resize_depth(depth, width, height)
    return {"color": np.ascontiguousarray(rgb.transpose(2, 0, 1)), "depth": depth}


def _tail(path: Path, n: int = STDERR_TAIL) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return text[-n:].strip()


class ExternalBackbone(Backbone):
    name = "external"
    renders_map = False  # set per run: True once the outside system's renders were read

    def __init__(self, cfg, scene_info, seed):
        super().__init__(cfg, scene_info, seed)
        self.b = cfg.backbone
        self.system = str(self.b.name)
        self.checkout = self._checkout()
        if not str(self.b.command or "").strip():
            raise ExternalSystemError(f"backbone.command is empty: {self.system} needs a command template "
                                      f"(see conf/backbone/external.yaml)")
        self._indices: list[int] = []
        self._timestamps: list[float] = []
        self._frame_ids: list[str] = []
        self._first_c2w: dict[int, np.ndarray] = {}
        self._log: list[dict[str, Any]] = []
        self.command: list[str] | None = None

    def _checkout(self) -> Path | None:
        co = self.b.checkout
        if co in (None, ""):
            if bool(self.b.requires_checkout):
                raise ExternalSystemError(
                    f"backbone={self.system} runs an outside {self.system} checkout, but backbone.checkout is not "
                    f"set: clone it and pass backbone.checkout=/path/to/{self.system.upper().replace('_', '-')}")
            return None
        path = Path(str(co)).expanduser()
        if not path.is_dir():
            raise ExternalSystemError(f"backbone.checkout={co}: no such directory (backbone={self.system} "
                                      f"expects its checkout there)")
        return path.resolve()

    # --- placeholders ----------------------------------------------------------------------------------
    def scene_dir(self) -> Path:
        if self.b.scene_dir:
            return Path(str(self.b.scene_dir)).expanduser().resolve()
        from rawslam_exp.data.scene import open_source  # read-only: resolves the folder as the loader does

        return Path(open_source(self.cfg.scene).path).resolve()

    def depth_scale(self) -> float:
        """Render depth PNG units per metre: ``backbone.render_depth_scale``, else the scene's own (a system
        that writes depth like its input is read correctly): RawSLAM ``my_dataset.yaml``, TUM 5000."""
        if self.b.render_depth_scale is not None:
            return float(self.b.render_depth_scale)
        from rawslam_exp.data.rawslam import read_dataset_yaml
        from rawslam_exp.data.tum import DEPTH_FACTOR

        meta = self.scene_dir() / "my_dataset.yaml"
        return float(read_dataset_yaml(meta)["depth_scale"]) if meta.is_file() else DEPTH_FACTOR

    def stream(self) -> str:
        if self.b.stream:
            return str(self.b.stream)
        if self.scene_info.dataset == "tum":
            return "rgb"
        return "hdr" if int(self.scene_info.bitdepth) == 16 else "ldr"

    def placeholders(self, out_dir: Path) -> dict[str, str]:
        scene_dir = self.scene_dir()
        values = {
            "python": str(self.b.python or sys.executable),
            "script": str(self.b.script or ""),
            "checkout": str(self.checkout or ""),
            "scene_dir": str(scene_dir),
            "stream": self.stream(),
            "stream_dir": str(scene_dir / self.stream()),
            "out_dir": str(out_dir),
            "bitdepth": str(int(self.scene_info.bitdepth)),
            "seed": str(int(self.seed)),
            "width": str(int(self.scene_info.width)),
            "height": str(int(self.scene_info.height)),
            "n_frames": str(int(self.scene_info.n_frames)),
            "dataset": str(self.scene_info.dataset),
            "scene": str(self.scene_info.name),
        }
        extra = OmegaConf.to_container(self.b.vars, resolve=True) if self.b.vars is not None else {}
        values.update({str(k): str(v) for k, v in extra.items()})
        return values

    def build_command(self, out_dir: Path) -> list[str]:
        values = self.placeholders(out_dir)
        template = str(self.b.command)
        for _, field, _, _ in string.Formatter().parse(template):
            if field is not None and field not in values:
                raise ExternalSystemError(f"backbone.command: unknown placeholder {{{field}}} in {template!r}; "
                                          f"available: {', '.join(sorted(values))} (add more under backbone.vars)")
        return [tok.format(**values) for tok in shlex.split(template)]

    # --- the interface ----------------------------------------------------------------------------------
    def process(self, frame: Frame) -> dict[str, Any]:
        # Offline adapter: frames are only collected (no images kept); the outside system runs in result().
        if not self._indices:
            self._first_c2w[frame.index] = frame.pose_c2w.detach().cpu().numpy().astype(np.float64)
        self._indices.append(frame.index)
        self._timestamps.append(float(frame.timestamp))
        self._frame_ids.append(str(frame.frame_id))
        row = {"frame": frame.index, "n_gaussians": 0, "ms": 0.0}
        self._log.append(row)
        return row

    def run_system(self, out_dir: Path) -> float:
        """Run the command; returns its wall time. Raises ExternalSystemError on timeout or non-zero exit."""
        cmd = self.build_command(out_dir)
        self.command = cmd
        shown = shlex.join(cmd)
        stdout_p, stderr_p = out_dir / "external_stdout.txt", out_dir / "external_stderr.txt"
        env = {**os.environ, **{str(k): str(v) for k, v in (self.b.env or {}).items()}}
        t0 = time.perf_counter()
        with open(stdout_p, "wb") as out, open(stderr_p, "wb") as err:
            try:
                proc = subprocess.Popen(cmd, stdout=out, stderr=err, cwd=str(self.checkout) if self.checkout else None,
                                        env=env, start_new_session=True)  # own group: a timeout kills all of it
            except OSError as exc:
                raise ExternalSystemError(f"backbone={self.system}: cannot start {shown}: {exc}") from None
            try:
                code = proc.wait(timeout=float(self.b.timeout_s))
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                raise ExternalSystemError(
                    f"backbone={self.system}: timed out after {float(self.b.timeout_s):g} s "
                    f"(backbone.timeout_s): {shown}; outputs kept in {out_dir}; stderr tail:\n{_tail(stderr_p)}"
                ) from None
        wall = time.perf_counter() - t0
        if code != 0:
            raise ExternalSystemError(f"backbone={self.system}: exit code {code} from {shown}; outputs kept in "
                                      f"{out_dir}; stderr tail:\n{_tail(stderr_p)}")
        return wall

    def _out_dir(self) -> tuple[Path, bool]:
        if self.b.out_dir:
            path = Path(str(self.b.out_dir)).expanduser().resolve()
            path.mkdir(parents=True, exist_ok=True)
            return path, False
        return Path(tempfile.mkdtemp(prefix=f"rawslam_{self.system}_")).resolve(), True

    def result(self, render_indices: Iterable[int] | Callable = ()) -> BackboneResult:
        out_dir, temporary = self._out_dir()
        wall = self.run_system(out_dir)
        try:
            res = self._read_outputs(out_dir, render_indices, wall)
        except ExternalSystemError as exc:
            raise ExternalSystemError(f"{exc} (command: {shlex.join(self.command or [])}; outputs kept in "
                                      f"{out_dir})") from None
        if temporary and not bool(self.b.keep_out_dir):
            shutil.rmtree(out_dir, ignore_errors=True)
        else:
            res.extra["out_dir"] = str(out_dir)
        return res

    def _read_outputs(self, out_dir: Path, render_indices, wall: float) -> BackboneResult:
        traj_path = out_dir / str(self.b.trajectory)
        if not traj_path.is_file():
            raise ExternalSystemError(f"backbone={self.system}: no trajectory at {traj_path} (backbone.trajectory="
                                      f"{self.b.trajectory}); stderr tail:\n{_tail(out_dir / 'external_stderr.txt')}")
        try:
            ts, c2w = read_tum_trajectory(traj_path)
        except ValueError as exc:
            raise ExternalSystemError(f"backbone={self.system}: unreadable trajectory: {exc}") from None
        tol = float(self.b.match_tolerance_s)
        pick = match_timestamps(np.asarray(self._timestamps), ts, tol)
        rows = np.flatnonzero(pick >= 0)
        if len(rows) == 0:
            raise ExternalSystemError(f"backbone={self.system}: no pose in {traj_path} lies within {tol:g} s of a "
                                      f"stream frame (backbone.match_tolerance_s); timestamps must be seconds on "
                                      f"the scene's clock")
        est = c2w[pick[rows]]
        indices = [self._indices[r] for r in rows]
        if bool(self.b.anchor_first) and self._indices[0] in self._first_c2w and rows[0] == 0:
            est = self._first_c2w[self._indices[0]] @ np.linalg.inv(est[0]) @ est
        keyframes = self._read_keyframes(out_dir, tol)
        renders = self._read_renders(out_dir, indices, keyframes, render_indices)
        self.renders_map = bool(renders)
        # a row per matched frame, so the per-frame log matches the trajectory
        log = [dict(self._log[r], ms=wall * 1e3 / len(self._indices)) for r in rows]
        missing = len(self._indices) - len(rows)
        early = (f"backbone={self.system}: {missing} of {len(self._indices)} frames have no pose within {tol:g} s "
                 f"in {traj_path.name}") if missing else None
        return BackboneResult(est_c2w=est, frame_indices=indices, keyframes=keyframes, renders=renders,
                              n_gaussians=0, tracking_s=wall, mapping_s=0.0, frame_log=log, early_stop_reason=early,
                              extra={"system": self.system, "command": shlex.join(self.command or []),
                                     "wall_s": wall})

    def _read_keyframes(self, out_dir: Path, tol: float) -> list[int]:
        if not self.b.keyframes:
            return []
        path = out_dir / str(self.b.keyframes)
        if not path.is_file():
            return []
        vals = []
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            try:
                vals.append(float(line.split()[0]))
            except ValueError:
                raise ExternalSystemError(f"{path}:{lineno}: expected a timestamp, got {line!r}") from None
        pick = match_timestamps(np.asarray(vals), np.asarray(self._timestamps), tol)
        return sorted({self._indices[p] for p in pick if p >= 0})

    def _read_renders(self, out_dir: Path, indices: list[int], keyframes: list[int], render_indices
                      ) -> dict[int, dict[str, np.ndarray]]:
        if not self.b.render_color or not self.b.render_depth:
            return {}
        wanted = render_indices(keyframes) if callable(render_indices) else render_indices
        have = set(indices)
        pos = {idx: k for k, idx in enumerate(self._indices)}
        out = {}
        scale = self.depth_scale()
        for i in wanted:
            if i not in have or i not in pos:
                continue
            fid = self._frame_ids[pos[i]]
            cp = out_dir / str(self.b.render_color).format(frame_id=fid)
            dp = out_dir / str(self.b.render_depth).format(frame_id=fid)
            if cp.is_file() and dp.is_file():
                out[int(i)] = read_render(cp, dp, int(self.scene_info.width), int(self.scene_info.height),
                                          scale)
        return out
