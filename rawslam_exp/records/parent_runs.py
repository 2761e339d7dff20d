"""Parent runs: one per configuration (``rawslam.role = config``), created or reused by config hash, and
recomputed from its complete seed children (means over surviving seeds, counts, status)."""
from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any, Mapping

from rawslam_exp.records.mlflow_client import (chunks, clip_text, get_or_create_experiment, quote, search_all_runs,
                                               tracker_for)
from rawslam_exp.records.seed_log import is_complete_record, natural_precision, run_label
from rawslam_exp.records.tags import (TAG_ROLE, TAG_STATUS, TAG_REASON, TAG_HASH, TAG_LPIPS_UNAVAILABLE,
                                      TAG_FAILED_SEEDS, TAG_SUPERSEDED_BY, TAG_NONFINITE, TAG_TRUNCATED, TAG_PARENT,
                                      TAG_DESCRIPTION,
                                      ROLE_SEED, ROLE_CONFIG, STEP_PREFIX, SYSTEM_PREFIX, MAX_PARAMS_TAGS_PER_BATCH,
                                      MAX_METRICS_PER_BATCH, MAX_PARAM_LEN, MAX_TAG_LEN)

#: Seed-only entries a parent does not carry.
_SEED_ONLY_PARAMS = ("seed",)
_SEED_ONLY_TAGS = (TAG_ROLE, TAG_STATUS, TAG_REASON, TAG_LPIPS_UNAVAILABLE, TAG_NONFINITE, TAG_SUPERSEDED_BY,
                   TAG_TRUNCATED, TAG_PARENT, TAG_DESCRIPTION, "mlflow.runName")


def parent_params(params: Mapping[str, Any]) -> dict[str, str]:
    """A seed's params as its configuration's parent carries them (all but ``seed``)."""
    return {str(k): str(v) for k, v in params.items() if k not in _SEED_ONLY_PARAMS}


def parent_tags(tags: Mapping[str, Any]) -> dict[str, str]:
    """A seed's tags as its parent carries them (sweep, code version, scene digest, choices …)."""
    return {str(k): str(v) for k, v in tags.items() if k not in _SEED_ONLY_TAGS}


def get_or_create_parent(uri: str, experiment: str, config_hash: str, params: Mapping[str, Any],
                         tags: Mapping[str, Any], *, retries: int = 3, retry_wait_s: float = 1.0,
                         config_yaml: str | None = None) -> str:
    """The configuration's parent run (``rawslam.role = config``), reused when one with this hash exists
    (the oldest, so concurrent callers converge), else created RUNNING and named ``<method> · <scene>``;
    ``update_parent`` finishes it. ``config_yaml`` (the composed config) becomes its ``config.yaml`` artifact."""
    from mlflow.entities import Param, RunTag

    tr = tracker_for(uri, retries, retry_wait_s)
    exp_id = get_or_create_experiment(tr, experiment)
    clean_tags = {k: clip_text(v, MAX_TAG_LEN)[0] for k, v in parent_tags(tags).items()}
    with tr.locked():
        found = tr.call("search_runs", [exp_id],
                        f"tags.`{TAG_HASH}` = {quote(config_hash)} and tags.`{TAG_ROLE}` = {quote(ROLE_CONFIG)}",
                        max_results=10, order_by=["attributes.start_time ASC"])
        if found:
            run_id = found[0].info.run_id
            refresh = [RunTag(k, v) for k, v in clean_tags.items() if k not in (TAG_ROLE, TAG_HASH, TAG_STATUS)]
            for chunk in chunks(refresh, MAX_PARAMS_TAGS_PER_BATCH):
                tr.call("log_batch", run_id, tags=chunk)
            return run_id
        run = tr.call("create_run", exp_id, run_name=run_label(params),
                      tags={TAG_ROLE: ROLE_CONFIG, TAG_HASH: str(config_hash)})
    run_id = run.info.run_id
    plist = [Param(k, clip_text(v, MAX_PARAM_LEN)[0]) for k, v in sorted(parent_params(params).items())]
    plist = [p for p in plist if p.key != "config_hash"] + [Param("config_hash", str(config_hash))]
    for chunk in chunks(plist, MAX_PARAMS_TAGS_PER_BATCH):
        tr.call("log_batch", run_id, params=chunk)
    tag_list = [RunTag(k, v) for k, v in sorted(clean_tags.items()) if k not in (TAG_ROLE, TAG_HASH)]
    for chunk in chunks(tag_list, MAX_PARAMS_TAGS_PER_BATCH):
        tr.call("log_batch", run_id, tags=chunk)
    if config_yaml is not None:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "config.yaml"
            path.write_text(config_yaml)
            tr.call("log_artifact", run_id, str(path))
    return run_id


def _is_summary_metric(key: str) -> bool:
    return not key.startswith((STEP_PREFIX, SYSTEM_PREFIX))


def update_parent(uri: str, parent_run_id: str, *, retries: int = 3, retry_wait_s: float = 1.0) -> dict:
    """Recompute a parent from its complete seed children and return the summary.

    Complete: terminal (FINISHED or FAILED; KILLED for a seed process that died) and not superseded. One record
    per seed, the latest (older duplicates, e.g. from ``resume=false`` reruns or the rerun of a killed seed, are
    tagged ``rawslam.superseded_by``); a KILLED seed counts as failed. Means over the surviving
    (``rawslam.status = ok``) seeds of every numeric summary metric, ``<metric>_std`` beside each (sample std,
    when two or more survived), ``n_seeds``, ``n_failed``, ``n_ok``; parent ``rawslam.status`` is ``failed``
    only when every seed failed. The parent is set FINISHED, or FAILED when every seed failed (its description
    says why). (MLflow cannot delete a metric: a mean that no longer has a surviving seed keeps its earlier
    value; ``n_ok`` tells.)
    """
    from mlflow.entities import Metric, RunTag

    tr = tracker_for(uri, retries, retry_wait_s)
    parent = tr.call("get_run", parent_run_id)
    children = search_all_runs(tr, [parent.info.experiment_id],
                           f"tags.`{TAG_PARENT}` = {quote(parent_run_id)} and tags.`{TAG_ROLE}` = {quote(ROLE_SEED)} "
                           f"and attributes.status != 'RUNNING'", order_by=["attributes.start_time DESC"])
    children = [r for r in children if is_complete_record(r)]  # interrupted attempts and replaced records drop out
    latest: dict[str, Any] = {}
    for run in children:  # newest first
        seed = run.data.params.get("seed", run.info.run_id)
        if seed not in latest:
            latest[seed] = run
        elif run.data.tags.get(TAG_SUPERSEDED_BY) != latest[seed].info.run_id:
            tr.call("set_tag", run.info.run_id, TAG_SUPERSEDED_BY, latest[seed].info.run_id)

    def seed_key(s):
        return (0, int(s)) if str(s).lstrip("-").isdigit() else (1, str(s))

    ok = {s: r for s, r in latest.items() if r.data.tags.get(TAG_STATUS) == "ok"}
    failed = {s: r for s, r in latest.items() if s not in ok}
    sums: dict[str, list[float]] = {}
    for run in ok.values():
        for key, value in run.data.metrics.items():
            if _is_summary_metric(key) and value is not None and math.isfinite(value):
                sums.setdefault(key, []).append(float(value))
    means = {k: sum(v) / len(v) for k, v in sums.items()}
    # spread across surviving seeds (sample std), beside each mean; one seed has no spread to log
    stds = {f"{k}_std": statistics.stdev(v) for k, v in sums.items() if len(v) > 1}
    summary = {"parent_run_id": parent_run_id, "n_seeds": len(latest), "n_failed": len(failed),
               "n_ok": len(ok), "metrics": means, "std": stds,
               "seeds": {s: latest[s].info.run_id for s in sorted(latest, key=seed_key)},
               "failed_seeds": sorted(failed, key=seed_key), "status": None}
    if not latest:
        return summary
    summary["status"] = "failed" if not ok else "ok"

    now = int(time.time() * 1000)
    metrics = [Metric(k, natural_precision(k, v), now, 0) for k, v in sorted({**means, **stds}.items())]
    metrics += [Metric(k, float(summary[k]), now, 0) for k in ("n_seeds", "n_failed", "n_ok")]
    for chunk in chunks(metrics, MAX_METRICS_PER_BATCH):
        tr.call("log_batch", parent_run_id, metrics=chunk)
    tags = {TAG_STATUS: summary["status"], TAG_FAILED_SEEDS: ",".join(map(str, summary["failed_seeds"]))}
    if not ok:
        reasons = "; ".join(f"seed {s}: {failed[s].data.tags.get(TAG_REASON, 'unknown')}"
                            for s in summary["failed_seeds"])
        tags[TAG_REASON] = clip_text(f"all {len(failed)} seeds failed: {reasons}", MAX_TAG_LEN)[0]
        tags[TAG_DESCRIPTION] = tags[TAG_REASON]
    else:
        for stale in (TAG_REASON, TAG_DESCRIPTION):  # an earlier update saw every seed fail; no longer true
            if stale in parent.data.tags:
                tr.call("delete_tag", parent_run_id, stale)
    lpips = {r.data.tags.get(TAG_LPIPS_UNAVAILABLE) for r in ok.values()}
    if len(lpips) == 1 and None not in lpips:
        tags[TAG_LPIPS_UNAVAILABLE] = lpips.pop()
    tr.call("log_batch", parent_run_id, tags=[RunTag(k, v) for k, v in tags.items()])
    tr.call("set_terminated", parent_run_id, "FAILED" if not ok else "FINISHED")
    return summary
