"""Table specifications: ``reports/<table>.yaml`` (rows, columns, directions, rank groups) as typed objects.

A spec is data: a row is a set of recorded params (the MLflow record contract) that a seed run must match, so
adding a row, a column or a scene never needs code. ``reports/metrics.yaml`` holds how each contract metric
prints (label, LaTeX, direction, digits).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

REPORTS_DIR = Path(__file__).resolve().parents[2] / "reports"
#: the paper's tables (each with its published values) and the synthetic study's own (issue 9)
PAPER_TABLES = ("main", "tum", "across_models", "ablation", "ate_per_scene", "render_per_scene",
                "ablation_per_scene", "mlp", "dataset")
STUDY_TABLES = ("stressors", "stressors_per_scene", "synthetic_ablation", "synthetic_ablation_per_scene",
                "gt_mapping")
TABLES = PAPER_TABLES + STUDY_TABLES
# ate_paper_cm: each backbone's own upstream protocol (eval/trajectory.py::ate_paper), what --compare-published uses
ATE_METRICS = ("ate_rmse_cm", "ate_rmse_kf_cm", "ate_mean_cm", "ate_paper_cm")
PALETTES = {  # rank 1, 2, 3 cell colours (paper, Experiments: HDR greens, LDR reds)
    "hdr": ("99E4B0", "d8fcdb", "fffbda"),
    "ldr": ("FF9999", "FCDFD8", "fffbda"),
}


class SpecError(ValueError):
    """A table specification is malformed; the message names the file and the key."""


@dataclass
class Metric:
    name: str
    label: str
    tex: str
    better: str  # "lower" | "higher"
    digits: int

    @property
    def arrow(self) -> str:
        return "↓" if self.better == "lower" else "↑"

    @property
    def tex_arrow(self) -> str:
        return r"$\downarrow$" if self.better == "lower" else r"$\uparrow$"


@dataclass
class Block:
    """A column group filled from its own runs (the ablation's LDR = 8 bit and HDR = 16 bit halves)."""

    name: str
    columns: list[str]
    match: dict[str, str] = field(default_factory=dict)
    palette: str | None = None  # overrides the row group's palette
    label: str | None = None


@dataclass
class Row:
    key: str
    label: str
    match: dict[str, str]
    group: str | None = None
    block_match: dict[str, dict[str, str]] = field(default_factory=dict)
    toggles: list[Any] = field(default_factory=list)
    rank: bool = True
    section: bool = False  # a rule above this row
    columns: list[str] | None = None  # per_scene: the metrics this row prints (default: the block's)
    tex: str | None = None


@dataclass
class TableSpec:
    name: str
    title: str
    layout: str  # summary | per_scene | dataset
    path: Path
    paper_label: str = ""
    dataset: str | None = None
    scenes: list[str] = field(default_factory=list)
    exclude_scenes: list[str] = field(default_factory=list)
    sweeps: list[str] = field(default_factory=list)
    published: Path | None = None
    reference: str | None = None
    blocks: list[Block] = field(default_factory=list)
    rows: list[Row] = field(default_factory=list)
    groups: dict[str, dict] = field(default_factory=dict)
    toggles: list[str] = field(default_factory=list)
    toggles_tex: list[str] = field(default_factory=list)
    common_subset: list[str] = field(default_factory=list)
    plot: list[str] = field(default_factory=list)  # metrics drawn as grouped bars (rows × blocks) in TABLE.png
    # datasets shown when the store has no run of ``dataset`` (smoke sweeps run on synthetic scenes); a real
    # dataset never stands in for another (a TUM table never shows RawSLAM runs)
    fallback_datasets: list[str] = field(default_factory=lambda: ["synthetic"])
    # read only the runs of ``sweeps`` (their ``rawslam.sweep`` tag): where sweeps of one experiment run the same
    # configuration under another protocol (the study's stressors at 150 frames, its ablation at 300), a cell
    # must not take another sweep's run of the same (scene, seed)
    runs_from_sweeps: bool = False

    def reference_for(self, row: Row) -> str | None:
        """The row a row's comparisons are made against: its group's ``reference`` where the group names one
        (``groups: {LDR: {reference: baseline_ldr}}``: an 8-bit row is compared with the 8-bit baseline, not
        with a 16-bit row whose PSNR is measured against another ground truth), else the table's."""
        return self.groups.get(row.group or "", {}).get("reference", self.reference)

    def palette(self, block: Block, row: Row) -> str:
        if block.palette:
            return block.palette
        return str(self.groups.get(row.group or "", {}).get("palette", "hdr"))

    def with_ate(self, ate: str) -> "TableSpec":
        """The same table with its ATE columns reading ``ate`` (``--ate``)."""
        if ate not in ATE_METRICS:
            raise SpecError(f"--ate: expected one of {', '.join(ATE_METRICS)}, got {ate!r}")
        if ate == "ate_rmse_cm":
            return self
        swap = lambda cols: [ate if c == "ate_rmse_cm" else c for c in cols] if cols is not None else None  # noqa: E731
        import copy

        out = copy.deepcopy(self)
        for b in out.blocks:
            b.columns = swap(b.columns)
        for r in out.rows:
            r.columns = swap(r.columns)
        out.common_subset = swap(out.common_subset)
        return out


def _strs(d: Any, where: str) -> dict[str, str]:
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise SpecError(f"{where}: expected a mapping of param -> value, got {d!r}")
    # params come back from MLflow as strings; booleans are recorded lower case (contract)
    return {str(k): (str(v).lower() if isinstance(v, bool) else str(v)) for k, v in d.items()}


def load_metrics(reports_dir: Path = REPORTS_DIR) -> dict[str, Metric]:
    path = reports_dir / "metrics.yaml"
    data = yaml.safe_load(path.read_text())
    out = {}
    for name, m in data.items():
        better = m.get("better")
        if better not in ("lower", "higher"):
            raise SpecError(f"{path}: {name}.better must be 'lower' or 'higher', got {better!r}")
        out[name] = Metric(name, m.get("label", name), m.get("tex", m.get("label", name)), better,
                           int(m.get("digits", 2)))
    return out


def _raw(name: str, reports_dir: Path) -> tuple[Path, dict]:
    path = reports_dir / f"{name}.yaml"
    if not path.is_file():
        raise SpecError(f"no table specification {path} (tables: {', '.join(TABLES)})")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise SpecError(f"{path}: expected a mapping")
    return path, data


def load_spec(name: str, reports_dir: Path | str = REPORTS_DIR) -> TableSpec:
    reports_dir = Path(reports_dir)
    path, data = _raw(name, reports_dir)
    metrics = load_metrics(reports_dir)
    layout = data.get("layout", "summary")
    if layout not in ("summary", "per_scene", "dataset"):
        raise SpecError(f"{path}: layout must be summary, per_scene or dataset, got {layout!r}")
    if "rows_from" in data:  # share rows with another table (ablation_per_scene uses ablation's)
        _, other = _raw(str(data["rows_from"]), reports_dir)
        for key in ("rows", "toggles", "toggles_tex", "groups"):
            data.setdefault(key, other.get(key))
    spec = TableSpec(name=name, title=str(data.get("title", name)), layout=layout, path=path,
                     paper_label=str(data.get("paper_label", "")), dataset=data.get("dataset"),
                     scenes=[str(s) for s in data.get("scenes") or []],
                     exclude_scenes=[str(s) for s in data.get("exclude_scenes") or []],
                     sweeps=[str(s) for s in data.get("sweeps") or []],
                     published=(reports_dir / data["published"]) if data.get("published") else None,
                     reference=data.get("reference"), groups=dict(data.get("groups") or {}),
                     toggles=list(data.get("toggles") or []),
                     toggles_tex=list(data.get("toggles_tex") or data.get("toggles") or []),
                     common_subset=list(data.get("common_subset") or []), plot=list(data.get("plot") or []),
                     fallback_datasets=[str(d) for d in data.get("fallback_datasets", ["synthetic"]) or []],
                     runs_from_sweeps=bool(data.get("runs_from_sweeps", False)))
    if spec.runs_from_sweeps and not spec.sweeps:
        raise SpecError(f"{path}: runs_from_sweeps needs the table's 'sweeps'")
    if layout == "dataset":
        return spec
    if data.get("blocks"):
        for i, b in enumerate(data["blocks"]):
            spec.blocks.append(Block(name=str(b["name"]), columns=list(b["columns"]),
                                     match=_strs(b.get("match"), f"{path}: blocks[{i}].match"),
                                     palette=b.get("palette"), label=b.get("label")))
    else:
        if not data.get("columns"):
            raise SpecError(f"{path}: needs 'columns' (or 'blocks')")
        spec.blocks.append(Block(name="", columns=list(data["columns"])))
    block_names = {b.name for b in spec.blocks}
    for i, r in enumerate(data.get("rows") or []):
        where = f"{path}: rows[{i}]"
        if "key" not in r or "match" not in r:
            raise SpecError(f"{where}: each row needs 'key' and 'match'")
        bm = {str(k): _strs(v, f"{where}.block_match.{k}") for k, v in (r.get("block_match") or {}).items()}
        unknown = set(bm) - block_names
        if unknown:
            raise SpecError(f"{where}.block_match: unknown block(s) {sorted(unknown)} (blocks: {sorted(block_names)})")
        if r.get("group") is not None and spec.groups and r["group"] not in spec.groups:
            raise SpecError(f"{where}.group: {r['group']!r} is not in groups {sorted(spec.groups)}")
        toggles = list(r.get("toggles") or [])
        if spec.toggles and len(toggles) != len(spec.toggles):
            raise SpecError(f"{where}.toggles: expected {len(spec.toggles)} values, got {toggles!r}")
        spec.rows.append(Row(key=str(r["key"]), label=str(r.get("label", r["key"])),
                             match=_strs(r["match"], f"{where}.match"), group=r.get("group"), block_match=bm,
                             toggles=toggles, rank=bool(r.get("rank", True)), section=bool(r.get("section", False)),
                             columns=list(r["columns"]) if r.get("columns") else None, tex=r.get("tex")))
    keys = [r.key for r in spec.rows]
    if len(set(keys)) != len(keys):
        raise SpecError(f"{path}: row keys must be unique, got {keys}")
    for b in spec.blocks:
        for c in b.columns + spec.common_subset + spec.plot:
            if c not in metrics:
                raise SpecError(f"{path}: column {c!r} is not in reports/metrics.yaml")
    if spec.reference is not None and spec.reference not in keys:
        raise SpecError(f"{path}: reference {spec.reference!r} is not a row key ({', '.join(keys)})")
    for g, opts in spec.groups.items():
        ref = (opts or {}).get("reference")
        if ref is not None and ref not in keys:
            raise SpecError(f"{path}: groups.{g}.reference {ref!r} is not a row key ({', '.join(keys)})")
    return spec
