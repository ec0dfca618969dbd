"""The paper grid: the cells of Tables I-V and of the supplementary table, and their evaluation.

Each ``cells_table_N`` lists the cells of one table (keywords of :func:`metacomp_lite.study.run_specs.cell_spec`) and
``run_table_N`` evaluates them (:func:`metacomp_lite.study.scheduler.evaluate_cells`: cached training runs, cached
evaluations, the tidy result store). Densities are fractions of pixels (None = native).

This module is also the notebooks' one entry to the grid: it re-exports the context and specs
(:mod:`metacomp_lite.study.run_specs`), the scheduler (:mod:`metacomp_lite.study.scheduler`) and the store
(:mod:`metacomp_lite.study.result_store`) under the names the notebooks, the CLI and the tests use (``X.context``,
``X.evaluate_cells``, ``X.read_store`` ...). Data preparation is :func:`data_prep.prepare.prepare_data`.

What the notebooks show and write is reached from here too, one namespace per kind, so that a notebook needs this one
import: ``X.views`` (:mod:`metacomp_lite.reporting.notebook_views`: samples, losses, predictions, saving a notebook's
outputs), ``X.report`` (:mod:`metacomp_lite.reporting.report_writer`: the paper's tables and claims, their files),
``X.curves`` (:mod:`metacomp_lite.study.learning_curves`), ``X.pose`` (:mod:`metacomp_lite.study.pose_check`),
``X.budget`` (:mod:`metacomp_lite.reporting.meta_budget`), ``X.seeds`` (:mod:`metacomp_lite.reporting.many_seeds`),
``X.depthnet`` (:mod:`metacomp_lite.reporting.depthnet_figures`) and ``X.figures``
(:mod:`metacomp_lite.reporting.paper_figures`).
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from .method.data import load_sequences
from .reporting import depthnet_figures as depthnet  # noqa: F401 - the notebooks' namespaces (module docstring)
from .reporting import many_seeds as seeds  # noqa: F401
from .reporting import meta_budget as budget  # noqa: F401
from .reporting import notebook_views as views  # noqa: F401
from .reporting import report_writer as report  # noqa: F401
from .study import learning_curves as curves  # noqa: F401
from .study import pose_check as pose  # noqa: F401
from .reporting import paper_figures as figures  # noqa: F401
from .method.defaults import CONDITIONS, TEST_DENSITY, TRAIN_DENSITY
from .reporting.paper_numbers import FIG4_LABELS
from .study.scheduler import evaluate_cell, evaluate_cells, train_model, train_models, train_named  # noqa: F401
from .study.run_specs import (REAL_KITTI_DRIVES, REAL_KITTI_SAMPLE, REPO_ROOT, VARIANT_TAGS, Context,  # noqa: F401
                              cell_spec, context, online_rule, reference_label, reference_spec, require_data, row_label,
                              rule_label, run_spec, source_spec, target_spec, train_arguments, variant_methods,
                              variant_overrides, warm_start_step)
from .study.result_store import (FILL_REFERENCES, REFERENCE_SOURCE, STORE_COLUMNS, frames_of,  # noqa: F401
                                 load_predictions, main_job_store, profile_name, read_store)


def curve_sets(ctx: Context, *, max_frames: int | None = None) -> dict[str, tuple[list[Any], str]]:
    """The evaluation sets of the learning curve (notebook 02): *training* data only, never the reported videos.

    ``source``: the first vkitti-like scene under ``clone`` at the training density (5 %), a scene the models
    train on; ``target (train videos)``: the kitti-like train split (its LiDAR input), which no table reports.
    Returns ``{name: (sequences, preset)}`` for :func:`metacomp_lite.study.learning_curves.learning_curve`.
    """
    src = source_spec(ctx, "vkitti2", TRAIN_DENSITY)
    require_data(ctx, [src["root"], ctx.roots["kitti"]])
    src_seqs = load_sequences(src["kind"], src["root"], **{**src["options"], "conditions": ["clone"]})[:1]
    tgt_opts = {**target_spec(ctx, "kitti")[0]["options"], "split": "train"}
    tgt_seqs = load_sequences("kitti", ctx.roots["kitti"], **tgt_opts)
    return {"source": (src_seqs, "vkitti2"), "target (train videos)": (tgt_seqs, "kitti")}


# ------------------------------------------------------------------------------------------- tables

TABLE1_ROWS = [("lf", False, False), ("lf", False, True), ("bml", False, False), ("bml", False, True),
               ("lf", True, False), ("lf", True, True), ("bml", True, False), ("bml", True, True),
               ("dml", True, False), ("dml", True, True)]
METHOD_ROWS = [("lf", True, False), ("lf", True, True), ("bml", True, False), ("bml", True, True),
               ("dml", True, False), ("dml", True, True)]


def _seeds(ctx: Context, seeds: list[int] | None) -> list[int]:
    """The seeds of Table I and the supplementary table: the profile's ``seeds`` unless given."""
    return list(seeds if seeds is not None else ctx.seeds)


def _grid_seeds(ctx: Context, seeds: list[int] | None) -> list[int]:
    """The seeds of Tables II-V: the profile's ``grid.seeds`` (default: its ``seeds``) unless given."""
    return list(seeds if seeds is not None else ctx.grid_seeds)


def reference_cells(*, seeds: list[int], targets: tuple[str, ...] = ("kitti",), source: str = "vkitti2",
                    train_density: float | None = TRAIN_DENSITY, test_density: float | None = None,
                    conditions: tuple[str | None, ...] = (None,)) -> list[dict[str, Any]]:
    """The reference rows of a table (docs/decisions.md, "Reference rows"): ``nearest`` and ``classical`` on each target
    (and condition), ``CoarseNet only`` of the L_f, BML and DML models of the table's cells (every seed), without OA,
    and the L_f model's final depth under the held-out correction gate (``output="gated"``, label ``L_f (gated)``;
    docs/decisions.md, "A gate on DepthNet's correction"), without OA."""
    cells: list[dict[str, Any]] = []
    for target in targets:
        for cond in conditions:
            cells += [dict(method=m, oa=False, target=target, test_density=test_density, condition=cond)
                      for m in FILL_REFERENCES]
            model = dict(use_coarse=True, oa=False, source=source, train_density=train_density, target=target,
                         test_density=test_density, condition=cond)
            cells += [dict(method=m, seed=seed, output="coarse", **model)
                      for seed in seeds for m in ("lf", "bml", "dml")]
            cells += [dict(method="lf", seed=seed, output="gated", **model) for seed in seeds]
    return cells


def cells_table_1(ctx: Context, *, seeds: list[int] | None = None,
                  targets: tuple[str, ...] = ("kitti", "kitti_real"), keep_frames: tuple[int, ...] = (1, 5, 9),
                  references: bool = True) -> list[dict[str, Any]]:
    """Table I: ten rows (a)-(j), source vkitti2 at 5 %, on the kitti-like videos and the real KITTI frames.

    The first seed keeps the predicted depth of ``keep_frames`` for Fig. 4's four rows. With ``references``, the
    reference rows of :func:`reference_cells` follow.
    """
    seeds = _seeds(ctx, seeds)
    cells = []
    for seed in seeds:
        for target in targets:
            if target == "kitti_real" and not ctx.roots["kitti_real"].exists():
                continue
            for method, use_coarse, oa in TABLE1_ROWS:
                keep = keep_frames if (seed == seeds[0] and target == "kitti"
                                       and row_label(method, use_coarse, oa) in FIG4_LABELS) else ()
                cells.append(dict(method=method, use_coarse=use_coarse, oa=oa, source="vkitti2",
                                  train_density=TRAIN_DENSITY, target=target, seed=seed, keep_frames=keep))
    if references:
        present = tuple(t for t in targets if t != "kitti_real" or ctx.roots["kitti_real"].exists())
        cells += reference_cells(seeds=seeds, targets=present)
    return cells


def cells_table_2(ctx: Context, *, seeds: list[int] | None = None, references: bool = True,
                  variants: list[str] | None = None) -> list[dict[str, Any]]:
    """Table II: models pre-trained on the void-like world, adapted on the kitti-like videos (and, with
    ``references``, the reference rows of :func:`reference_cells`), then the same rows of every model variant of
    ``variants`` (None: the profile's ``table_2_variants``; ``linear``: DepthNet's linear output, the block of the
    table that has a domain gap; docs/decisions.md, "Table II's domain gap with Ma's linear output")."""
    variants = list(ctx.profile.get("table_2_variants", []) if variants is None else variants)
    cells = [dict(method=m, use_coarse=c, oa=oa, source="void", train_density=None, target="kitti", seed=seed,
                  **({"variant": v} if v else {}))
             for v in [""] + variants for seed in _grid_seeds(ctx, seeds) for m, c, oa in METHOD_ROWS]
    if references:
        cells += reference_cells(seeds=_grid_seeds(ctx, seeds), source="void", train_density=None)
    return cells


def cells_table_3(ctx: Context, *, seeds: list[int] | None = None) -> list[dict[str, Any]]:
    """Table III: training density x test density x {L_f, L_f+OA, BML(+OA), DML(+OA)} (no-OA cells for the (*))."""
    g = ctx.profile["grid"]
    return [dict(method=m, use_coarse=True, oa=oa, source="vkitti2", train_density=tr, target="kitti",
                 test_density=te, seed=seed)
            for seed in _grid_seeds(ctx, seeds) for tr in g["train_densities"] for te in g["test_densities"]
            for m, _, oa in METHOD_ROWS]


def cells_table_4(ctx: Context, *, seeds: list[int] | None = None) -> list[dict[str, Any]]:
    """Table IV: no CoarseNet, training density varies, test density 5 %."""
    g = ctx.profile["grid"]
    return [dict(method=m, use_coarse=False, oa=oa, source="vkitti2", train_density=tr, target="kitti",
                 test_density=TEST_DENSITY, seed=seed)
            for seed in _grid_seeds(ctx, seeds) for tr in g["train_densities"]
            for m, oa in (("lf", False), ("lf", True), ("bml", False), ("bml", True))]


def cells_table_5(ctx: Context, *, seeds: list[int] | None = None,
                  conditions: tuple[str, ...] = CONDITIONS,
                  references: bool = True) -> list[dict[str, Any]]:
    """Table V: models pre-trained on the kitti-like train split, adapted on vkitti-like Scene01 per condition (and,
    with ``references``, the reference rows of :func:`reference_cells` per condition)."""
    cells = [dict(method=m, use_coarse=True, oa=oa, source="kitti", train_density=None, target="vkitti2",
                  test_density=TEST_DENSITY, condition=cond, seed=seed)
             for seed in _grid_seeds(ctx, seeds) for cond in conditions for m, _, oa in METHOD_ROWS]
    if references:
        cells += reference_cells(seeds=_grid_seeds(ctx, seeds), targets=("vkitti2",), source="kitti", train_density=None,
                                 test_density=TEST_DENSITY, conditions=tuple(conditions))
    return cells


def cells_supplementary(ctx: Context, *, seeds: list[int] | None = None,
                        variants: list[str] | None = None) -> list[dict[str, Any]]:
    """The supplementary table: the profile's ``supplementary`` variants (``fo``: first-order BML and DML;
    ``paper``: their paper's SGD inner step at 1e-7; ``null``: the noise-floor control, L_f continued with a 1e-7
    weight jitter), with and without OA, in Table I's setting (source vkitti2 at 5 %, the kitti-like videos), every
    seed of Table I; the L_f, BML and DML rows are Table I's cells."""
    names = list(variants if variants is not None else ctx.profile.get("supplementary", []))
    return [dict(method=m, use_coarse=True, oa=oa, source="vkitti2", train_density=TRAIN_DENSITY, target="kitti",
                 seed=seed, variant=v)
            for seed in _seeds(ctx, seeds) for v in names for m in variant_methods(ctx.profile, v)
            for oa in (False, True)]


#: the meta-budget curve's variants, in order of meta-training's share of the updates ("" = the profile's own share)
META_BUDGET_VARIANTS = ("share13", "", "share100")


def meta_share(ctx: Context, variant: str = "") -> float:
    """The fraction of a run's updates that meta-training makes under ``variant`` ("" = the profile's BML/DML)."""
    hp = {**ctx.profile["train"]["bml"], **variant_overrides(ctx.profile, "bml", variant)}
    total = ctx.profile["train"]["lf"]["steps"]
    if not hp.get("init_from_lf") or not total:
        return 1.0
    return float(hp["steps"]) / float(total)


def cells_meta_budget(ctx: Context, *, seeds: list[int] | None = None,
                      variants: tuple[str, ...] = META_BUDGET_VARIANTS) -> list[dict[str, Any]]:
    """The meta-budget curve (notebook 10): BML+OA and DML+OA with meta-training making each share of the updates
    (``variants``, :data:`META_BUDGET_VARIANTS`: 13 %, the profile's share, 100 %), and their control L_f+OA, in
    Table I's setting at every seed of Table I. Every share continues the same L_f run (or, at 100 %, trains from
    scratch for as many updates), so L_f+OA is the control of each."""
    where = dict(use_coarse=True, oa=True, source="vkitti2", train_density=TRAIN_DENSITY, target="kitti")
    seeds = _seeds(ctx, seeds)
    return ([dict(method="lf", seed=s, **where) for s in seeds]
            + [dict(method=m, seed=s, variant=v, **where) for s in seeds for v in variants for m in ("bml", "dml")])


def cells_many_seeds(ctx: Context, *, seeds: list[int], depthnet_gain: bool = True) -> list[dict[str, Any]]:
    """The many-seeds study (notebook 11): Table I's question at more trained models than the main job has.

    Per seed, the six method rows of Table I with CoarseNet (L_f, BML, DML, each with and without OA) and the
    noise-floor control (``null``, with and without OA) on the kitti-like val videos, at Table I's setting (source
    vkitti2 at 5 %). With ``depthnet_gain``, also what DepthNet adds per seed
    (:func:`metacomp_lite.reporting.depthnet_figures.depthnet_gain_seeds`): L_f's ``CoarseNet only`` map on the
    kitti-like val videos and, where the real sample is present, L_f and its map on the real KITTI frames (no OA;
    scoring only, no training). The profile's own seeds are the same cells as Table I's and the supplementary table's
    (the same keys), so a finished main job's store already holds them."""
    where = dict(source="vkitti2", train_density=TRAIN_DENSITY, target="kitti")
    cells = ([dict(method=m, use_coarse=c, oa=oa, seed=s, **where) for s in seeds for m, c, oa in METHOD_ROWS]
             + cells_supplementary(ctx, seeds=seeds, variants=["null"]))
    if depthnet_gain:
        targets = ("kitti",) + (("kitti_real",) if ctx.roots["kitti_real"].exists() else ())
        cells += [c for c in reference_cells(seeds=seeds, targets=targets) if c["method"] == "lf"]
        if "kitti_real" in targets:
            cells += [dict(method="lf", use_coarse=True, oa=False, source="vkitti2", train_density=TRAIN_DENSITY,
                           target="kitti_real", seed=s, keep_frames=()) for s in seeds]
    return cells


def cells_depthnet_gain(ctx: Context) -> list[dict[str, Any]]:
    """What DepthNet adds per target (notebook 02's figure, :func:`metacomp_lite.reporting.depthnet_figures.
    depthnet_gain`): the L_f model with CoarseNet without OA, its ``CoarseNet only`` map, its gated depth and the two
    fills, on Table I's targets (the profile's seeds), Table II's and Table V's (every condition; the grid seeds): the
    same cells (and keys) as those tables', so a main job scores none of them twice."""
    def wanted(c: dict[str, Any]) -> bool:  # a fill, or L_f without OA (its final depth, map or gated depth)
        return c["method"] in FILL_REFERENCES or (c["method"] == "lf" and not c["oa"] and c.get("use_coarse", True)
                                                  and not c.get("variant"))
    cells = cells_table_1(ctx) + cells_table_2(ctx, variants=[]) + cells_table_5(ctx)
    return [c for c in cells if wanted(c)]


def cells_main_job(ctx: Context) -> list[dict[str, Any]]:
    """Every cell that notebooks 02-08 evaluate, with their own arguments (the profile's seeds): Table I and the
    supplementary tables S1 and S2 (notebook 05), Table II (06), Tables III and IV (07), Table V (08). The models of
    notebooks 02-04 are Table I's. :func:`metacomp_lite.reproduce.reproduce` evaluates them in one pool before
    notebook 02 (``prefetch``), so that no notebook waits for the slowest job of its own batch while a worker
    idles; the notebooks then read them back from the store."""
    return (cells_table_1(ctx) + cells_supplementary(ctx) + cells_rules(ctx) + cells_table_2(ctx)
            + cells_table_3(ctx) + cells_table_4(ctx) + cells_table_5(ctx))


def run_supplementary(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of the supplementary table; see :func:`cells_supplementary`."""
    return evaluate_cells(ctx, cells_supplementary(ctx, **kw))


def cells_rules(ctx: Context, *, seeds: list[int] | None = None, targets: list[str] | None = None,
                rules: list[str] | None = None) -> list[dict[str, Any]]:
    """Supplementary table S2: every online rule of the profile (``online_rules``) applied to the L_f and the DML
    model of Table I's setting, beside their rows without and with their own OA (Table I's cells, reused from the
    store). The profile's ``table_s2`` gives the seeds (``n_seeds``: the first n of Table I's) and the targets."""
    s2 = ctx.profile.get("table_s2", {})
    seeds = list(seeds if seeds is not None else _seeds(ctx, None)[: int(s2.get("n_seeds", 1))])
    targets = list(targets if targets is not None else s2.get("targets", ["kitti"]))
    names = list(rules if rules is not None else ctx.profile.get("online_rules", {}))
    base = dict(use_coarse=True, source="vkitti2", train_density=TRAIN_DENSITY)
    return [dict(method=m, oa=oa, target=t, seed=seed, rule=r, **base)
            for seed in seeds for t in targets for m in s2.get("methods", ["lf", "dml"])
            for oa, r in [(False, ""), (True, "")] + [(True, r) for r in names]]


def run_rules(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of supplementary table S2; see :func:`cells_rules`."""
    return evaluate_cells(ctx, cells_rules(ctx, **kw))


def run_table_1(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate (training what is missing) every cell of Table I; see :func:`cells_table_1`."""
    return evaluate_cells(ctx, cells_table_1(ctx, **kw))


def run_table_2(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of Table II; see :func:`cells_table_2`."""
    return evaluate_cells(ctx, cells_table_2(ctx, **kw))


def run_table_3(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of Table III; see :func:`cells_table_3`."""
    return evaluate_cells(ctx, cells_table_3(ctx, **kw))


def run_table_4(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of Table IV; see :func:`cells_table_4`."""
    return evaluate_cells(ctx, cells_table_4(ctx, **kw))


def run_table_5(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of Table V; see :func:`cells_table_5`."""
    return evaluate_cells(ctx, cells_table_5(ctx, **kw))
