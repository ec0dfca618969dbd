"""Report assembly: the paper's tables and claims written as files, and the ``paper_figures`` README.

The tables are built by :mod:`metacomp_lite.reporting.paper_tables` (the
:class:`~metacomp_lite.reporting.table_layout.Table` object: :mod:`metacomp_lite.reporting.table_layout`) and the claims
checked by :mod:`metacomp_lite.reporting.paper_claims`; this module writes them (:func:`write_tables`) and assembles the
README of every table, figure and claim (:func:`write_readme`). It also re-exports the builders under the names the
notebooks and tests use (``report.table_1``, ``report.claims`` ...).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import pandas as pd

from ..method import atomic
from . import statistics as C
from .paper_claims import (claims, claims_frame, claims_from_tables, noise_floors, power_analysis,  # noqa: F401
                           verdict_text)
from ..study.result_store import REFERENCE_SOURCE, normalise_store  # noqa: F401
from .table_layout import (COARSE_REFERENCE_ROWS, CONDITION_TITLES, FILL_REFERENCE_ROWS, MEAN_COL,  # noqa: F401
                           METRIC_TITLES, MISSING, REFERENCE_NAMES, REFERENCE_ROWS, STD_COL, Table)
from .rerun_verdicts import read_rerun_noise, read_unstable  # noqa: F401
from .paper_tables import (CONTROL_ROW, SUPPLEMENTARY_BASE, SUPPLEMENTARY_VARIANTS, build_tables, table_1,  # noqa: F401
                           table_2, table_3, table_4, table_5, table_rules, table_supplementary)

__all__ = ["MISSING", "REFERENCE_ROWS", "FILL_REFERENCE_ROWS", "COARSE_REFERENCE_ROWS", "Table", "normalise_store",
           "table_1", "table_2", "table_3", "table_4", "table_5", "table_rules", "build_tables", "claims", "claims_from_tables",
           "claims_frame", "write_tables", "write_readme", "read_rerun_noise", "read_unstable"]


#: how a claim is decided, as the claims file and the README say it (metacomp_lite/reporting/statistics.py)
CLAIM_RULE = ("paired differences with a 95 % interval over the seeds (the trained models: a Student-t interval of "
              "the per-seed paired means; one seed: the videos of that one model, which does not cover training "
              "noise); the interval must clear a noise band: for two different trained models the noise floor of the "
              "null row (L_f continued with a 1e-7 weight jitter), for every comparison the rerun floor (how far "
              "other CPU kernels move it, when measured), whichever is larger")


def write_tables(store: pd.DataFrame, out_dir: str | os.PathLike,
                 rerun_noise: Mapping[str, Any] | None = None,
                 unstable: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Write every table (``<name>.csv`` numeric long frame, ``.md`` and ``.tex`` display) and the claims.

    Files: ``table_1``, ``table_1_real``, ``table_2`` ... ``table_5`` (each ``.csv/.md/.tex``),
    ``claims.csv`` and ``claims.md``; each is written atomically.

    Args:
        store: the result store DataFrame.
        out_dir: the destination folder (created).
        rerun_noise: the rerun floor's measurement (:func:`read_rerun_noise`); None: the null row's floor alone.
        unstable: the claims whose verdict changed between the rerun check's runs (:func:`read_unstable`): ties.
    Returns:
        ``{"tables": {name: Table}, "claims": [dict], "files": [Path]}``.
    """
    out = Path(out_dir)
    tables = build_tables(store)
    claim_list = claims_from_tables(tables, rerun_noise=rerun_noise, unstable=unstable)
    files: list[Path] = []
    for name, t in tables.items():
        for ext, text in (("csv", t.to_csv()), ("md", f"**{t.title}.** {t.caption}\n\n{t.to_markdown()}\n"),
                          ("tex", t.to_latex())):
            path = out / f"{name}.{ext}"
            atomic.write_text(path, text)
            files.append(path)
    cf = claims_frame(claim_list)
    atomic.write_text(out / "claims.csv", cf.to_csv(index=False))
    md = cf[["id", "claim", "table", "ours", "evidence", "paper", "paper_evidence"]].to_markdown(
        index=False, disable_numparse=True)
    n = C.counts(claim_list)
    head = ("**Claims of Sec. IV**, decided on our numbers by " + CLAIM_RULE + " (holds: the whole interval is below "
            "-floor; fails: the whole interval is above +floor; tie: otherwise, with the smallest detectable effect; "
            f"metacomp_lite/reporting/statistics.py), and checked strictly on the paper's printed numbers. Ours: {n['holds']} hold, "
            f"{n['fails']} fail, {n['tie']} tie, {n['n/a']} n/a of {len(claim_list)}.\n\n")
    head += _rerun_line(rerun_noise) + "\n\n"
    if unstable:
        head += ("Called ties because their verdict changed between the rerun check's two runs (with the rerun floor): "
                 + "; ".join(f"{k} ({v})" for k, v in unstable.items()) + ".\n\n")
    floors = noise_floors(tables)
    if floors:
        head += "Noise floors (the null row against the control): " + "; ".join(
            nf["text"] for nf in floors.values()) + "\n\n"
    atomic.write_text(out / "claims.md", head + md + "\n")
    files += [out / "claims.csv", out / "claims.md"]
    power = power_analysis(tables, rerun_noise=rerun_noise)
    if len(power):
        atomic.write_text(out / "power.csv", power.to_csv(index=False))
        files.append(out / "power.csv")
    return {"tables": tables, "claims": claim_list, "files": files}


def _rerun_line(rerun_noise: Mapping[str, Any] | None) -> str:
    """One line on the rerun floor: measured for which tables, and the RMSE noise of a model there."""
    if not rerun_noise:
        return ("Rerun floor: not measured (no `rerun_check/rerun_noise.json`; `make rerun-check` measures it): the null "
                "row's floor decides alone.")
    parts = []
    for name, metrics in sorted(rerun_noise.items()):
        fam = metrics.get("RMSE", {})
        parts.append(f"{name} " + ", ".join(f"{k} {v * 100:.2f} %" for k, v in sorted(fam.items())))
    return ("Rerun floor (`make rerun-check`: the RMS relative move under other CPU kernels, RMSE, of one trained "
            "model (`model`: the rows with CoarseNet, `no_coarse`: the (-) rows) and of a paired difference "
            "(`pair_same`: two rows of one model, `pair_between`: two models); a difference's floor is 1.96 x its "
            "pair's move / sqrt(seeds), or its rows' moves combined where no pair was measured): "
            + "; ".join(parts) + ".")


def _floor_lines(tables: Mapping[str, Any], rerun_noise: Mapping[str, Any] | None = None) -> list[str]:
    """The README's lines on the noise floor and the power of the design (none without the supplementary table);
    with ``rerun_noise``, the power beyond the rerun floor too."""
    floors = noise_floors(tables) if "table_s1" in tables else {}
    if not floors or not any(math.isfinite(nf["floor"]) for nf in floors.values()):
        return []
    out = ["**Noise floor** (the null row L_f-NULL+OA against the control L_f+OA): "
           + "; ".join(nf["text"] for nf in floors.values()) + ".", ""]
    power = power_analysis(tables, rerun_noise=rerun_noise)
    if len(power):
        cols = ["comparison", "diff", "seeds", "videos", "sd_seed", "sd_video"] + [
            c for c in power.columns if c.startswith("detectable") and c.endswith("(%)")]
        out += ["**Power** ([power.csv](power.csv)): the paired differences' standard deviation between trained models "
                "(`sd_seed`) and between videos of one model (`sd_video`), mm, and the smallest RMSE difference (% of "
                "the control) that the seed-level interval detects at 95 % with 80 % power, per design (seeds x "
                "videos):", "", power[cols].to_markdown(index=False, floatfmt=".2f"), ""]
        beyond = [c for c in power.columns if c.startswith(("beyond rerun floor", "seeds for"))]
        if beyond:
            out += ["Beyond the rerun floor (the band rule: the interval must also clear 1.96 x the measured move of a "
                    "difference of two models under other CPU kernels / sqrt(seeds)), the smallest detectable "
                    "difference (% of the control) per design, and the fewest seeds at this store's videos that "
                    "resolve the target difference:", "",
                    power[["comparison", *beyond]].to_markdown(index=False, floatfmt=".2f"), ""]
    return out


def _provenance_line(provenance: Mapping[str, Any] | str | None) -> str:
    if provenance is None:
        return "Provenance: not given."
    if isinstance(provenance, str):
        return f"Provenance: {provenance}"
    parts = []
    for k, v in provenance.items():
        if isinstance(v, float):
            v = f"{v:.0f}" if k.endswith("seconds") and math.isfinite(v) else f"{v:g}"
        parts.append(f"{k} = {v}")
    return "Provenance: " + ", ".join(parts) + "."


def write_readme(out_dir: str | os.PathLike, tables: Mapping[str, Any], claims: Sequence[Mapping[str, Any]],
                 figures: Mapping[str, Any], provenance: Mapping[str, Any] | str | None = None, *,
                 title: str = "MetaComp-lite: the paper's tables and figures, reproduced",
                 rerun_noise: Mapping[str, Any] | None = None) -> Path:
    """Write ``<out_dir>/README.md``: every table inline, every figure linked, the claims, the provenance.

    Args:
        out_dir: the figures folder (``paper_figures``); links are relative to it.
        tables: ``{name: Table}`` (:class:`metacomp_lite.reporting.report_writer.Table`: ``title``, ``caption``, ``summary``,
            ``to_markdown()``); its files are expected as ``<name>.csv`` / ``.tex`` beside the README.
        claims: the list of :func:`metacomp_lite.reporting.report_writer.claims`.
        figures: ``{name: path}`` (the PNG or the stem written by
            :func:`metacomp_lite.reporting.paper_figures.save_figure`) or
            ``{name: {"path": ..., "text": ...}}``; without a text the paper's figure text of
            :data:`metacomp_lite.reporting.paper_figures.FIGURE_TEXT` is used.
        provenance: ``{"profile", "commit", "date", "seconds", ...}`` or a line of text.
        title: the page title.
        rerun_noise: the rerun floor's measurement (:func:`read_rerun_noise`), for the power beyond it; None: none.
    Returns:
        The README path.
    """
    from .paper_figures import FIGURE_TEXT  # noqa: PLC0415 - the figures' texts (matplotlib is imported with them)

    out = Path(out_dir)
    lines = [f"# {title}", "", _provenance_line(provenance), ""]
    if claims:
        n = len(claims)
        verdicts = [c.get("verdict") or verdict_text(c.get("holds")) for c in claims]
        count = {v: verdicts.count(v) for v in ("holds", "fails", "tie", "n/a")}
        paper = sum(c.get("paper_holds") is True for c in claims)
        lacking = f", {count['n/a']} lack cells" if count["n/a"] else ""
        lines += ["## Claims of Sec. IV", "",
                  f"On our numbers **{count['holds']} of {n} claims hold, {count['fails']} fail and {count['tie']} "
                  f"tie**{lacking}: each claim is decided by " + CLAIM_RULE
                  + " (holds: the interval below 0 and the effect beyond the floor; fails: above 0 and beyond "
                  "the floor; tie: otherwise; a rank is decided the same way; docs/decisions.md, \"Claims decided by "
                  "statistics\"). On the paper's own numbers (strict "
                  f"comparisons, no CI) {paper} of {n} hold.", "",
                  *_floor_lines(tables, rerun_noise),
                  "| id | claim | table | ours | evidence (ours: difference [95 % CI]) | paper |",
                  "|---|---|---|---|---|---|"]
        for c, v in zip(claims, verdicts):
            cells = [str(c.get("id", "")), str(c.get("claim", "")), str(c.get("table", "")), v,
                     str(c.get("evidence", "")), verdict_text(c.get("paper_holds"))]
            lines.append("| " + " | ".join(x.replace("|", "/") for x in cells) + " |")
        lines.append("")
    lines += ["## Tables", ""]
    for name, t in tables.items():
        lines += [f"### {getattr(t, 'title', name)} (`{name}`)", "", getattr(t, "caption", ""), "",
                  getattr(t, "summary", ""), "", t.to_markdown(), "",
                  f"Files: [{name}.csv]({name}.csv) (numbers, long form) · [{name}.md]({name}.md) · "
                  f"[{name}.tex]({name}.tex)", ""]
    lines += ["## Figures", ""]
    for name, spec in figures.items():
        if isinstance(spec, Mapping):
            path, text = spec.get("path"), spec.get("text")
        else:
            path, text = spec, None
        if path is None:
            raise ValueError(f"write_readme: figure {name!r} has no path")
        p = Path(path)
        png = p if p.suffix.lower() == ".png" else p.with_name(p.name + ".png") if p.suffix == "" else p
        try:
            rel = Path(os.path.relpath(png, out))
        except ValueError:  # another drive (Windows)
            rel = png
        pdf = rel.with_suffix(".pdf")
        text = text or FIGURE_TEXT.get(name, "")
        lines += [f"### {name}", "", f"![{name}]({rel.as_posix()})", "", text, "",
                  f"Files: [{rel.name}]({rel.as_posix()}) · [{pdf.name}]({pdf.as_posix()})", ""]
    path = out / "README.md"
    atomic.write_text(path, "\n".join(lines).rstrip() + "\n")
    return path
