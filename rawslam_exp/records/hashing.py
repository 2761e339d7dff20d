"""``config_hash`` and ``code_version`` (DESIGN.md, MLflow record contract).

The hash names a configuration: two runs with the same hash are the same experiment and may reuse each
other's seeds (resume). It therefore leaves out whatever does not change a result:

| left out | why |
| --- | --- |
| ``seeds``, ``seed`` | seeds are the repetitions *of* a configuration |
| ``mlflow``, ``hydra`` | where and how a run is recorded or launched |
| ``resume``, ``fault``, ``seed_workers`` | control flow of the runner, not the experiment |
| ``scene.root``, ``engine.cache_dir``, ``eval.lpips_weights`` | machine-specific data paths; the scene's *content* enters through ``scene_digest`` instead |

and adds what the config cannot see: the scene digest (same name, other data) and the code version (a bug
fix must never reuse stale results).
"""
from __future__ import annotations

import hashlib
import os
import json
import subprocess
from enum import Enum
from pathlib import Path
from typing import Any, Mapping

from omegaconf import DictConfig, OmegaConf

#: Top-level keys left out of the hash.
EXCLUDED_KEYS: tuple[str, ...] = ("seeds", "seed", "mlflow", "hydra", "resume", "fault", "seed_workers")
#: Dotted keys of machine-specific data paths left out of the hash.
DATA_PATH_KEYS: tuple[str, ...] = ("scene.root", "engine.cache_dir", "eval.lpips_weights")

HASH_LENGTH = 12
REPO_ROOT = Path(__file__).resolve().parents[2]


def hashable_config(cfg: DictConfig | Mapping[str, Any]) -> dict:
    """The resolved config as plain data, without the keys listed in the module docstring."""
    if isinstance(cfg, DictConfig):
        # Resolve key by key, skipping the excluded ones: they need not resolve at all (``hydra`` outside a
        # running job has missing values), while kept keys still interpolate against the whole config.
        data = {}
        for key in cfg.keys():
            if key in EXCLUDED_KEYS:
                continue
            value = cfg[key]
            if OmegaConf.is_config(value):
                data[key] = OmegaConf.to_container(value, resolve=True, enum_to_str=True)
            else:
                data[key] = value.value if isinstance(value, Enum) else value
    else:
        data = json.loads(json.dumps(dict(cfg), default=str))  # deep copy, plain types
    for key in EXCLUDED_KEYS:
        data.pop(key, None)
    for dotted in DATA_PATH_KEYS:
        *parents, leaf = dotted.split(".")
        node = data
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
            if node is None:
                break
        if isinstance(node, dict):
            node.pop(leaf, None)
    return data


def digest(payload: Any) -> str:
    """First 12 hex digits of sha256 over the sorted-key, compact JSON of ``payload``."""
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:HASH_LENGTH]


def config_hash(cfg: DictConfig | Mapping[str, Any], *, scene_digest: str, code_version: str) -> str:
    """The contract's ``config_hash`` of a resolved config (12 hex digits)."""
    return digest({"config": hashable_config(cfg), "scene_digest": str(scene_digest),
                   "code_version": str(code_version)})


def params_hash(params: Mapping[str, Any], *, scene_digest: str, code_version: str) -> str:
    """A ``config_hash`` for runs that have contract params but no Hydra config (outside trajectories).

    ``seed`` and ``config_hash`` are left out so the seeds of one outside method share a parent."""
    plain = {k: str(v) for k, v in params.items() if k not in ("seed", "config_hash")}
    return digest({"outside_params": plain, "scene_digest": str(scene_digest),
                   "code_version": str(code_version)})


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=True,
                          timeout=30).stdout


def code_version(repo: str | Path | None = None) -> str:
    """``git rev-parse HEAD`` of the checkout, ``+ "-dirty-<8 hex>"`` when tracked files differ from HEAD.

    The 8 hex digits digest ``git diff HEAD`` so that two different uncommitted states never share a
    version (a plain ``-dirty`` would let a fixed-but-uncommitted bug reuse stale results). Untracked
    files are ignored. ``unknown`` outside git or without a git executable. ``$RAWSLAM_CODE_VERSION`` wins when
    set: pin it for a long sweep whose resume must survive commits that do not change results.
    """
    pinned = os.environ.get("RAWSLAM_CODE_VERSION")
    if pinned:
        return pinned
    repo = Path(repo) if repo is not None else REPO_ROOT
    try:
        head = _git(repo, "rev-parse", "HEAD").strip()
        dirty = _git(repo, "status", "--porcelain", "--untracked-files=no").strip()
        if not dirty:
            return head
        diff = _git(repo, "diff", "HEAD", "--no-color", "--no-ext-diff")
        return f"{head}-dirty-{hashlib.sha256(diff.encode('utf-8')).hexdigest()[:8]}"
    except (OSError, subprocess.SubprocessError):
        return "unknown"
