"""Modules follow the data flow: a module imports its own layer and earlier ones, never a later one, and no
backbone imports another backbone.

The layer table below is the decision (README "Layout"); a new module must be placed in it, or this test
fails. An edge is found statically, without importing anything:

- ``import a.b`` and ``from a.b import c`` (``a.b.c`` when that is a module, e.g. ``from rawslam_exp import
  report``), relative imports resolved against the importing package;
- any string literal that names one of our modules, with or without ``:Class`` — what
  ``importlib.import_module`` receives, directly or from a table such as ``bench.__main__.BENCHMARKS``.

Dispatchers that import their own subcommands (``bench``, ``diagnose``, ``report``) and the backbone registry
naming each backbone are same-layer edges and fine.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rawslam_exp", "backbones")

#: (module prefix, layer): the data flow paths/config/console → data → engine, hdr → backbones → eval →
#: records → runner/app → report, bench, diagnose, sync and the Hydra callback. The longest prefix wins.
LAYERS: tuple[tuple[str, int], ...] = (
    ("rawslam_exp", 0),  # the package itself only (a docstring)
    ("rawslam_exp.paths", 0),
    ("rawslam_exp.config", 0),  # the switch groups' schemas; the backbones' are registered in rawslam_exp.compose
    ("rawslam_exp.console", 0),  # the shared rich console and progress factory
    ("rawslam_exp.threads", 0),  # thread variables and core count, shared with the sweep launcher plugin
    ("rawslam_exp.data", 1),
    ("rawslam_exp.engine", 2),
    ("rawslam_exp.hdr", 2),
    ("backbones", 3),
    ("rawslam_exp.eval", 4),
    ("rawslam_exp.records", 5),
    ("rawslam_exp.runner", 6),
    ("rawslam_exp.run_figures", 6),  # the per-run figures the runner writes into a seed dir
    ("rawslam_exp.app", 6),
    ("rawslam_exp.compose", 6),  # Hydra registration of every schema + in-process compose
    ("rawslam_exp.__main__", 6),
    ("rawslam_exp.report", 7),  # includes report.callback, the Hydra callback
    ("rawslam_exp.bench", 7),
    ("rawslam_exp.diagnose", 7),
    ("rawslam_exp.sync", 7),
)
LAYER_NAMES = {0: "paths/config/console", 1: "data", 2: "engine/hdr", 3: "backbones", 4: "eval", 5: "records",
               6: "runner/app", 7: "report/bench/diagnose/sync/callback"}
#: the backbone modules every backbone may import (the interface and registry, the schemas, the shared base)
SHARED_BACKBONE_MODULES = {"backbones", "backbones.schemas", "backbones.base"}

_MODULE_STRING = re.compile(r"^(?:%s)(?:\.\w+)*(?::\w+)?$" % "|".join(PACKAGES))


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_sources() -> dict[str, str]:
    """module name → source of every module of the packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[module_name(path)] = path.read_text()
    return out


def layer_of(module: str) -> int | None:
    best = None
    for prefix, layer in LAYERS:
        if module == prefix or (module.startswith(prefix + ".") and prefix not in PACKAGES[:1]):
            if best is None or len(prefix) > len(best[0]):
                best = (prefix, layer)
    return None if best is None else best[1]


def _resolve(name: str, known: set[str]) -> str | None:
    """The longest known module that ``name`` names or lies inside (``a.b.Class`` → ``a.b``)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in known:
            return candidate
    return None


def imported_modules(module: str, source: str, known: set[str], *, is_package: bool = False) -> set[str]:
    """Every project module ``module`` refers to, statically (see the module docstring)."""
    tree = ast.parse(source, filename=module)
    package = module if is_package else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)] if node.level > 1 else anchor
                base = ".".join([*anchor, *([base] if base else [])])
            names = [f"{base}.{alias.name}" for alias in node.names]  # resolves to ``base`` for a name in it
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and _MODULE_STRING.match(node.value):
            names = [node.value.split(":")[0]]
        for name in names:
            target = _resolve(name, known)
            if target is not None and target != module:
                found.add(target)
    return found


def violations(sources: dict[str, str], packages: set[str] | None = None) -> list[str]:
    """Backward edges, backbone → backbone edges and modules missing from the layer table."""
    known = set(sources)
    packages = packages if packages is not None else {m for m in known if (ROOT / m.replace(".", "/")).is_dir()}
    problems = []
    for module, source in sorted(sources.items()):
        own = layer_of(module)
        if own is None:
            problems.append(f"{module}: not in the layer table of tests/test_layers.py")
            continue
        for target in sorted(imported_modules(module, source, known, is_package=module in packages)):
            theirs = layer_of(target)
            if theirs is not None and theirs > own:
                problems.append(f"{module} ({LAYER_NAMES[own]}) imports {target} ({LAYER_NAMES[theirs]}): "
                                f"a later layer")
            if (module.startswith("backbones.") and target.startswith("backbones.")
                    and module not in SHARED_BACKBONE_MODULES and target not in SHARED_BACKBONE_MODULES):
                problems.append(f"{module} imports {target}: a backbone imports another backbone (share code "
                                f"through {', '.join(sorted(SHARED_BACKBONE_MODULES))})")
    return problems


def test_no_module_imports_a_later_layer():
    problems = [p for p in violations(project_sources()) if "another backbone" not in p]
    assert not problems, "\n".join(problems)


def test_no_backbone_imports_another_backbone():
    # Passes once the shared Gaussian-map pieces live in backbones/base.py (issue 13 item 1).
    problems = [p for p in violations(project_sources()) if "another backbone" in p]
    assert not problems, "\n".join(problems)


# --- the checker itself -----------------------------------------------------------------------------------

KNOWN = {"rawslam_exp": "", "rawslam_exp.config": "", "rawslam_exp.eval": "", "rawslam_exp.eval.trajectory": "",
         "rawslam_exp.records": "", "rawslam_exp.records.rundir": "", "rawslam_exp.report": "",
         "rawslam_exp.engine": "", "rawslam_exp.engine.render": "", "rawslam_exp.engine.render.fast": "",
         "rawslam_exp.bench": "", "rawslam_exp.bench.raster": "", "backbones": "", "backbones.schemas": "",
         "backbones.monogs": "", "backbones.splatam": ""}
PACKAGES_OF_KNOWN = {"rawslam_exp", "rawslam_exp.eval", "rawslam_exp.records", "rawslam_exp.report",
                     "rawslam_exp.engine", "rawslam_exp.engine.render", "rawslam_exp.bench", "backbones"}


@pytest.mark.parametrize("module, source, expected", [
    # the edges this test was written against (issue 13)
    ("rawslam_exp.eval.trajectory", "from rawslam_exp import report\n", "imports rawslam_exp.report"),
    ("rawslam_exp.records.rundir", "import importlib\nimportlib.import_module('rawslam_exp.report')\n",
     "imports rawslam_exp.report"),
    ("rawslam_exp.config", "def f():\n    from backbones.schemas import SCHEMAS\n", "imports backbones.schemas"),
    ("rawslam_exp.eval.trajectory", "from ..records import rundir\n", "imports rawslam_exp.records.rundir"),
    ("rawslam_exp.engine.render.fast", "TABLE = {'x': 'backbones.monogs:MonoGSBackbone'}\n",
     "imports backbones.monogs"),
    ("backbones.splatam", "from backbones.monogs import MonoGSBackbone\n", "another backbone"),
])
def test_checker_finds_a_backward_edge(module, source, expected):
    problems = violations({**KNOWN, module: source}, PACKAGES_OF_KNOWN)
    assert len(problems) == 1 and expected in problems[0], problems


@pytest.mark.parametrize("module, source", [
    ("rawslam_exp.report", "from rawslam_exp.records import rundir\nfrom rawslam_exp.eval import trajectory\n"),
    ("rawslam_exp.bench", "BENCHMARKS = {'raster': 'rawslam_exp.bench.raster'}\n"),  # a dispatcher, same layer
    ("backbones.splatam", "from backbones.schemas import SCHEMAS\nfrom backbones import Backbone\n"),
    ("backbones", "REGISTRY = {'monogs': 'backbones.monogs:MonoGSBackbone'}\n"),  # the registry names them all
    ("rawslam_exp.eval.trajectory", "NOTE = 'see rawslam_exp.report for the tables'\n"),  # prose, not a name
])
def test_checker_accepts_forward_and_same_layer_edges(module, source):
    assert violations({**KNOWN, module: source}, PACKAGES_OF_KNOWN) == []


def test_checker_requires_every_module_in_the_table():
    problems = violations({**KNOWN, "rawslam_exp.newthing": ""}, PACKAGES_OF_KNOWN)
    assert problems == ["rawslam_exp.newthing: not in the layer table of tests/test_layers.py"]
