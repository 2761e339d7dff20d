"""Where things live: repository root, test data, data roots, the frame cache.

Every location can be moved by an environment variable so that a sweep on another machine, or a test,
points the project elsewhere without editing configs:

| what | environment variable | default |
| --- | --- | --- |
| real test data (``../shared/testdata``) | ``RAWSLAM_TESTDATA`` | ``<repo root>/../shared/testdata`` |
| decoded-frame cache | ``RAWSLAM_CACHE`` | ``<repo root>/.rawslam_cache`` |
| RawSLAM scenes (``<root>/<name>/``) | ``RAWSLAM_DATA`` | ``<repo root>/data/rawslam`` |
| TUM RGB-D sequences | ``RAWSLAM_TUM`` | ``<repo root>/data/tum`` |
| generated synthetic scenes | ``RAWSLAM_SYNTH_ROOT`` | ``<repo root>/data/synthetic`` |

The repository root is the parent of the ``rawslam_exp`` package (the project is installed editable).
"""
from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent

#: Prefix a scene ``root`` may start with to mean "the test-data folder", e.g. ``testdata:`` or
#: ``testdata:/tum`` (configs cannot know the absolute path of ``../shared/testdata``).
TESTDATA_PREFIX = "testdata:"

_DEFAULT_ROOTS = {
    "rawslam": ("RAWSLAM_DATA", "data/rawslam"),
    "tum": ("RAWSLAM_TUM", "data/tum"),
    "synthetic": ("RAWSLAM_SYNTH_ROOT", "data/synthetic"),
}


def repo_root() -> Path:
    return REPO_ROOT


def testdata_root() -> Path:
    """``$RAWSLAM_TESTDATA`` or ``<repo root>/../shared/testdata``."""
    env = os.environ.get("RAWSLAM_TESTDATA")
    return Path(env).expanduser() if env else (REPO_ROOT.parent / "shared" / "testdata")


def cache_root() -> Path:
    """``$RAWSLAM_CACHE`` or ``<repo root>/.rawslam_cache``."""
    env = os.environ.get("RAWSLAM_CACHE")
    return Path(env).expanduser() if env else (REPO_ROOT / ".rawslam_cache")


def default_data_root(dataset: str) -> Path:
    """Default data root of a dataset kind (``rawslam`` | ``tum`` | ``synthetic``)."""
    if dataset not in _DEFAULT_ROOTS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {sorted(_DEFAULT_ROOTS)}")
    env, rel = _DEFAULT_ROOTS[dataset]
    value = os.environ.get(env)
    return Path(value).expanduser() if value else (REPO_ROOT / rel)


def resolve_data_root(root: str | os.PathLike | None, dataset: str) -> Path:
    """Turn a scene config's ``root`` into a path.

    ``None`` or ``""`` → the dataset's default root; ``testdata:`` / ``testdata:<sub>`` → the test-data
    folder (``RAWSLAM_TESTDATA``); ``~`` is expanded. A relative path is taken against the current
    directory (runs use ``hydra.job.chdir: false``, so that is the launch directory) when it exists there,
    else against the repository root — the configs' defaults (``data/rawslam``, ``../shared/testdata``) are
    written relative to the checkout, and a run launched from elsewhere should still find them.
    """
    if root is None or str(root).strip() == "":
        return default_data_root(dataset)
    s = str(root)
    if s.startswith(TESTDATA_PREFIX):
        sub = s[len(TESTDATA_PREFIX):].lstrip("/")
        return testdata_root() / sub if sub else testdata_root()
    p = Path(s).expanduser()
    if p.is_absolute():
        return p
    if p.exists() or not (REPO_ROOT / p).exists():
        return p.resolve()
    return (REPO_ROOT / p).resolve()


def _register_omegaconf_resolvers() -> None:
    """``${rawslam_testdata:}`` and ``${rawslam_data_root:tum}`` for YAML configs (no-op without omegaconf)."""
    try:
        from omegaconf import OmegaConf
    except ImportError:  # pragma: no cover - omegaconf is a dependency; stay importable without it
        return
    if not OmegaConf.has_resolver("rawslam_testdata"):
        OmegaConf.register_new_resolver("rawslam_testdata", lambda: str(testdata_root()))
    if not OmegaConf.has_resolver("rawslam_data_root"):
        OmegaConf.register_new_resolver("rawslam_data_root", lambda d: str(default_data_root(d)))


_register_omegaconf_resolvers()
