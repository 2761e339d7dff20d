r"""Rendering a ``TableResult``: LaTeX (booktabs, ``\cellcolor`` ranks), Markdown (bold / underline / italic
ranks) and CSV (unrounded).

LaTeX preamble the fragments compile with (also written at the top of every ``.tex`` as a comment)::

    \usepackage[table]{xcolor}   % \cellcolor, \textcolor; [table] loads colortbl
    \usepackage{booktabs,colortbl}
    \usepackage{pifont}          % \ding{51} (check mark), \ding{55} (cross)

Ranks: first / second / third best per column within each rank group — HDR greens 99E4B0 / d8fcdb / fffbda
(bold, underline, plain), LDR reds FF9999 / FCDFD8 / fffbda. A failed-scene count prints in red beside the row
label, as the paper's "(N)"; a scene whose seeds all failed prints FAIL in red.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from rawslam_exp.report.aggregate import FAIL, MISSING, OK, Entry, TableResult
from rawslam_exp.report.published import paper_value
from rawslam_exp.report.spec import PALETTES

LATEX_PREAMBLE = (r"\usepackage[table]{xcolor}" "\n" r"\usepackage{booktabs,colortbl}" "\n" r"\usepackage{pifont}" "\n")
MD_DASH, TEX_DASH = "–", "-"


@dataclass
class Cell:
    text: str = ""  # already formatted (plain), or a label
    tex: str | None = None  # LaTeX text when it differs from ``text`` (labels, toggles)
    rank: int | None = None
    palette: str = "hdr"
    fail: bool = False
    number: bool = False


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float, np.floating)) and math.isfinite(v)


def fmt(v, digits: int, *, signed: bool = False) -> str:
    if not _finite(v):
        return ""
    return f"{v:+.{digits}f}" if signed else f"{v:.{digits}f}"


_TEX_ESC = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{",
            "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "µ": r"$\mu$", "Δ": r"$\Delta$",
            "τ": r"$\tau$", "–": "--"}


def tex_escape(s: str) -> str:
    return "".join(_TEX_ESC.get(ch, ch) for ch in str(s))


def _toggle(v) -> Cell:
    if v == "*" or v == "asterisk":
        return Cell("*", "*")
    if bool(v):
        return Cell("✓", r"\textcolor{green!50!black}{\ding{51}}")
    return Cell("✗", r"\textcolor{red}{\ding{55}}")


def _failed_suffix(counts: list[tuple[str, int]]) -> tuple[str, str]:
    counts = [(b, n) for b, n in counts if n]
    if not counts:
        return "", ""
    if len(counts) == 1 and not counts[0][0]:
        n = counts[0][1]
        return f" ({n} failed)", rf" (\textcolor{{red}}{{\textbf{{{n}}}}})"
    md = ", ".join(f"{b} {n}" for b, n in counts)
    tx = ", ".join(rf"{tex_escape(b)} \textcolor{{red}}{{\textbf{{{n}}}}}" for b, n in counts)
    return f" ({md} failed)", f" ({tx})"


def _label_cell(res: TableResult, entries: list[Entry]) -> Cell:
    row = entries[0].row
    md, tx = _failed_suffix([(e.block.name if len(res.spec.blocks) > 1 else "", e.n_failed_scenes) for e in entries])
    return Cell(row.label + md, (row.tex or tex_escape(row.label)) + tx)


def _value(e: Entry | None, m: str, where: str, digits: int) -> Cell:
    if e is None or m not in e.columns:
        return Cell(number=True)
    if where == "mean":
        v = e.summary.get(m)
    else:
        state = e.per_scene.at[where, "state"]
        if state == FAIL:
            return Cell("FAIL", r"\textcolor{red}{FAIL}", fail=True)
        if state == MISSING:
            return Cell(number=True)
        v = e.per_scene.at[where, m]
    return Cell(fmt(v, digits), rank=e.ranks.get((m, where)), palette=e.palette, number=True)


def _rows_with_entries(res: TableResult):
    """Spec rows in order, each with its entries by block name (rows without runs left out)."""
    out = []
    for row in res.spec.rows:
        by_block = {e.block.name: e for e in res.entries if e.row.key == row.key}
        if by_block:
            out.append((row, by_block))
    return out


def _show_common(res: TableResult, m: str) -> bool:
    return any(set(e.ok_scenes()) != set(res.common_scenes) for e in res.entries if m in e.columns)


def build_grid(res: TableResult, compare: bool = False) -> tuple[list[list[Cell]], list[list[Cell]], list[bool]]:
    """(header rows, body rows, section-rule-before flags) shared by the LaTeX and Markdown writers."""
    spec, metrics = res.spec, res.metrics
    multi_block = len(spec.blocks) > 1
    has_toggles = bool(spec.toggles)
    head_top: list[Cell] = []
    head: list[Cell] = []
    body: list[list[Cell]] = []
    rules: list[bool] = []
    pre = [Cell("Method", "Method")]
    if has_toggles:
        pre += [Cell(t, tx) for t, tx in zip(spec.toggles, spec.toggles_tex)]

    if spec.layout == "summary":
        head = list(pre)
        head_top = [Cell("") for _ in pre]
        for b in spec.blocks:
            n0 = len(head)
            for m in b.columns:
                met = metrics[m]
                head.append(Cell(f"{met.label} {met.arrow}", f"{met.tex} {met.tex_arrow}"))
                if compare:
                    head += [Cell("paper", "paper"), Cell("Δ", r"$\Delta$")]
            for m in spec.common_subset:
                if m in b.columns and _show_common(res, m):
                    k = len(res.common_scenes)
                    head.append(Cell(f"{metrics[m].label} {metrics[m].arrow}, common {k}",
                                     f"{metrics[m].tex} {metrics[m].tex_arrow}, common {k}"))
            head_top += [Cell(b.label or b.name)] + [Cell(None) for _ in range(len(head) - n0 - 1)]
        for row, by_block in _rows_with_entries(res):
            line = [_label_cell(res, list(by_block.values()))]
            if has_toggles:
                line += [_toggle(v) for v in row.toggles]
            for b in spec.blocks:
                e = by_block.get(b.name)
                for m in b.columns:
                    d = metrics[m].digits
                    line.append(_value(e, m, "mean", d))
                    if compare:
                        p = paper_value(res.published, e, m) if e is not None else float("nan")
                        ours = e.summary.get(m) if e is not None and m in e.columns else float("nan")
                        line += [Cell(fmt(p, d), number=True),
                                 Cell(fmt(ours - p if _finite(ours) and _finite(p) else None, d, signed=True),
                                      number=True)]
                for m in spec.common_subset:
                    if m in b.columns and _show_common(res, m):
                        line.append(Cell(fmt(e.common.get(m) if e else None, metrics[m].digits), number=True))
            body.append(line)
            rules.append(row.section)
        return ([head_top, head] if multi_block else [head]), body, rules

    # per_scene: scenes as columns plus the mean (and the common-subset mean when it differs)
    any_multi_metric = any(len(e.columns) > 1 for e in res.entries)
    show_common = any(_show_common(res, m) for e in res.entries for m in e.columns)
    head = ([Cell("Image", "Image")] if multi_block else []) + list(pre)
    if any_multi_metric:
        head.append(Cell("Metric", "Metric"))
    head += [Cell(s, tex_escape(s.replace("_", " "))) for s in res.scenes] + [Cell("Mean", r"\textbf{Mean}")]
    if show_common:
        head.append(Cell(f"Common ({len(res.common_scenes)})", f"Common ({len(res.common_scenes)})"))
    for bi, b in enumerate(spec.blocks):
        first_in_block = True
        for row, by_block in _rows_with_entries(res):
            e = by_block.get(b.name)
            if e is None:
                continue
            for mi, m in enumerate(e.columns):
                met = metrics[m]
                lead = []
                if multi_block:
                    lead.append(Cell(b.label or b.name) if first_in_block else Cell(""))
                lead.append(_label_cell(res, [e]) if mi == 0 else Cell(""))
                if has_toggles:
                    lead += [_toggle(v) for v in row.toggles] if mi == 0 else [Cell("") for _ in row.toggles]
                if any_multi_metric:
                    lead.append(Cell(f"{met.label} {met.arrow}", f"{met.tex} {met.tex_arrow}"))
                line = lead + [_value(e, m, s, met.digits) for s in res.scenes] + [_value(e, m, "mean", met.digits)]
                if show_common:
                    line.append(Cell(fmt(e.common.get(m), met.digits), number=True))
                body.append(line)
                rules.append((row.section and mi == 0) or (first_in_block and bi > 0))
                first_in_block = False
                if compare:
                    pv = [paper_value(res.published, e, m, s) for s in res.scenes] + [paper_value(res.published, e, m)]
                    ov = [e.per_scene.at[s, m] if e.per_scene.at[s, "state"] == OK else float("nan")
                          for s in res.scenes] + [e.summary.get(m)]
                    pad = [Cell("") for _ in lead]
                    pad[len(lead) - 1] = Cell("paper", "paper")
                    body.append(pad + [Cell(fmt(p, met.digits), number=True) for p in pv]
                                + ([Cell("")] if show_common else []))
                    rules.append(False)
                    pad = [Cell("") for _ in lead]
                    pad[len(lead) - 1] = Cell("Δ", r"$\Delta$")
                    body.append(pad + [Cell(fmt(o - p if _finite(o) and _finite(p) else None, met.digits, signed=True),
                                            number=True) for o, p in zip(ov, pv)] + ([Cell("")] if show_common else []))
                    rules.append(False)
    return [head], body, rules


def caption_text(res: TableResult, compare: bool) -> str:
    parts = [res.spec.title + "."]
    if res.experiment:
        parts.append(f"Experiment {res.experiment}" + (f", sweep {res.sweep}." if res.sweep else "."))
    parts += [n[0].upper() + n[1:] + "." for n in res.notes]
    if not res.entries:
        parts.append("No runs match this table.")
    if compare and res.kendall is not None and len(res.kendall):
        taus = [f"{(r.block + ' ') if r.block else ''}{res.metrics[r.metric].label} {r.kendall_tau:.2f} (n={r.n_rows})"
                for r in res.kendall.itertuples() if _finite(r.kendall_tau)]
        if taus:
            parts.append("Kendall τ vs the paper's row order: " + "; ".join(taus) + ".")
    return " ".join(parts)


def _md_cell(c: Cell) -> str:
    t = c.text or ("" if not c.number else MD_DASH)
    if not c.number:
        t = t.replace("*", "\\*")  # a literal asterisk (the ablation's), not emphasis
    if c.text and c.rank == 1:
        t = f"**{t}**"
    elif c.text and c.rank == 2:
        t = f"<u>{t}</u>"
    elif c.text and c.rank == 3:
        t = f"*{t}*"
    return t.replace("|", "\\|")


def to_markdown(res: TableResult, compare: bool = False) -> str:
    heads, body, _ = build_grid(res, compare)
    head = heads[-1]
    if len(heads) > 1:  # block names folded into the column names ("LDR ATE RMSE (cm) ↓")
        block, names = None, []
        for top, c in zip(heads[0], head):
            if top.text is not None:
                block = top.text or None
            names.append(f"{block} {c.text}" if block else c.text)
        head = [Cell(n) for n in names]
    lines = [f"**{res.spec.title}**", ""]
    lines.append("| " + " | ".join(c.text.replace("|", "\\|") for c in head) + " |")
    numeric = [any(line[i].number for line in body) for i in range(len(head))]
    lines.append("|" + "|".join("---:" if num else ":---" for num in numeric) + "|")
    for line in body:
        lines.append("| " + " | ".join(_md_cell(c) for c in line) + " |")
    lines += ["", caption_text(res, compare),
              "Ranks per column within each rank group: **first**, <u>second</u>, *third*; FAIL: every seed failed; "
              "–: no value (no runs, or the metric was not computed).", ""]
    return "\n".join(lines)


def _tex_cell(c: Cell) -> str:
    if c.text is None:
        return ""
    t = c.tex if c.tex is not None else tex_escape(c.text)
    if c.number and not c.text:
        return TEX_DASH
    if c.rank in (1, 2, 3):
        colour = PALETTES.get(c.palette, PALETTES["hdr"])[c.rank - 1]
        t = {1: rf"\textbf{{{t}}}", 2: rf"\underline{{{t}}}", 3: t}[c.rank]
        t = rf"\cellcolor[HTML]{{{colour}}}{t}"
    return t


def to_latex(res: TableResult, compare: bool = False) -> str:
    heads, body, rules = build_grid(res, compare)
    ncol = len(heads[-1])
    out = ["% Generated by `python -m rawslam_exp.report " + res.spec.name + "`. Preamble:"]
    out += ["%   " + line for line in LATEX_PREAMBLE.strip().splitlines()]
    out += [r"\begin{table}[t]", r"\centering", r"\footnotesize",
            r"\caption{" + tex_escape(caption_text(res, compare)) + "}",
            r"\label{tab:repro:" + res.spec.name + "}",
            r"\begin{tabular}{l" + "c" * (ncol - 1) + "}",
            r"\toprule"]
    if len(heads) > 1:
        top, i = heads[0], 0
        cells, rule_cols = [], []
        while i < ncol:
            c = top[i]
            j = i + 1
            while j < ncol and top[j].text is None:
                j += 1
            if c.text:
                cells.append(rf"\multicolumn{{{j - i}}}{{c}}{{\textbf{{{tex_escape(c.text)}}}}}")
                rule_cols.append(rf"\cmidrule(lr){{{i + 1}-{j}}}")
            else:
                cells += [""] * (j - i)
            i = j
        out.append(" & ".join(cells) + r" \\")
        out.append(" ".join(rule_cols))
    out.append(" & ".join(_tex_cell(c) for c in heads[-1]) + r" \\")
    out.append(r"\midrule")
    for k, (line, rule) in enumerate(zip(body, rules)):
        if rule and k > 0:
            out.append(r"\midrule")
        out.append(" & ".join(_tex_cell(c) for c in line) + r" \\")
    if not body:
        out.append(r"\multicolumn{" + str(ncol) + r"}{c}{no runs} \\")
    out += [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
    return "\n".join(out)


def _all_metrics(res: TableResult) -> list[str]:
    cols: list[str] = []
    for b in res.spec.blocks:
        for m in b.columns:
            if m not in cols:
                cols.append(m)
    return cols


def to_frame(res: TableResult, compare: bool = False) -> pd.DataFrame:
    """The CSV: ``method, bitdepth, [scene,] <metrics>, n_runs, n_failed_runs, n_failed_scenes`` (unrounded);
    per-scene tables add one ``scene = mean`` line per method. ``--compare-published`` appends
    ``<metric>_paper`` and ``<metric>_delta``."""
    metrics = _all_metrics(res)
    per_scene = res.spec.layout == "per_scene"
    recs = []
    for e in res.entries:
        wheres = [*res.scenes, "mean"] if per_scene else ["mean"]
        for w in wheres:
            rec = {"method": e.row.key, "bitdepth": e.bitdepth}
            if per_scene:
                rec["scene"] = w
            for m in metrics:
                if m not in e.columns:
                    rec[m] = np.nan
                elif w == "mean":
                    rec[m] = e.summary.get(m, np.nan)
                else:
                    rec[m] = e.per_scene.at[w, m] if e.per_scene.at[w, "state"] == OK else np.nan
            if w == "mean":
                rec.update(n_runs=e.n_runs, n_failed_runs=e.n_failed_runs, n_failed_scenes=e.n_failed_scenes)
            else:
                ps = e.per_scene.loc[w]
                rec.update(n_runs=int(ps["n_runs"]), n_failed_runs=int(ps["n_failed_runs"]),
                           n_failed_scenes=int(ps["state"] == FAIL))
            if compare:
                for m in metrics:
                    p = paper_value(res.published, e, m, w if per_scene else None) if m in e.columns else np.nan
                    rec[f"{m}_paper"] = p
                    rec[f"{m}_delta"] = rec[m] - p if _finite(rec[m]) and _finite(p) else np.nan
            recs.append(rec)
    cols = ["method", "bitdepth"] + (["scene"] if per_scene else []) + metrics + ["n_runs", "n_failed_runs",
                                                                                 "n_failed_scenes"]
    if compare:
        cols += [f"{m}_{s}" for m in metrics for s in ("paper", "delta")]
    return pd.DataFrame.from_records(recs, columns=cols)


def to_csv(res: TableResult, compare: bool = False) -> str:
    return to_frame(res, compare).to_csv(index=False, float_format="%.10g")
