"""The top floor: run keys, the cell cache, the seeds of a context, the scheduler's dependency
order and the viz helpers the notebooks call."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pandas as pd
import pytest

from metacomp_lite import experiments as X
from metacomp_lite.study import scheduler as S
from metacomp_lite.study.profiles import get_profile


def _ctx(tmp_path, profile="quick", **changes):
    prof = get_profile(profile)
    for dotted, value in changes.items():
        node = prof
        *parents, last = dotted.split(".")
        for p in parents:
            node = node[p]
        node[last] = value
    return X.Context(profile=prof, out=tmp_path / "out", roots={"vkitti2": tmp_path / "vk", "kitti": tmp_path / "k",
                                                                "void": tmp_path / "v"}, progress=False)


def test_an_equal_configuration_reuses_its_run_and_a_changed_one_never_does(tmp_path):
    spec = lambda ctx, **kw: X.run_spec(ctx, method="dml", source="vkitti2", train_density=0.05, seed=0, **kw)  # noqa: E731
    a, b = spec(_ctx(tmp_path)), spec(_ctx(tmp_path))
    assert a["out_dir"] == b["out_dir"] and a["kwargs"] == b["kwargs"]
    # a change of the meta-run's own hyper-parameters: a new DML run, the same L_f run
    c = spec(_ctx(tmp_path, **{"train.dml.alpha": 5e-4}))
    assert c["out_dir"] != a["out_dir"] and c["init"]["out_dir"] == a["init"]["out_dir"]
    # a change of the L_f run it continues: both change (the key names the L_f run)
    d = spec(_ctx(tmp_path, **{"train.lf.lr": 5e-4}))
    assert d["out_dir"] != a["out_dir"] and d["init"]["out_dir"] != a["init"]["out_dir"]
    # the rule's floor and the continued warm start are part of the key
    assert spec(_ctx(tmp_path, **{"train.dml.inner_floor": 0.25}))["out_dir"] != a["out_dir"]
    assert spec(_ctx(tmp_path, **{"train.dml.init_continue": False}))["out_dir"] != a["out_dir"]
    # another seed, density or variant: another run; a variant warm-starts from the same L_f run
    assert X.run_spec(_ctx(tmp_path), method="dml", seed=1)["out_dir"] != a["out_dir"]
    assert X.run_spec(_ctx(tmp_path), method="dml", train_density=0.01)["out_dir"] != a["out_dir"]
    fo = spec(_ctx(tmp_path), variant="fo")
    assert fo["out_dir"] != a["out_dir"] and fo["init"]["out_dir"] == a["init"]["out_dir"]
    assert fo["kwargs"]["first_order"] is True and Path(fo["out_dir"]).name.startswith("dml-fo_")
    # a moved results folder keeps its keys (roots are recorded relative to it)
    moved = X.Context(profile=get_profile("quick"), out=tmp_path / "elsewhere",
                      roots={"vkitti2": tmp_path / "elsewhere" / "data" / "vkitti2"}, progress=False)
    here = X.Context(profile=get_profile("quick"), out=tmp_path / "out",
                     roots={"vkitti2": tmp_path / "out" / "data" / "vkitti2"}, progress=False)
    assert Path(spec(moved)["out_dir"]).name == Path(spec(here)["out_dir"]).name


def test_context_shifts_both_seed_lists():
    quick = X.context("quick", "/tmp/x", seed=5)
    assert quick.seeds == [5, 6, 7] and quick.grid_seeds == [5]
    plain = X.context("quick", "/tmp/x")
    assert plain.seeds == [0, 1, 2] and plain.grid_seeds == [0]
    # the tables read their seeds from the context: Table I every seed, Table II the grid seeds
    assert {c["seed"] for c in X.cells_table_1(quick, references=False)} == {5, 6, 7}
    assert {c["seed"] for c in X.cells_table_2(quick, references=False)} == {5}
    assert {c["seed"] for c in X.cells_supplementary(quick)} == {5, 6, 7}
    # quick: the noise-floor control only (the first-order variants paid for meta-training's 40 % share)
    assert {(c["variant"], c["method"]) for c in X.cells_supplementary(quick)} == {("null", "lf")}
    # each variant applies to its methods: first order and the paper's rule to BML and DML, the null to L_f
    full = X.context("full", "/tmp/x")
    assert {(c["variant"], c["method"]) for c in X.cells_supplementary(full)} == {
        ("fo", "bml"), ("fo", "dml"), ("paper", "bml"), ("paper", "dml"), ("null", "lf")}
    with pytest.raises(ValueError, match="null .for lf"):
        X.run_spec(quick, method="bml", variant="null")


def test_a_cell_is_cached_only_with_its_frames(tmp_path):
    ctx = _ctx(tmp_path, "smoke")
    cell = X.cell_spec(ctx, method="nearest", oa=False, target="kitti")
    store = pd.DataFrame([{**cell["row"], "rmse": 1.0}])
    assert S._cached(ctx, store, cell) is None  # the store row alone is not enough
    frames = ctx.out / "store" / "frames" / f"{cell['key']}.csv"
    frames.parent.mkdir(parents=True)
    frames.write_text("video,frame\n")
    assert S._cached(ctx, store, cell)["rmse"] == 1.0
    assert S._cached(ctx, store.assign(key="other"), cell) is None


def test_a_meta_run_never_starts_before_the_lf_run_it_continues(tmp_path, monkeypatch):
    """Both scheduler paths (in process, and a pool of workers: threads here) start a meta-run only after its L_f
    checkpoint's run has finished; independent runs overlap."""
    log: list[tuple[str, str, float]] = []
    lock = threading.Lock()

    def fake_train(kwargs, threads):  # noqa: ARG001
        with lock:
            log.append(("start", kwargs["out_dir"], time.perf_counter()))
        time.sleep(0.05)
        with lock:
            log.append(("end", kwargs["out_dir"], time.perf_counter()))
        return kwargs["out_dir"]

    monkeypatch.setattr(S, "_train_job", fake_train)
    for workers in (1, 2):
        log.clear()
        ctx = _ctx(tmp_path, "quick", workers=workers)
        specs = [X.run_spec(ctx, method=m, seed=s) for m in ("dml", "bml") for s in (0, 1)]
        jobs = S._train_jobs(specs)
        lf_runs = {s["init"]["out_dir"] for s in specs}
        assert len(jobs) == 6 and {dep for _, dep in jobs.values()} == lf_runs | {None}
        if workers > 1:
            pool = ThreadPoolExecutor(max_workers=workers)
            monkeypatch.setattr(S, "_pool", lambda n: pool)
        S._schedule(ctx, jobs, {})
        t = {(kind, run): when for kind, run, when in log}
        for spec in specs:
            assert t[("start", spec["out_dir"])] >= t[("end", spec["init"]["out_dir"])], (workers, spec["out_dir"])
        assert len({run for _, run, _ in log}) == 6  # every run once


def test_viz_claims_frame_is_the_reports():
    from metacomp_lite.reporting import report_writer as report, notebook_views as viz  # noqa: PLC0415

    claims = [{"id": "1", "claim": "c", "table": "Table I", "verdict": "tie", "holds": None, "evidence": "e",
               "means": "m", "paper_holds": True, "paper_evidence": "p"}]
    frame = viz.claims_frame(claims)
    assert frame.equals(report.claims_frame(claims))
    assert list(frame["ours"]) == ["tie"] and list(frame["paper"]) == ["holds"]


@pytest.mark.parametrize("method", ["dml"])
def test_viz_inner_step_diagnostic_on_a_continued_run(smoke_worlds, tmp_path, method):
    """The notebook-04 diagnostic on a tiny continued run: the paper rule misses both targets, the adam rule moves
    every group within 3x of the online step and separates BML from DML, one row per rule and method."""
    from conftest import TINY_MODEL  # noqa: PLC0415

    from metacomp_lite.reporting import notebook_views as viz  # noqa: PLC0415
    from metacomp_lite.method.train import train  # noqa: PLC0415

    data = {"kind": "vkitti2", "root": str(smoke_worlds / "vkitti2"), "options": {"conditions": ["clone"]}}
    kw = dict(data=data, model_config={**TINY_MODEL, "use_coarse": True}, batch_size=2, lr=1e-3, seed=0,
              progress=False)
    lf = train(method="lf", out_dir=tmp_path / "lf", steps=2, **kw)
    run = train(method=method, out_dir=tmp_path / method, steps=1, init_from=str(lf / "checkpoints" / "step-0000002"),
                init_continue=True, alpha=1e-3, inner_rule="adam", **kw)
    ctx = _ctx(tmp_path, "smoke")
    diag = viz.inner_step_diagnostic(ctx, run)
    assert list(zip(diag["frame"]["rule"], diag["frame"]["method"])) == [
        ("paper", "BML"), ("paper", "DML"), ("adam", "BML"), ("adam", "DML")]
    assert diag["targets"]["paper"] == {"displacement_within_3x": False, "metagrad_diff_at_least_1pct": False}
    assert diag["targets"]["adam"]["displacement_within_3x"] is True
    diff = diag["frame"].groupby("rule")["meta-grad BML vs DML"].first()
    assert diff["adam"] > 100 * diff["paper"]  # tiny model, 2 L_f steps: 6e-4 vs ~1e-6 (quick sizes: 6.5e-2, 4e-6)


def test_the_pool_starts_gating_runs_first_and_never_more_jobs_than_workers(tmp_path, monkeypatch):
    """The pool path keeps one job per worker in flight and starts them in :func:`S.dispatch_order`: the L_f runs that
    meta-runs continue, then the other runs, then adapting evaluations, then scoring-only ones (each once its run is
    done)."""
    log: list[tuple[str, str]] = []
    lock = threading.Lock()
    live = {"now": 0, "max": 0}

    def job(name):
        with lock:
            log.append(("start", name))
            live["now"] += 1
            live["max"] = max(live["max"], live["now"])
        time.sleep(0.03)
        with lock:
            live["now"] -= 1
            log.append(("end", name))

    monkeypatch.setattr(S, "_train_job", lambda kwargs, threads: job(kwargs["out_dir"]))
    monkeypatch.setattr(S, "_eval_job", lambda cell, out, device, threads: job(cell["key"]) or {"key": cell["key"]})
    ctx = _ctx(tmp_path, "quick", workers=2)
    pool = ThreadPoolExecutor(max_workers=4)  # more threads than workers: the limit must come from the scheduler
    monkeypatch.setattr(S, "_pool", lambda n: pool)
    specs = [X.run_spec(ctx, method="bml", seed=0), X.run_spec(ctx, method="lf", use_coarse=False, seed=0)]
    train = S._train_jobs(specs)
    lf = specs[0]["init"]["out_dir"]
    evals = {"score": ({"key": "score", "mode": "none"}, lf), "adapt": ({"key": "adapt", "mode": "lf"}, lf),
             "fill": ({"key": "fill", "reference": "nearest"}, None)}
    order = S.dispatch_order(train, evals)
    assert order == [("train", lf), ("train", specs[0]["out_dir"]), ("train", specs[1]["out_dir"]),
                     ("eval", "adapt"), ("eval", "score"), ("eval", "fill")]
    rows = S._schedule(ctx, train, evals)
    assert set(rows) == {"score", "adapt", "fill"}
    assert live["max"] == 2
    starts = [name for kind, name in log if kind == "start"]
    # the gate first; the fill (no dependency) waits behind every training run and the adapting cell
    assert starts[0] == lf and starts.index("fill") > starts.index("adapt") > starts.index(specs[1]["out_dir"])
    t = {(kind, name): i for i, (kind, name) in enumerate(log)}
    assert t[("start", specs[0]["out_dir"])] > t[("end", lf)] and t[("start", "score")] > t[("end", lf)]


def test_the_prefetch_covers_every_cell_the_grid_notebooks_evaluate(tmp_path):
    """reproduce's prefetch (:func:`X.cells_main_job`) holds every cell that notebooks 05-08 ask for with their own
    arguments (read off their source), so that none of them trains or evaluates after it."""
    import re  # noqa: PLC0415

    ctx = X.context("quick", tmp_path / "out", progress=False)  # the real KITTI sample included
    main = {X.cell_spec(ctx, **c)["key"] for c in X.cells_main_job(ctx)}
    calls = set()
    for nb in sorted(X.REPO_ROOT.glob("notebooks/0[5-8]_*.py")):
        calls |= set(re.findall(r"X\.(cells_\w+|run_\w+)\(ctx", nb.read_text(encoding="utf-8")))
    assert {"cells_table_1", "cells_supplementary", "run_rules", "run_table_2", "cells_table_3", "cells_table_4",
            "run_table_5"} <= calls
    for name in calls:
        cells = getattr(X, name.replace("run_", "cells_", 1) if name.startswith("run_") else name)(ctx)
        keys = {X.cell_spec(ctx, **c)["key"] for c in cells}
        assert keys and keys <= main, name


def test_the_schedule_model_on_jobs_whose_makespans_are_known():
    """scripts/schedule_model.py's simulation, on a hand-computed case: two workers, a 10 s gate run with a 10 s
    meta-run after it, and four 5 s cells. First in, first out (the cells were ready first) lets the gate wait behind
    them; the prefetch's order starts it at once and packs the cells beside it."""
    import importlib.util  # noqa: PLC0415

    spec = importlib.util.spec_from_file_location("schedule_model", X.REPO_ROOT / "scripts" / "schedule_model.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    seconds = {("train", "lf"): 10.0, ("train", "bml"): 10.0, **{("eval", f"c{i}"): 5.0 for i in range(4)}}
    deps = {("train", "lf"): None, ("train", "bml"): "lf", **{("eval", f"c{i}"): None for i in range(4)}}
    cells_first = [("eval", f"c{i}") for i in range(4)] + [("train", "lf"), ("train", "bml")]
    # FIFO: c0, c1 (0-5), c2, c3 (5-10), lf (10-20), bml (20-30)
    assert mod.simulate(cells_first, deps, seconds, 2, fifo=True) == 30.0
    # priority: lf (0-10) beside c0, c1 (0-10); bml (10-20) beside c2, c3 (10-20)
    assert mod.simulate([("train", "lf"), ("train", "bml")] + cells_first[:4], deps, seconds, 2, fifo=False) == 20.0


def test_the_schedule_model_reads_profile_overrides_as_json():
    """``--set KEY=VALUE``: the value is JSON (a list stays a list, a number a number), a bare word a string, and an
    item without '=' is refused by name; the overrides reach the profile the grid is built from."""
    import importlib.util  # noqa: PLC0415

    from metacomp_lite.study.profiles import resolve  # noqa: PLC0415

    spec = importlib.util.spec_from_file_location("schedule_model", X.REPO_ROOT / "scripts" / "schedule_model.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    got = mod.parse_overrides(["grid.train_densities=[0.05]", "online.lr=0.01", "model.output=linear"])
    assert got == {"grid.train_densities": [0.05], "online.lr": 0.01, "model.output": "linear"}
    prof = resolve("quick", **got)
    assert prof["grid"]["train_densities"] == [0.05] and prof["online"]["lr"] == 0.01
    ctx = X.context(prof, "/nonexistent", progress=False)
    assert len(X.cells_table_3(ctx)) < len(X.cells_table_3(X.context("quick", "/nonexistent", progress=False)))
    with pytest.raises(ValueError, match="KEY=VALUE"):
        mod.parse_overrides(["grid.train_densities"])


def test_reproduce_prefetches_once_before_notebook_02_and_goes_on_when_it_fails(tmp_path, monkeypatch):
    """With every notebook and a profile of several workers, reproduce runs the prefetch once, after notebook 01 and
    before 02; with one worker or a subset of 02-08 it does not; a failed prefetch is recorded and the notebooks run."""
    import json  # noqa: PLC0415

    from metacomp_lite import reproduce as RP  # noqa: PLC0415

    calls: list[str] = []
    monkeypatch.setattr(RP, "run_notebook", lambda name, **kw: calls.append(name) or tmp_path / f"{name}.ipynb")
    monkeypatch.setattr(RP, "_prefetch", lambda **kw: calls.append(f"prefetch:{kw['seed']}"))
    RP.reproduce(profile="quick", out_dir=tmp_path / "q", export=False, parallel=False)
    assert calls == [RP.NOTEBOOKS[0], "prefetch:None", *RP.NOTEBOOKS[1:]]
    assert "prefetch" in json.loads((tmp_path / "q" / "reproduce.json").read_text())["seconds"]
    for kwargs in (dict(profile="smoke"), dict(profile="quick", notebooks=RP.NOTEBOOKS[:3]),
                   dict(profile="quick", prefetch=False)):
        calls.clear()
        RP.reproduce(out_dir=tmp_path / "s", export=False, **kwargs)
        assert not [c for c in calls if c.startswith("prefetch")], kwargs

    def fail(**kw):
        raise RuntimeError("no world")

    monkeypatch.setattr(RP, "_prefetch", fail)
    calls.clear()
    RP.reproduce(profile="quick", out_dir=tmp_path / "f", export=False)
    assert calls == RP.NOTEBOOKS
    assert "no world" in json.loads((tmp_path / "f" / "reproduce.json").read_text())["prefetch_error"]


def test_after_the_prefetch_the_grid_notebooks_run_side_by_side(tmp_path, monkeypatch):
    """After a prefetch that succeeded, notebooks 02-08 run as many at once as the profile has workers (never more),
    01 before and 09 after all of them; after a failed prefetch, or with ``parallel=False``, one after another. When one
    of them fails, no further notebook starts, the running one finishes, and the failure is raised and recorded."""
    import json  # noqa: PLC0415
    import threading  # noqa: PLC0415

    from metacomp_lite import reproduce as RP  # noqa: PLC0415

    events: list[tuple[str, str]] = []
    lock = threading.Lock()
    both_in = threading.Barrier(2, timeout=10)  # 02 and 03 must be inside at the same time, or this times out

    def run(name, **kw):
        with lock:
            events.append(("start", name))
        if name in RP.NOTEBOOKS[1:3] and parallel_expected:
            both_in.wait()
        if name == fail_in:
            raise RP.NotebookFailed(f"{name} broke", notebook=name, cell=3, executed=tmp_path / "x.ipynb",
                                    error="ValueError: broke")
        with lock:
            events.append(("end", name))
        return tmp_path / f"{name}.ipynb"

    def max_in_flight() -> int:
        now = best = 0
        for kind, _ in events:
            now += 1 if kind == "start" else -1
            best = max(best, now)
        return best

    monkeypatch.setattr(RP, "run_notebook", run)
    monkeypatch.setattr(RP, "_prefetch", lambda **kw: None)
    parallel_expected, fail_in = True, None
    RP.reproduce(profile="quick", out_dir=tmp_path / "q", export=False)
    grid = RP.NOTEBOOKS[1:8]
    assert events[:2] == [("start", RP.NOTEBOOKS[0]), ("end", RP.NOTEBOOKS[0])]
    assert events[-2:] == [("start", RP.NOTEBOOKS[8]), ("end", RP.NOTEBOOKS[8])]
    assert sorted(name for kind, name in events[2:-2] if kind == "end") == sorted(grid)
    assert max_in_flight() == 2  # the quick profile's two workers
    assert set(json.loads((tmp_path / "q" / "reproduce.json").read_text())["seconds"]) == {"prefetch", *RP.NOTEBOOKS}

    parallel_expected = False
    for kwargs in (dict(parallel=False), dict()):
        if not kwargs:  # a failed prefetch: the notebooks evaluate their own cells, so one at a time
            monkeypatch.setattr(RP, "_prefetch", lambda **kw: (_ for _ in ()).throw(RuntimeError("no world")))
        events.clear()
        RP.reproduce(profile="quick", out_dir=tmp_path / "s", export=False, **kwargs)
        assert max_in_flight() == 1 and [n for k, n in events if k == "start"] == RP.NOTEBOOKS, kwargs

    monkeypatch.setattr(RP, "_prefetch", lambda **kw: None)
    parallel_expected, fail_in = True, RP.NOTEBOOKS[2]
    events.clear()
    with pytest.raises(RP.NotebookFailed, match="broke"):
        RP.reproduce(profile="quick", out_dir=tmp_path / "f", export=False)
    started = [n for k, n in events if k == "start"]
    assert started == RP.NOTEBOOKS[:3] and ("end", RP.NOTEBOOKS[1]) in events  # 02 finished; nothing after 03
    rec = json.loads((tmp_path / "f" / "reproduce.json").read_text())
    assert rec["failed"] == RP.NOTEBOOKS[2] and rec["cell"] == 3
