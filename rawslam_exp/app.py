"""The Hydra task: one configuration, its seeds each in a child process, recorded in MLflow.

A seed that crashes, is killed or fails by the rule becomes a ``failed`` record; the job and the sweep go on
(the task never raises for a run's failure: Hydra would abort the sweep and skip its callbacks). Each seed's
run directory is complete before anything is sent to MLflow; with the tracking server unreachable the run
still completes and ``python -m rawslam_exp.sync`` logs it later.
"""
from __future__ import annotations

import multiprocessing as mp
import signal
import time
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf
from rich.table import Table
from rich.tree import Tree

from rawslam_exp.config import CONF_DIR, choice_str, knob_params
from rawslam_exp.hdr.bitdepth import alpha_threshold_for_bits
from rawslam_exp.console import console

#: switch → config key, in the order of the method table (reports recognise rows by these params)
SWITCHES = {"backbone": "backbone.name", "loss": "loss.name", "param": "param.name",
            "weighting": "weighting.name", "bitdepth": "bitdepth.bits", "ssim_term": "ssim_term"}
#: the URI a ``fault=server_down`` seed logs to: a port nothing listens on
DEAD_TRACKING_URI = "http://127.0.0.1:9"


def config_tree(cfg: DictConfig) -> Tree:
    """The composed config as a rich tree, one branch per top-level key."""
    tree = Tree("[bold]config[/bold]")

    def add(node, branch):
        for key, value in node.items():
            if OmegaConf.is_dict(value):
                add(value, branch.add(f"[cyan]{key}[/cyan]"))
            else:
                branch.add(f"[cyan]{key}[/cyan]: {choice_str(value)}")

    add(cfg, tree)
    return tree


def validate_config(cfg: DictConfig) -> None:
    """Checks a schema cannot express: cross-key consistency. Errors name the key and the expected value."""
    bits = cfg.bitdepth.bits
    expected = alpha_threshold_for_bits(bits)
    if abs(cfg.bitdepth.alpha_threshold - expected) > 1e-12:
        raise ValueError(f"bitdepth.alpha_threshold: expected {expected} for bitdepth.bits={bits}, "
                         f"got {cfg.bitdepth.alpha_threshold}")
    if cfg.engine.width < 16:
        raise ValueError(f"engine.width: expected at least 16 pixels, got {cfg.engine.width}")
    if not cfg.seeds:
        raise ValueError("seeds: expected at least one seed, got an empty list")
    if cfg.scene.stride < 1:
        raise ValueError(f"scene.stride: expected >= 1, got {cfg.scene.stride}")
    from backbones import REGISTRY

    if str(cfg.backbone.name) not in REGISTRY:
        raise ValueError(f"backbone.name: unknown backbone {cfg.backbone.name!r}; expected one of {sorted(REGISTRY)}")


def preset_switches(name: str) -> dict[str, str] | None:
    """The switches a method preset sets, read from ``conf/method/<name>.yaml`` (None: no such preset)."""
    path = CONF_DIR / "method" / f"{name}.yaml"
    if not path.is_file():
        return None
    data = yaml.safe_load(path.read_text()) or {}
    out = {}
    for entry in data.get("defaults", []):
        if isinstance(entry, dict):
            for key, value in entry.items():
                group = key.replace("override", "").strip().lstrip("/")
                if group in SWITCHES:
                    out[group] = str(value)
    if "ssim_term" in data:
        out["ssim_term"] = choice_str(bool(data["ssim_term"]))
    return out


def recorded_method(cfg: DictConfig) -> str:
    """The preset name if the run's switches are exactly the preset's, else ``custom`` (a preset overridden
    on the command line is no longer that row of the table)."""
    switches = preset_switches(str(cfg.method))
    if switches is None:
        return "custom"
    for key, value in switches.items():
        if choice_str(OmegaConf.select(cfg, SWITCHES[key])) != value:
            return "custom"
    return str(cfg.method)


def _flatten(prefix: str, node: Any, out: dict[str, str]) -> None:
    if isinstance(node, dict):
        for k, v in node.items():
            _flatten(f"{prefix}.{k}", v, out)
    elif isinstance(node, list):
        out[prefix] = ",".join(choice_str(v) for v in node)
    else:
        out[prefix] = choice_str(node)


def synth_knobs(cfg: DictConfig) -> str:
    """The generator knobs a synthetic scene was made with beyond its preset (``scene.synth``), as sorted
    ``key=value`` pairs, or ``defaults``: the stressor table's rows (a knob variant keeps its preset's scene name)."""
    knobs = OmegaConf.select(cfg, "scene.synth", default=None) or {}
    if isinstance(knobs, DictConfig):
        knobs = OmegaConf.to_container(knobs, resolve=True)
    return ",".join(f"{k}={choice_str(v)}" for k, v in sorted(knobs.items())) or "defaults"


def contract_params(cfg: DictConfig, *, config_hash: str, scene) -> dict[str, str]:
    """The MLflow record's params (DESIGN.md), all strings, plus the backbone's hyperparameters flattened."""
    params = {
        "backbone": choice_str(cfg.backbone.name), "dataset": choice_str(scene.dataset), "scene": choice_str(scene.name),
        "bitdepth": choice_str(cfg.bitdepth.bits), "loss": choice_str(cfg.loss.name), "param": choice_str(cfg.param.name),
        "weighting": choice_str(cfg.weighting.name), "ssim_term": choice_str(bool(cfg.ssim_term)), "method": recorded_method(cfg),
        "config_hash": config_hash, "alpha_threshold": repr(float(cfg.bitdepth.alpha_threshold)),
        "rgb_boundary_threshold": choice_str(cfg.weighting.rgb_boundary_threshold),
        "edge_threshold": choice_str(cfg.weighting.edge_threshold), "engine.width": choice_str(scene.width),
        "engine.height": choice_str(scene.height), "engine.rasterizer": choice_str(cfg.engine.rasterizer),
        "engine.device": choice_str(cfg.engine.device), "eval.color_refinement_iters": choice_str(cfg.eval.color_refinement_iters),
        "n_frames_stream": choice_str(len(scene.frames)),
        "scene.synth": synth_knobs(cfg),
        # issue 15 items 4, 5: the LDR extraction and the rounding to the bit-depth grid (data/raw.py, data/scene.py)
        "scene.ldr_extraction": _s(OmegaConf.select(cfg, "scene.ldr_extraction", default="paper_isp")),
        "scene.requantize": _s(bool(OmegaConf.select(cfg, "scene.requantize", default=True))),
    }
    params.update(knob_params(cfg))
    bb = OmegaConf.to_container(cfg.backbone, resolve=True, enum_to_str=True)
    bb.pop("name", None)
    _flatten("backbone", bb, params)
    return params


def _hydra_context() -> tuple[Path | None, dict[str, str]]:
    try:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
        return Path(hc.runtime.output_dir), {k: choice_str(v) for k, v in hc.runtime.choices.items() if v is not None}
    except Exception:  # composed outside a Hydra app (tests, notebooks)
        return None, {}


def _seed_main(cfg_yaml: str, seed: int, seed_dir: str, progress: bool) -> None:
    """Child-process entry: one seed, isolated so a crash or a kill cannot take the job down."""
    from rawslam_exp.runner import run_seed

    run_seed(OmegaConf.create(cfg_yaml), seed, seed_dir, progress=progress)


def _exit_reason(exitcode: int | None) -> str:
    if exitcode is None:
        return "seed process did not finish"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "?"
        return f"killed by signal {-exitcode} ({name})"
    return f"seed process exited with code {exitcode}"


def run_job(cfg: DictConfig, *, job_dir: str | Path | None = None, progress: bool = True) -> list[dict]:
    """Run every seed of one configuration; returns one summary dict per seed."""
    from rawslam_exp.records.mlflow_client import RecordError, get_or_create_experiment, normalize_uri
    from rawslam_exp.records.parent_runs import get_or_create_parent, update_parent
    from rawslam_exp.records.seed_log import find_finished_seed, log_seed_dir
    from rawslam_exp.records.hashing import code_version, config_hash
    from rawslam_exp.records.rundir import read_json, read_status, utc_now, write_json, write_status
    from rawslam_exp.runner import open_configured_scene

    validate_config(cfg)
    console.print(config_tree(cfg))
    hydra_dir, choices = _hydra_context()
    job_dir = Path(job_dir) if job_dir is not None else (hydra_dir or Path("outputs") / time.strftime("%Y%m%d-%H%M%S"))
    job_dir.mkdir(parents=True, exist_ok=True)

    scene = open_configured_scene(cfg)  # validates the frames and generates a synthetic scene once, here
    console.print(f"scene {scene.dataset}/{scene.name}: {len(scene.frames)} frames at {scene.width}x{scene.height}, "
                  f"{scene.bitdepth}-bit")
    code = code_version()
    chash = config_hash(cfg, scene_digest=scene.digest, code_version=code)
    params = contract_params(cfg, config_hash=chash, scene=scene)
    tags = {"rawslam.role": "seed", "rawslam.config_hash": chash, "rawslam.sweep": str(cfg.sweep_name),
            "rawslam.code_version": code, "rawslam.scene_digest": scene.digest,
            **{f"rawslam.choice.{k}": v for k, v in choices.items() if not k.startswith("hydra/")}}
    # absolute, so a later sync from another directory logs to the same store
    uri, experiment = normalize_uri(str(cfg.mlflow.uri)), str(cfg.mlflow.experiment)
    retry = {"retries": int(cfg.mlflow.retries), "retry_wait_s": float(cfg.mlflow.retry_wait_s)}

    parent_id = None
    try:
        get_or_create_experiment(uri, experiment)
        parent_tags = {**tags, "rawslam.role": "config"}
        parent_id = get_or_create_parent(uri, experiment, chash, params, parent_tags)
    except RecordError as exc:
        console.print(f"[yellow]tracking server unavailable ({exc}); seeds still run and can be synced later")

    if mp.get_start_method(allow_none=True) not in (None, *mp.get_all_start_methods()):
        mp.set_start_method("spawn", force=True)  # a joblib (loky) worker's "loky" is unknown to a spawned child
    ctx = mp.get_context("spawn")  # a fresh interpreter per seed: no forked OpenMP/numba state
    cfg_yaml = OmegaConf.to_yaml(cfg, resolve=True)
    summary = []
    for seed in [int(s) for s in cfg.seeds]:
        sd = job_dir / f"seed_{seed}"  # made below only if the seed runs: a skipped seed leaves no empty dir
        if bool(cfg.resume) and parent_id is not None:
            try:
                done = find_finished_seed(uri, experiment, chash, seed)
            except RecordError:
                done = None
            if done:
                console.print(f"seed {seed}: skipped, already recorded as run {done} (resume=false reruns it)")
                summary.append({"seed": seed, "status": "skipped", "run_id": done})
                continue
        sd.mkdir(parents=True, exist_ok=True)
        write_json(sd, "params.json", {**params, "seed": str(seed)})
        write_status(sd, status="running", seed=seed, config_hash=chash, experiment=experiment, mlflow_uri=uri,
                     parent_key=chash, started=utc_now())
        proc = ctx.Process(target=_seed_main, args=(cfg_yaml, seed, str(sd), progress), name=f"seed-{seed}")
        proc.start()
        proc.join()
        status = read_status(sd)
        killed = proc.exitcode != 0 or status.get("status") == "running"
        if killed:  # the child never wrote its verdict: record why, so nothing is lost
            write_status(sd, status="failed", reason=_exit_reason(proc.exitcode),
                         finished=utc_now())
            status = read_status(sd)
        seed_tags = {**tags, "rawslam.status": status["status"]}
        if status.get("reason"):
            seed_tags["rawslam.failure_reason"] = str(status["reason"])[:4000]
        absent = read_json(sd, "absent_metrics.json", {})
        if "lpips" in absent:
            seed_tags["rawslam.lpips_unavailable"] = str(absent["lpips"])[:4000]
        write_json(sd, "tags.json", seed_tags)
        run_id = None
        log_uri = DEAD_TRACKING_URI if choice_str(cfg.fault) == "server_down" else uri
        try:
            run_id = log_seed_dir(sd, uri=log_uri, experiment=experiment, parent_run_id=parent_id,
                                        mlflow_status="KILLED" if killed else "FINISHED", **retry)
        except RecordError as exc:
            console.print(f"[yellow]seed {seed}: recorded in {sd} but not logged ({exc})")
        summary.append({"seed": seed, "status": status["status"], "reason": status.get("reason"), "run_id": run_id,
                        "dir": str(sd)})
    if parent_id is not None:
        try:
            update_parent(uri, parent_id)
        except RecordError as exc:
            console.print(f"[yellow]parent run not updated ({exc})")
    _print_summary(summary, job_dir)
    return summary


def _print_summary(summary: list[dict], job_dir: Path) -> None:
    table = Table(title=f"seeds ({job_dir})")
    for col in ("seed", "status", "reason", "run id"):
        table.add_column(col)
    for row in summary:
        table.add_row(str(row["seed"]), row["status"], str(row.get("reason") or ""), str(row.get("run_id") or ""))
    console.print(table)
