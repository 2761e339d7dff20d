"""The Hydra task: one configuration, its seeds each in a child process, recorded in MLflow.

A seed that crashes, is killed or fails by the rule becomes a ``failed`` record; the job and the sweep go on
(the task never raises for a run's failure: Hydra would abort the sweep and skip its callbacks). Each seed's
run directory is complete before anything is sent to MLflow; with the tracking server unreachable the run
still completes and ``python -m rawslam_exp.sync`` logs it later.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import signal
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf
from rich.table import Table
from rich.tree import Tree

from rawslam_exp.config import CONF_DIR, choice_str
from rawslam_exp.hdr.bitdepth import alpha_threshold_for_bits
from rawslam_exp.console import console
from rawslam_exp.records.seed_log import KILLED_REASON
from rawslam_exp.threads import THREAD_VARS, thread_env, usable_cores

log = logging.getLogger(__name__)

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
    if cfg.get("seed_workers") is not None and int(cfg.seed_workers) < 1:
        raise ValueError(f"seed_workers: expected >= 1 or null (one per thread), got {cfg.seed_workers}")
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


def _default_switches() -> dict[str, str]:
    """The switch values a preset leaves to ``conf/config.yaml``'s defaults list (and the schema's ``ssim_term``)."""
    data = yaml.safe_load((CONF_DIR / "config.yaml").read_text()) or {}
    out = {}
    for entry in data.get("defaults", []):
        if isinstance(entry, dict):
            for group, value in entry.items():
                if group in SWITCHES and value is not None:
                    out[group] = str(value)
    out.setdefault("ssim_term", "true")
    return out


def changed_switches(cfg: DictConfig) -> dict[str, str]:
    """The switches whose value differs from what the method preset gives (its own settings, and the entry
    config's defaults for the switches it leaves alone), in ``SWITCHES`` order; None-free strings."""
    preset = preset_switches(str(cfg.method))
    if preset is None:
        return {}
    expected = {**_default_switches(), **preset}
    out = {}
    for key, path in SWITCHES.items():
        value = choice_str(OmegaConf.select(cfg, path))
        if key in expected and value != expected[key]:
            out[key] = value
    return out


def recorded_method(cfg: DictConfig) -> str:
    """The recorded ``method``: the preset name when the run's switches are the preset's, else the preset and
    the switches the command line changed, e.g. ``ours_hdr+loss=l1+param=log`` (the preset's other switches
    stay on). ``custom`` when ``method`` names no preset."""
    if preset_switches(str(cfg.method)) is None:
        return "custom"
    return "+".join([str(cfg.method), *(f"{k}={v}" for k, v in changed_switches(cfg).items())])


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


#: composed-config keys not recorded under ``cfg.``: the seed list (each run has its ``seed``), where the
#: record goes, and whether to resume (how it ran, not what)
UNRECORDED_KEYS = ("seeds", "mlflow", "resume", "seed_workers")


def contract_params(cfg: DictConfig, *, config_hash: str, scene) -> dict[str, str]:
    """The MLflow record's params, all strings: the contract params (DESIGN.md) short and top level, the rest
    of the composed config flattened under ``cfg.`` (``cfg.scene.synth`` as its sorted knob list, the stressor
    table's rows), and the stream as opened under ``stream.``."""
    params = {
        "backbone": choice_str(cfg.backbone.name), "dataset": choice_str(scene.dataset),
        "scene": choice_str(scene.name), "bitdepth": choice_str(cfg.bitdepth.bits),
        "loss": choice_str(cfg.loss.name), "param": choice_str(cfg.param.name),
        "weighting": choice_str(cfg.weighting.name), "ssim_term": choice_str(bool(cfg.ssim_term)),
        "method": recorded_method(cfg), "config_hash": config_hash,
    }
    tree = OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)
    for key in UNRECORDED_KEYS:
        tree.pop(key, None)
    tree.get("scene", {}).pop("synth", None)
    _flatten("cfg", tree, params)
    params["cfg.scene.synth"] = synth_knobs(cfg)
    params.update({"stream.width": str(scene.width), "stream.height": str(scene.height),
                   "stream.n_frames": str(len(scene.frames))})
    return params


@dataclass
class HydraContext:
    """What the Hydra app knows about this job (all empty when composed outside a Hydra app)."""

    output_dir: Path | None = None
    choices: dict[str, str] = field(default_factory=dict)
    multirun: bool = False
    job_num: int = 0
    sweep_dir: Path | None = None
    overrides: list[str] = field(default_factory=list)  # the job's own command-line overrides


def _hydra_context() -> HydraContext:
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hc = HydraConfig.get()
    except Exception:  # composed outside a Hydra app (tests, notebooks)
        return HydraContext()
    multirun = hc.mode == RunMode.MULTIRUN
    return HydraContext(output_dir=Path(hc.runtime.output_dir),
                        choices={k: choice_str(v) for k, v in hc.runtime.choices.items() if v is not None},
                        multirun=multirun, job_num=int(hc.job.get("num", 0) or 0) if multirun else 0,
                        sweep_dir=Path(hc.sweep.dir).resolve() if multirun else None,
                        overrides=[str(o) for o in hc.overrides.task])


#: file in the multirun folder holding the launch's sweep id (written by the Hydra callback at the start)
SWEEP_ID_FILE = "sweep_id.txt"
#: file in each job folder with the job's seed summary (the callback reads them at the end of the multirun)
JOB_SUMMARY_FILE = "job_summary.json"


def new_sweep_id() -> str:
    """A sweep id unique per launch: launch time and a random suffix."""
    return time.strftime("%Y%m%d-%H%M%S") + "-" + uuid.uuid4().hex[:6]


def sweep_id_for(sweep_dir: Path) -> str:
    """The launch's sweep id: the one the callback wrote into the multirun folder, else (callback disabled) one
    derived from the folder itself, so every job of the launch agrees."""
    path = Path(sweep_dir) / SWEEP_ID_FILE
    if path.is_file():
        text = path.read_text().strip()
        if text:
            return text
    return "dir-" + hashlib.sha1(str(Path(sweep_dir).resolve()).encode()).hexdigest()[:12]


def is_crash(row: dict) -> bool:
    """A seed that crashed (an exception or a killed process), as opposed to a result: ok, an early stop, or a
    failure by the rule."""
    reason = str(row.get("reason") or "")
    return row.get("status") == "failed" and (reason.startswith("crashed:") or bool(KILLED_REASON.match(reason)))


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


#: how often the parent redraws the progress of seeds running side by side
POLL_S = 1.0


def thread_budget() -> int:
    """Threads this job may use: ``RAWSLAM_THREADS`` when a launcher set it (its share of the machine), else
    every usable core (joblib's count: cgroup and affinity limits included)."""
    env = os.environ.get("RAWSLAM_THREADS")
    return max(1, int(env)) if env else usable_cores()


def seed_workers_for(cfg: DictConfig, n_seeds: int, budget: int) -> int:
    """Seeds of one job that run at once (``seed_workers``; null: on CPU, one per thread of the budget, plus the
    ``n_seeds mod budget`` that would not fill a last round; on CUDA one).

    One thread per seed with the seeds side by side keeps both cores of a 2-core machine busy, where one run
    at two threads keeps about 1.3 busy (its Python between the kernels is single-threaded). Seeds that do not
    fill a round run in the first one, each at one thread, so 3 seeds on 2 cores run at once: the cores stay busy
    to the end (a 60-frame main job: 132 s against 147 s for seed 0 alone at two threads and then seeds 1 and 2,
    2026-12-23, quiet), and at most ``2·budget − 1`` seeds are in memory at a time. In that 60-frame check seed 0
    had the same ATE and PSNR-µ to the last digit at one and at two threads. Each seed's recorded ``fps`` then
    measures a share of the cores (0.41 FPS each for the main job's three seeds), not a run alone. On CUDA the
    seeds would share one GPU, so the default stays one at a time there."""
    n = cfg.get("seed_workers")
    if n is None:
        if choice_str(cfg.engine.device).startswith("cuda"):
            n = 1
        else:
            n = budget + n_seeds % budget if n_seeds > budget else budget
    return max(1, min(int(n), n_seeds))


def seed_thread_plan(n_seeds: int, workers: int, budget: int) -> list[int]:
    """Threads of each seed, in launch order: the ``n mod workers`` seeds that cannot fill a round of
    ``workers`` first, sharing the whole budget, then the rest ``workers`` at a time at ``budget // workers``.

    3 seeds, ``seed_workers=2`` on 2 threads: seed 0 alone at 2 threads, then seeds 1 and 2 side by side at 1
    each, rather than a last seed alone at 1 thread with a core idle (the default, :func:`seed_workers_for`,
    runs all 3 at once at 1 thread each instead). Fixed by the seed's position, never by timing, so a seed's
    thread count (recorded in its ``env.txt``) is the same whenever the job is rerun."""
    workers = max(1, min(workers, n_seeds))
    rest = n_seeds % workers
    first = [max(1, budget // rest)] * rest if rest else []
    return first + [max(1, budget // workers)] * (n_seeds - rest)


def _run_seeds_in_parallel(pending, workers: int, budget: int, start, finish, progress: bool) -> None:
    """Run ``pending`` (seed, dir) pairs ``workers`` at a time, each child with its share of the thread budget.

    The children write their frame count to ``<seed dir>/progress.json`` instead of drawing a bar (two live
    bars from two processes garble one terminal); this process draws one bar per running seed from those
    files. Each seed is finished (status, tags, MLflow) as soon as its process ends."""
    from multiprocessing.connection import wait

    from rich.progress import TextColumn

    from rawslam_exp.console import progress_bar
    from rawslam_exp.records.rundir import PROGRESS_FILE, read_json

    queue = list(zip(pending, seed_thread_plan(len(pending), workers, budget)))
    running: dict[int, tuple] = {}  # seed -> (process, dir, progress task, threads)
    limit = max(budget, workers)  # an explicit seed_workers above the budget still runs that many
    bar = progress_bar(TextColumn("{task.fields[info]}"), enabled=progress)
    _say(f"{len(queue)} seeds, up to {workers} at a time, threads {[t for _, t in queue]} ({budget} in all)")
    with bar:
        while queue or running:
            while queue and len(running) < workers and (
                    not running or sum(r[3] for r in running.values()) + queue[0][1] <= limit):
                (seed, sd), threads = queue.pop(0)
                proc = start(seed, sd, threads, "file")
                task = bar.add_task(f"seed {seed}", total=None, info=f"{threads} thread(s)")
                running[seed] = (proc, sd, task, threads)
            ended = wait([r[0].sentinel for r in running.values()], timeout=POLL_S)
            for seed, (proc, sd, task, _) in list(running.items()):
                state = read_json(sd, PROGRESS_FILE, {})
                if state:
                    bar.update(task, total=state.get("total"), completed=state.get("done", 0),
                               info=state.get("info", ""))
                if proc.sentinel in ended:
                    proc.join()
                    (sd / PROGRESS_FILE).unlink(missing_ok=True)
                    bar.update(task, visible=False)
                    del running[seed]
                    finish(seed, sd, proc)


def run_job(cfg: DictConfig, *, job_dir: str | Path | None = None, progress: bool = True) -> list[dict]:
    """Run every seed of one configuration; returns one summary dict per seed."""
    from rawslam_exp.records.hashing import code_version, config_hash
    from rawslam_exp.records.mlflow_client import RecordError, get_or_create_experiment, normalize_uri
    from rawslam_exp.records.parent_runs import get_or_create_parent, update_parent
    from rawslam_exp.records.rundir import claim_seed_dir, read_json, read_status, utc_now, write_json, write_status
    from rawslam_exp.records.seed_log import find_finished_seed, log_seed_dir, mark_reused
    from rawslam_exp.records.tags import TAG_SWEEP_ID
    from rawslam_exp.runner import open_configured_scene

    validate_config(cfg)
    hydra = _hydra_context()
    if hydra.job_num == 0:  # the tree once per launch; later jobs of a multirun differ only by their overrides
        console.print(config_tree(cfg))
    else:
        console.print(f"job {hydra.job_num}: {' '.join(hydra.overrides) or '(no overrides)'}")
    log.info("job %s: overrides %s", hydra.job_num, " ".join(hydra.overrides) or "(none)")
    if job_dir is None:
        job_dir = hydra.output_dir or Path("outputs") / time.strftime("%Y%m%d-%H%M%S")
    job_dir = Path(job_dir)
    job_dir.mkdir(parents=True, exist_ok=True)

    scene = open_configured_scene(cfg)  # validates the frames and generates a synthetic scene once, here
    _say(f"scene {scene.dataset}/{scene.name}: {len(scene.frames)} frames at {scene.width}x{scene.height}, "
         f"{scene.bitdepth}-bit")
    code = code_version()
    chash = config_hash(cfg, scene_digest=scene.digest, code_version=code)
    params = contract_params(cfg, config_hash=chash, scene=scene)
    tags = {"rawslam.role": "seed", "rawslam.config_hash": chash, "rawslam.sweep": str(cfg.sweep_name),
            "rawslam.code_version": code, "rawslam.scene_digest": scene.digest,
            "rawslam.overrides": json.dumps(hydra.overrides),
            **{f"rawslam.choice.{k}": v for k, v in hydra.choices.items() if not k.startswith("hydra/")}}
    if hydra.sweep_dir is not None:
        tags[TAG_SWEEP_ID] = sweep_id_for(hydra.sweep_dir)
    # absolute, so a later sync from another directory logs to the same store
    uri, experiment = normalize_uri(str(cfg.mlflow.uri)), str(cfg.mlflow.experiment)
    retry = {"retries": int(cfg.mlflow.retries), "retry_wait_s": float(cfg.mlflow.retry_wait_s)}
    cfg_yaml = OmegaConf.to_yaml(cfg, resolve=True)

    parent_id = None
    try:
        get_or_create_experiment(uri, experiment)
        parent_tags = {**tags, "rawslam.role": "config"}
        parent_id = get_or_create_parent(uri, experiment, chash, params, parent_tags, config_yaml=cfg_yaml)
    except RecordError as exc:
        _say(f"tracking server unavailable ({exc}); seeds still run and can be synced later", "yellow")

    from rawslam_exp.threads import spawn_context

    ctx = spawn_context()  # a fresh interpreter per seed: no forked OpenMP/numba state
    rows: dict[int, dict] = {}
    pending: list[tuple[int, Path]] = []
    for seed in [int(s) for s in cfg.seeds]:
        sd = job_dir / f"seed_{seed}"  # made below only if the seed runs: a skipped seed leaves no empty dir
        if bool(cfg.resume) and parent_id is not None:
            try:
                done = find_finished_seed(uri, experiment, chash, seed, with_status=True)
            except RecordError:
                done = None
            if done:
                done_id, done_status = done
                if tags.get(TAG_SWEEP_ID):  # this launch's sweep table shows the seed it resumed over
                    try:
                        mark_reused(uri, done_id, tags[TAG_SWEEP_ID], **retry)
                    except RecordError as exc:
                        _say(f"seed {seed}: could not tag run {done_id} as reused by this sweep ({exc}); "
                             f"its sweep table will lack the seed", "yellow")
                _say(f"seed {seed}: skipped, already recorded as run {done_id} ({done_status} earlier; "
                     f"resume=false reruns it)")
                rows[seed] = {"seed": seed, "status": "skipped", "run_id": done_id,
                              "reason": f"{done_status} earlier"}
                continue
        pending.append((seed, sd))

    from rawslam_exp.runner import prepare_kernel_cache, uses_numba_kernels

    if pending and uses_numba_kernels(cfg):
        # compiled once in a child, so every seed loads the same cached code (runner.prepare_kernel_cache: a
        # fresh compile rounds differently); the seeds inherit RAWSLAM_KERNELS_CACHED and only load
        prepare_kernel_cache((choice_str(cfg.engine.dtype),))
    budget = thread_budget()
    workers = seed_workers_for(cfg, len(pending), budget)

    def start(seed: int, sd: Path, threads: int | None, child_progress) -> Any:
        claim_seed_dir(sd, config_hash=chash)  # before any write: two runs sharing a run dir must not mix
        write_json(sd, "params.json", {**params, "seed": str(seed)})
        write_status(sd, status="running", seed=seed, config_hash=chash, experiment=experiment, mlflow_uri=uri,
                     parent_key=chash, started=utc_now())
        proc = ctx.Process(target=_seed_main, args=(cfg_yaml, seed, str(sd), child_progress), name=f"seed-{seed}")
        with thread_env(threads):  # a spawned child reads the environment as it is at start()
            proc.start()
        return proc

    def finish(seed: int, sd: Path, proc) -> None:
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
        _say(f"seed {seed}: {status['status']}" + (f" ({status['reason']})" if status.get("reason") else ""),
             None if status["status"] == "ok" else "yellow")
        run_id = None
        log_uri = DEAD_TRACKING_URI if choice_str(cfg.fault) == "server_down" else uri
        try:
            # MLflow status: FINISHED (ok), FAILED (failed: crash, early stop, the rule), KILLED (process died)
            run_id = log_seed_dir(sd, uri=log_uri, experiment=experiment, parent_run_id=parent_id, **retry)
        except RecordError as exc:
            _say(f"seed {seed}: recorded in {sd} but not logged ({exc})", "yellow")
        rows[seed] = {"seed": seed, "status": status["status"], "reason": status.get("reason"), "run_id": run_id,
                      "dir": str(sd)}

    if workers <= 1:
        for seed, sd in pending:
            proc = start(seed, sd, None, progress)
            proc.join()
            finish(seed, sd, proc)
    else:
        _run_seeds_in_parallel(pending, workers, budget, start, finish, progress)
    summary = [rows[seed] for seed in dict.fromkeys(int(s) for s in cfg.seeds)]
    if parent_id is not None:
        try:
            update_parent(uri, parent_id)
        except RecordError as exc:
            _say(f"parent run not updated ({exc})", "yellow")
    write_json(job_dir, JOB_SUMMARY_FILE, {"job_dir": str(job_dir), "overrides": hydra.overrides,
                                           "method": params["method"], "seeds": summary})
    _print_summary(summary, job_dir)
    return summary


def _say(message: str, style: str | None = None) -> None:
    """A run message on the terminal and through ``logging`` (Hydra's ``<job dir>/__main__.log``)."""
    console.print(f"[{style}]{message}[/{style}]" if style else message, markup=bool(style), highlight=False)
    (log.warning if style == "yellow" else log.info)("%s", message)


def _print_summary(summary: list[dict], job_dir: Path) -> None:
    table = Table(title=f"seeds ({job_dir})")
    table.add_column("seed")
    table.add_column("status")
    table.add_column("reason", overflow="fold")  # wrapped, never cut: the reason names the file
    table.add_column("run id", no_wrap=True)
    for row in summary:
        table.add_row(str(row["seed"]), row["status"], str(row.get("reason") or ""), str(row.get("run_id") or ""))
    console.print(table)
    for row in summary:
        log.info("seed %s: %s%s (run %s)", row["seed"], row["status"],
                 f" ({row['reason']})" if row.get("reason") else "", row.get("run_id") or "not logged")
