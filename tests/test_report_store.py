"""Helpers (no tests): seed runs in the MLflow record contract's form, logged with ``mlflow.MlflowClient`` directly
(as an outside script would), for the report tests."""
from __future__ import annotations

from mlflow import MlflowClient

PRESETS = {  # recorded params of the method presets (conf/method/*.yaml)
    "baseline_ldr": dict(backbone="monogs", loss="l1", param="linear", weighting="none", ssim_term="true", bitdepth="8"),
    "ours_ldr": dict(backbone="monogs", loss="reinhard", param="log", weighting="scharr", ssim_term="true", bitdepth="8"),
    "vanilla_hdr": dict(backbone="monogs", loss="l1", param="linear", weighting="none", ssim_term="false", bitdepth="16"),
    "ours_hdr": dict(backbone="monogs", loss="reinhard", param="log", weighting="scharr", ssim_term="true", bitdepth="16"),
    "splatam_ldr": dict(backbone="splatam", loss="l1", param="linear", weighting="none", ssim_term="true", bitdepth="8"),
    "hdr_module": dict(backbone="monogs", loss="l1", param="log", weighting="none", ssim_term="false", bitdepth="16"),
    "ablation_ldr_reinhard_log": dict(backbone="monogs", loss="reinhard", param="log", weighting="none",
                                      ssim_term="true", bitdepth="8"),
    "ablation_hdr_reinhard_log": dict(backbone="monogs", loss="reinhard", param="log", weighting="none",
                                      ssim_term="false", bitdepth="16"),
}


def log_seed(client: MlflowClient, exp_id: str, *, method: str, scene: str, seed: int, metrics: dict | None,
             dataset: str = "rawslam", status: str = "ok", sweep: str = "main", params: dict | None = None,
             artifacts: dict | None = None) -> str:
    p = dict(PRESETS[method]) if method in PRESETS else {}
    p.update(params or {})
    p.update(dataset=dataset, scene=scene, seed=str(seed), method=method,
             config_hash=f"{method}-{dataset}-{scene}"[:40])
    tags = {"rawslam.role": "seed", "rawslam.status": status, "rawslam.sweep": sweep,
            "rawslam.config_hash": p["config_hash"], "rawslam.code_version": "test"}
    if status == "failed":
        tags["rawslam.failure_reason"] = "ATE above the scene threshold"
    run = client.create_run(exp_id, tags=tags, run_name=f"{method}/{scene}/seed{seed}")
    rid = run.info.run_id
    from mlflow.entities import Metric, Param

    client.log_batch(rid, params=[Param(k, str(v)) for k, v in p.items()],
                     metrics=[Metric(k, float(v), 0, 0) for k, v in (metrics or {}).items()])
    for name, content in (artifacts or {}).items():  # "renders/000000.png": bytes or text
        import tempfile
        from pathlib import Path

        with tempfile.TemporaryDirectory() as d:
            f = Path(d) / Path(name).name
            f.write_bytes(content) if isinstance(content, bytes) else f.write_text(content)
            sub = str(Path(name).parent)
            client.log_artifact(rid, str(f), artifact_path=None if sub == "." else sub)
    client.set_terminated(rid, "FINISHED")
    return rid


def make_store(tmp_path, experiment: str = "rawslam", template=None) -> tuple[str, MlflowClient, str]:
    """A fresh SQLite store under ``tmp_path`` (a copy of ``template``, an already migrated empty database: the
    MLflow schema takes seconds to create) with one experiment."""
    import shutil

    db = tmp_path / "mlflow.db"
    if template is not None and not db.exists():
        shutil.copyfile(template, db)
    uri = f"sqlite:///{db}"
    client = MlflowClient(tracking_uri=uri)
    exp_id = client.create_experiment(experiment, artifact_location=str(tmp_path / f"artifacts-{experiment}"))
    return uri, client, exp_id
