"""Whole job dirs logged after the fact (``python -m rawslam_exp.sync``, or an orchestrator that logs at the
end): seed dirs grouped by configuration, each group under its parent, one wait per unreachable store."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

from rawslam_exp.records import rundir
from rawslam_exp.records.mlflow_client import RecordError, Tracker, TrackingUnavailable, normalize_uri, sync_hint
from rawslam_exp.records.parent_runs import get_or_create_parent, update_parent
from rawslam_exp.records.seed_log import log_seed_dir, seed_params

def _skip_note(uri: str) -> str:
    return f"MLflow tracking at {uri} unreachable (not retried again in this pass)"


def log_job_seeds(seed_dirs: Iterable[str | Path], *, uri: str | None = None, experiment: str | None = None,
                  retries: int = 3, retry_wait_s: float = 1.0,
                  report: Callable[[Path, str, str], None] | None = None) -> dict[Path, str]:
    """Log seed dirs of one configuration under their parent, then update the parent.

    ``report(seed_dir, outcome, detail)`` is called per dir with outcome ``logged`` / ``already logged`` /
    ``skipped`` / ``failed``. Returns ``{seed_dir: outcome}``. Never raises for one bad dir.
    """
    outcomes: dict[Path, str] = {}
    groups: dict[tuple, list[tuple[Path, dict]]] = {}
    note = report or (lambda *_: None)
    for d in map(Path, seed_dirs):
        try:
            st = rundir.read_status(d)
        except (OSError, ValueError) as exc:
            outcomes[d] = "failed"
            note(d, "failed", str(exc))
            continue
        if st["status"] == "running":
            outcomes[d] = "skipped"
            note(d, "skipped", "status running (live or interrupted; a resumed sweep reruns it)")
            continue
        d_uri, d_exp = uri or st.get("mlflow_uri"), experiment or st.get("experiment")
        if not d_uri or not d_exp:
            outcomes[d] = "failed"
            note(d, "failed", "no mlflow_uri/experiment in status.json; pass --uri/--experiment")
            continue
        key = (normalize_uri(d_uri), d_exp, st.get("parent_key") or st.get("config_hash"))
        groups.setdefault(key, []).append((d, st))

    unreachable: dict[str, str] = {}  # one wait per dead URI, not one per job
    for (g_uri, g_exp, g_hash), members in groups.items():
        if g_uri in unreachable:
            for d, _ in members:
                outcomes[d] = "failed"
                note(d, "failed", f"{unreachable[g_uri]}; {sync_hint(d)}")
            continue
        tr = Tracker(g_uri, retries=retries, retry_wait_s=retry_wait_s)
        parent_id = None
        try:
            if g_hash:
                first = members[0][0]
                params = seed_params(members[0][1], rundir.read_json(first, rundir.PARAMS_FILE, default={}))
                tags = rundir.read_json(first, rundir.TAGS_FILE, default={})
                parent_id = get_or_create_parent(tr, g_exp, g_hash, params, tags)
        except RecordError as exc:
            if isinstance(exc, TrackingUnavailable):
                unreachable[g_uri] = _skip_note(g_uri)
            for d, _ in members:
                outcomes[d] = "failed"
                note(d, "failed", f"parent run: {exc}; {sync_hint(d)}")
            continue
        any_logged = False
        for d, st in members:
            if g_uri in unreachable:
                outcomes[d] = "failed"
                note(d, "failed", f"{unreachable[g_uri]}; {sync_hint(d)}")
                continue
            before = st.get("mlflow_run_id")
            try:
                run_id = log_seed_dir(d, uri=g_uri, experiment=g_exp, parent_run_id=parent_id,
                                      retries=retries, retry_wait_s=retry_wait_s)
            except RecordError as exc:
                outcomes[d] = "failed"
                note(d, "failed", str(exc))
                if isinstance(exc, TrackingUnavailable):
                    unreachable[g_uri] = _skip_note(g_uri)
                continue
            any_logged = True
            outcome = "already logged" if run_id == before else "logged"
            outcomes[d] = outcome
            note(d, outcome, f"run {run_id} at {g_uri} ({g_exp})")
        if parent_id and any_logged:
            try:
                update_parent(tr, parent_id)
            except RecordError as exc:
                for d, _ in members:
                    note(d, "failed", f"parent {parent_id} not updated: {exc}")
                    outcomes[d] = "failed"
    return outcomes
