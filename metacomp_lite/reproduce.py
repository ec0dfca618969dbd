"""Run the notebooks in order through papermill: the main job (``make reproduce``) and the smoke tests.

The notebooks are committed twice: ``notebooks/NN_name.py`` (jupytext py:percent, the reviewed source) and
``notebooks/NN_name.ipynb`` (the same cells, no outputs; regenerate with ``make notebooks``). Executed copies
go to ``OUT/notebooks/NN_name.ipynb`` beside the results (never onto the source: that is refused), and
:func:`reproduce` also writes each finished one, cleaned and capped at 5 MiB in all
(:mod:`metacomp_lite.reporting.notebook_export`), to ``FIGURES/notebooks/`` for readers. A notebook that fails leaves
its executed copy with the traceback there, and :class:`NotebookFailed` names the notebook, the cell (index, ``In [n]``,
first source line) and the error; :func:`reproduce` prints that to stderr, records it in ``OUT/reproduce.json`` and
re-raises, so ``metacomp reproduce`` / ``make reproduce`` exit non-zero. A kernel that dies or a cell that times out is
reported the same way (the cell then comes from the executed copy's papermill status).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from .method import atomic
from .study import run_specs
#: the readers' cleaned copies of a run's executed notebooks, inside its results folder (OUT/notebooks holds the
#: full executed copies); never committed: the repository keeps notebooks without outputs
EXPORT_SUBDIR = "notebooks_clean"
NOTEBOOKS = [
    "01_data_preparation",
    "02_baseline_training",
    "03_bml_meta_training",
    "04_dml_meta_training",
    "05_online_adaptation",
    "06_domain_gap_void",
    "07_sparsity",
    "08_appearance",
    "09_paper_tables_and_figures",
]
#: notebooks outside ``make reproduce`` (their cost is in the README): ``make meta-budget`` runs 10 after the main job,
#: ``make many-seeds`` runs 11, each then 09 again so that the README shows its figure
EXTRA_NOTEBOOKS = ["10_meta_budget", "11_many_seeds"]
ALL_NOTEBOOKS = NOTEBOOKS + EXTRA_NOTEBOOKS


class NotebookFailed(RuntimeError):
    """A notebook raised.

    Attributes:
        notebook: the notebook stem, e.g. ``"02_baseline_training"``.
        cell: index of the failing cell in papermill's notebook (parameters injected), or None when unknown.
        executed: path of the executed copy that holds the traceback.
        error: ``"ExceptionName: message"`` of the error raised in the notebook.
    """

    def __init__(self, message: str, *, notebook: str = "", cell: int | None = None,
                 executed: Path | None = None, error: str = "") -> None:
        super().__init__(message)
        self.notebook, self.cell, self.executed, self.error = notebook, cell, executed, error


def _first_line(source: Any) -> str:
    text = "".join(source) if isinstance(source, list) else str(source or "")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    line = lines[0] if lines else ""
    return line if len(line) <= 80 else line[:77] + "..."


def _failed_cell_of(executed: Path) -> tuple[int | None, Any, str]:
    """(index, execution count, first source line) of the cell where execution stopped, from the executed copy.

    The cell papermill marks failed; else (a timeout or a dead kernel, after which papermill marks every cell
    "completed") the last cell that was started (``metadata.papermill.start_time``).
    """
    try:
        cells = json.loads(executed.read_text(encoding="utf-8")).get("cells", [])
    except (OSError, ValueError):
        return None, None, ""
    meta = [c.get("metadata", {}).get("papermill", {}) for c in cells]
    failed = [i for i, m in enumerate(meta) if m.get("exception") or m.get("status") == "failed"]
    started = [i for i, m in enumerate(meta) if m.get("start_time")]
    index = failed[0] if failed else (started[-1] if started else None)
    if index is None:
        return None, None, ""
    return index, cells[index].get("execution_count"), _first_line(cells[index].get("source"))


def run_notebook(name: str, *, out_dir: str | os.PathLike, parameters: dict[str, Any],
                 executed_dir: str | os.PathLike | None = None, timeout: int | None = None,
                 progress: bool = False) -> Path:
    """Execute ``notebooks/<name>.ipynb`` with papermill and return the executed copy's path.

    Args:
        name: notebook stem, e.g. ``"02_baseline_training"``.
        out_dir: the results folder passed to the notebook as ``OUT_DIR`` (absolute path).
        parameters: values for the notebook's ``parameters`` cell (unknown names are injected anyway).
        executed_dir: where the executed copy goes (default ``out_dir/notebooks``).
        timeout: per-cell timeout in seconds (None: no limit).
        progress: papermill's per-cell progress bar.
    Raises:
        NotebookFailed: naming the notebook, the cell number and the error; the executed copy holds the traceback.
    """
    import papermill as pm
    from papermill.exceptions import PapermillExecutionError

    src = run_specs.NOTEBOOK_DIR / f"{name}.ipynb"
    if not src.exists():
        raise FileNotFoundError(f"{src}: notebook missing (run `make notebooks` to build it from {name}.py)")
    out_dir = Path(out_dir).resolve()
    dest_dir = Path(executed_dir) if executed_dir is not None else out_dir / "notebooks"
    dest_dir.mkdir(parents=True, exist_ok=True)
    dest = dest_dir / f"{name}.ipynb"
    if dest.resolve() == src.resolve():
        raise ValueError(f"{dest}: the executed copy would overwrite the source notebook, which stays without "
                         "outputs; pass another out_dir or executed_dir")
    params = {"OUT_DIR": str(out_dir), **parameters}
    try:
        pm.execute_notebook(str(src), str(dest), parameters=params, kernel_name="python3", cwd=str(run_specs.REPO_ROOT),
                            progress_bar=progress, execution_timeout=timeout, start_timeout=120)
    except PapermillExecutionError as err:
        error = f"{err.ename}: {err.evalue}"
        raise NotebookFailed(f"notebook {name} failed in cell {err.cell_index} (In [{err.exec_count}]: "
                             f"{_first_line(err.source)!r}): {error}\n  executed copy with the traceback: {dest}",
                             notebook=name, cell=err.cell_index, executed=dest, error=error) from None
    except Exception as err:  # a dead kernel, a cell timeout, a kernel that never started
        index, count, first = _failed_cell_of(dest)
        where = f"in cell {index} (In [{count}]: {first!r})" if index is not None else "before any cell ran"
        error = f"{type(err).__name__}: {err}"
        raise NotebookFailed(f"notebook {name} failed {where}: {error}\n  executed copy: {dest}",
                             notebook=name, cell=index, executed=dest, error=error) from err
    return dest


def reproduce(*, profile: str = "quick", out_dir: str | os.PathLike | None = None,
              figures_dir: str | os.PathLike = "paper_figures", device: str = "auto", seed: int | None = None,
              notebooks: list[str] | None = None, roots: dict[str, str | None] | None = None,
              export_dir: str | os.PathLike | None = None, export: bool = True,
              prefetch: bool | None = None, parallel: bool | None = None,
              parameters: dict[str, Any] | None = None) -> dict[str, Any]:
    """All notebooks in order at ``profile``; a progress line per notebook; timings in ``OUT/reproduce.json``.

    Args:
        profile: ``smoke``, ``quick`` (default main job), ``full`` or ``paper``.
        out_dir: results folder (data, runs, store, executed notebooks). None: ``results/<profile>``.
        figures_dir: where notebook 09 writes the tables and figures (the committed ``paper_figures/``).
        device: ``auto`` / ``cpu`` / ``cuda``.
        seed: first seed (the profile lists the seeds of the multi-seed tables).
        notebooks: a subset of :data:`NOTEBOOKS` (default all, in order).
        roots: real dataset roots replacing the stand-ins (``vkitti2``, ``kitti``, ``void``, ``kitti_real``).
        export_dir: where each finished notebook's cleaned copy goes, for readers (default ``OUT/notebooks_clean``,
            beside the results: the repository commits no notebook with outputs; None with ``export=False``). All copies there stay within
            :data:`~metacomp_lite.reporting.notebook_export.MAX_TOTAL_BYTES`: a copy that would pass the cap is not
            written, a ``warning:`` line on stderr names it and ``OUT/reproduce.json`` records it under
            ``export_errors``.
        export: write those copies at all.
        prefetch: before the first of notebooks 02-08, train and evaluate every cell they need
            (:func:`metacomp_lite.experiments.cells_main_job`) in one pool of the profile's workers, longest jobs
            first, instead of notebook by notebook (each notebook's batch ends with a worker waiting for its slowest
            job); the notebooks then read the results back from the store. The results are the same either way (every
            job is deterministic on its own); only the time differs, recorded as ``prefetch`` in ``reproduce.json``.
            None: when all of 02-08 are run and the profile has more than one worker.
        parallel: after a prefetch that succeeded, run notebooks 02-08 side by side, as many at once as the profile has
            workers (each notebook then only reads the store, draws and writes its own outputs; 09 runs after all of
            them). None: whenever the prefetch ran and succeeded; False: one after another. Without a prefetch (or
            after a failed one) they always run one after another, because each then trains and evaluates its own
            cells.
        parameters: further values for the notebooks' ``parameters`` cells (e.g. ``{"N_SEEDS": 15}`` for notebook 11),
            given to every notebook run (papermill injects a name a notebook does not declare, unused).
    """
    out = Path(out_dir if out_dir is not None else Path("results") / profile).resolve()
    out.mkdir(parents=True, exist_ok=True)
    names = notebooks or NOTEBOOKS
    params: dict[str, Any] = {"PROFILE": profile, "DEVICE": device, "FIGURES_DIR": str(Path(figures_dir).resolve())}
    if seed is not None:
        params["SEED"] = seed
    params.update(parameters or {})
    for key, value in (roots or {}).items():
        if value is not None:
            params[f"{key.upper()}_ROOT"] = str(value)
    timings: dict[str, float] = {}
    exports: dict[str, Any] = {"dir": None, "notebooks": [], "bytes": 0, "errors": {}}
    if export:
        exports["dir"] = str(Path(export_dir if export_dir is not None else out / EXPORT_SUBDIR).resolve())
    grid_notebooks = NOTEBOOKS[1:8]
    extra: dict[str, str] = {}
    from .study.profiles import get_profile  # noqa: PLC0415

    workers = int(get_profile(profile).get("workers", 1))
    if prefetch is None:
        prefetch = set(grid_notebooks) <= set(names) and workers > 1
    lanes = workers if parallel is not False else 1
    t_all = time.perf_counter()
    n = len(names)
    index = {name: i for i, name in enumerate(names, 1)}

    failure: dict[str, Any] = {}  # the first failed notebook: kept in every later record of a side-by-side batch

    def progress_json() -> None:
        # written after every notebook, so that notebook 09 (and a killed run) sees the timings so far
        atomic.write_json(out / "reproduce.json", {"profile": profile, "seconds": timings, "running": True,
                                                   "total_seconds": round(time.perf_counter() - t_all, 1),
                                                   "exported_notebooks": exports, **extra, **failure})

    def failed(name: str, err: NotebookFailed, t0: float) -> None:
        hint = ""
        if name != NOTEBOOKS[0] and not (out / "data" / "manifest.json").exists():
            hint = (f"\n  hint: {out / 'data' / 'manifest.json'} is missing: run {NOTEBOOKS[0]} first for this "
                    "results folder (`make reproduce` runs all notebooks in order)")
        print(f"[{index[name]}/{n}] {name} FAILED after {time.perf_counter() - t0:.0f} s\n{err}{hint}",
              file=sys.stderr, flush=True)
        if not failure:
            failure.update({"failed": name, "cell": err.cell, "executed": err.executed, "error": str(err)})
        atomic.write_json(out / "reproduce.json", {"profile": profile, "seconds": timings, **extra, **failure})

    def finished(name: str, executed: Path, t0: float) -> None:
        timings[name] = round(time.perf_counter() - t0, 1)
        if exports["dir"]:
            _export(executed, exports)
        progress_json()
        print(f"[{index[name]}/{n}] {name} done in {timings[name]:.0f} s "
              f"(total {time.perf_counter() - t_all:.0f} s)", flush=True)

    queue = list(names)
    while queue:
        name = queue.pop(0)
        side_by_side = False
        if prefetch and name in grid_notebooks:
            prefetch = False
            t0 = time.perf_counter()
            print("[prefetch] every cell of notebooks 02-08 in one pool ...", flush=True)
            try:
                _prefetch(profile=profile, out=out, device=device, seed=seed, roots=roots)
                side_by_side = parallel is not False and lanes > 1
            except Exception as err:  # an optimisation only: the notebooks then run (and report) their own cells
                extra["prefetch_error"] = f"{type(err).__name__}: {err}"
                print(f"warning: the prefetch failed ({type(err).__name__}: {err}); every notebook runs its own "
                      "cells and reports any error itself", file=sys.stderr, flush=True)
            timings["prefetch"] = round(time.perf_counter() - t0, 1)
            print(f"[prefetch] done in {timings['prefetch']:.0f} s", flush=True)
        if side_by_side:
            batch = [name] + [m for m in queue if m in grid_notebooks]
            queue = [m for m in queue if m not in grid_notebooks]
            _run_side_by_side(batch, lanes, out=out, params=params, index=index, n=n, finished=finished,
                              failed=failed)
            continue
        t0 = time.perf_counter()
        print(f"[{index[name]}/{n}] {name} ...", flush=True)
        try:
            executed = run_notebook(name, out_dir=out, parameters=params)
        except NotebookFailed as err:
            failed(name, err, t0)
            raise
        finished(name, executed, t0)
    summary = {"profile": profile, "seconds": timings, "total_seconds": round(time.perf_counter() - t_all, 1),
               "exported_notebooks": exports, **extra}
    atomic.write_json(out / "reproduce.json", summary)
    return summary


def _run_side_by_side(batch: list[str], lanes: int, *, out: Path, params: dict[str, Any], index: dict[str, int],
                      n: int, finished: Any, failed: Any) -> None:
    """Notebooks of ``batch`` (in this order) on ``lanes`` kernels at once; ``finished(name, executed, t0)`` and
    ``failed(name, err, t0)`` report each in the order they end. After a failure no further notebook starts, the running
    ones finish, and the first failure is raised."""
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait  # noqa: PLC0415

    pending, running, first_error = list(batch), {}, None
    with ThreadPoolExecutor(max_workers=lanes) as pool:
        while pending or running:
            while pending and len(running) < lanes and first_error is None:
                name = pending.pop(0)
                print(f"[{index[name]}/{n}] {name} ...", flush=True)
                running[pool.submit(run_notebook, name, out_dir=out, parameters=params)] = (name, time.perf_counter())
            if not running:
                break
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                name, t0 = running.pop(fut)
                try:
                    executed = fut.result()
                except NotebookFailed as err:
                    failed(name, err, t0)
                    first_error = first_error or err
                    continue
                finished(name, executed, t0)
    if first_error is not None:
        raise first_error


def _prefetch(*, profile: str, out: Path, device: str, seed: int | None,
              roots: dict[str, str | None] | None) -> None:
    """Train and evaluate :func:`metacomp_lite.experiments.cells_main_job` with the notebooks' own context."""
    from . import experiments as X  # noqa: PLC0415
    from .study import scheduler  # noqa: PLC0415

    # the notebooks' context: their parameter SEED defaults to 0 (the first seed) when reproduce passes none
    ctx = X.context(profile, out, device=device, seed=0 if seed is None else seed, roots=roots, progress=False)
    try:
        X.evaluate_cells(ctx, X.cells_main_job(ctx))
    finally:
        scheduler.close_pools()  # the notebooks' kernels start their own; these workers would only hold memory


def _export(executed: Path, exports: dict[str, Any]) -> None:
    """Export one finished notebook for readers (:func:`metacomp_lite.reporting.notebook_export.export_notebook`); a
    copy
    over the size cap is reported (stderr, ``exports["errors"]``), not written, and the run goes on."""
    from .reporting import notebook_export as NE  # noqa: PLC0415

    try:
        dest = NE.export_notebook(executed, exports["dir"], max_total_bytes=NE.MAX_TOTAL_BYTES,
                                  max_image_bytes=NE.MAX_IMAGE_BYTES)
    except NE.ExportTooLarge as err:
        print(f"warning: {err}", file=sys.stderr, flush=True)
        exports["errors"][executed.stem] = str(err)
    else:
        exports["notebooks"].append(dest.name)
    exports["bytes"] = NE.folder_bytes(exports["dir"])
