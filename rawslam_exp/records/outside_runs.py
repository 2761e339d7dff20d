"""Outside runs: a trajectory from a system outside this framework recorded as a seed run in the contract's
form (``python -m rawslam_exp.sync log``)."""
from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any, Iterable, Mapping

from rawslam_exp.records import rundir
from rawslam_exp.records.hashing import code_version as _code_version
from rawslam_exp.records.hashing import params_hash
from rawslam_exp.records.mlflow_client import Tracker, normalize_uri
from rawslam_exp.records.parent_runs import get_or_create_parent, update_parent
from rawslam_exp.records.seed_log import log_seed_dir
from rawslam_exp.records.tags import (TAG_ROLE, TAG_STATUS, TAG_HASH, TAG_SWEEP, TAG_CODE, TAG_SCENE_DIGEST,
                                      TAG_SOURCE, ROLE_SEED)

#: Params an outside run must be given (the rest of CONTRACT_PARAMS is filled in).
OUTSIDE_REQUIRED = ("dataset", "bitdepth", "loss", "param", "weighting", "ssim_term")


def log_outside_run(est_path: str | Path, *, uri: str, experiment: str, scene: str, backbone: str,
                    params: Mapping[str, Any], gt_path: str | Path | None = None,
                    metrics: Mapping[str, float] | None = None, seed: int = 0, status: str = "ok",
                    reason: str | None = None, sweep: str = "adhoc", scene_digest: str = "unknown",
                    code_version: str | None = None, tags: Mapping[str, Any] | None = None,
                    extra_files: Iterable[str | Path] = (), run_dir: str | Path | None = None,
                    out_root: str | Path = "outputs/outside", parent: bool = True,
                    retries: int = 3, retry_wait_s: float = 1.0) -> str:
    """Record an outside trajectory (files + a ready metrics dict) as a seed run in the contract's form.

    ``params`` must hold ``OUTSIDE_REQUIRED`` (``method`` defaults to ``custom``); ``backbone``, ``scene`` and
    ``seed`` come from the arguments. The seed dir is written first (``run_dir``, default
    ``<out_root>/<backbone>-<scene>-<hash>/seed_<s>``), so a server that is down loses nothing:
    ``TrackingUnavailable`` names the dir to sync. ``est_path`` / ``gt_path`` are copied as
    ``traj_est.txt`` / ``traj_gt.txt`` (pass TUM files; the eval CLI converts other formats). With
    ``parent``, the configuration's parent run is created or reused and its means recomputed.
    """
    est_path = Path(est_path)
    if not est_path.is_file():
        raise FileNotFoundError(f"{est_path}: estimated trajectory not found")
    if gt_path is not None and not Path(gt_path).is_file():
        raise FileNotFoundError(f"{gt_path}: ground-truth trajectory not found")
    missing = [k for k in OUTSIDE_REQUIRED if k not in params]
    if missing:
        raise ValueError(f"log_outside_run: params {missing} missing; the report builders select runs by "
                         f"{list(OUTSIDE_REQUIRED)} (e.g. dataset=tum bitdepth=8 loss=l1 param=linear "
                         f"weighting=none ssim_term=false)")
    if status not in ("ok", "failed"):
        raise ValueError(f"log_outside_run: status: expected 'ok' or 'failed', got {status!r}")
    plain = {k: str(v).lower() if isinstance(v, bool) else str(v) for k, v in params.items()}
    plain.update(backbone=str(backbone), scene=str(scene))
    plain.setdefault("method", "custom")
    version = code_version if code_version is not None else _code_version()
    chash = params_hash(plain, scene_digest=scene_digest, code_version=version)
    plain.update(seed=str(int(seed)), config_hash=chash)

    uri = normalize_uri(uri)
    if run_dir is None:
        run_dir = Path(out_root) / f"{backbone}-{scene}-{chash}" / f"seed_{int(seed)}"
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(est_path, run_dir / "traj_est.txt")
    if gt_path is not None:
        shutil.copyfile(gt_path, run_dir / "traj_gt.txt")
    for extra in extra_files:
        extra = Path(extra)
        shutil.copyfile(extra, run_dir / extra.name)
    all_tags = {**{str(k): str(v) for k, v in (tags or {}).items()},
                TAG_ROLE: ROLE_SEED, TAG_STATUS: status, TAG_HASH: chash, TAG_SWEEP: sweep,
                TAG_CODE: version, TAG_SCENE_DIGEST: scene_digest, TAG_SOURCE: "outside",
                "rawslam.est_file": str(est_path.resolve())}
    rundir.write_json(run_dir, rundir.PARAMS_FILE, plain)
    rundir.write_json(run_dir, rundir.TAGS_FILE, all_tags)
    rundir.write_json(run_dir, rundir.METRICS_FILE, {k: float(v) for k, v in (metrics or {}).items()})
    now = rundir.utc_now()
    rundir.write_status(run_dir, status=status, reason=reason if status == "failed" else None,
                        seed=int(seed), config_hash=chash, mlflow_run_id=None, mlflow_uri=uri,
                        experiment=experiment, parent_key=chash, started=now, finished=now)
    parent_id = None
    if parent:
        tr = Tracker(uri, retries=retries, retry_wait_s=retry_wait_s, run_dir=run_dir)
        parent_id = get_or_create_parent(tr, experiment, chash, plain, all_tags)
    run_id = log_seed_dir(run_dir, uri=uri, experiment=experiment, parent_run_id=parent_id,
                          retries=retries, retry_wait_s=retry_wait_s)
    if parent_id:
        update_parent(uri, parent_id, retries=retries, retry_wait_s=retry_wait_s)
    return run_id
