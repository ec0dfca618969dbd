"""Run the notebooks in order through papermill: the main job (``make reproduce``) and the smoke tests.

The notebooks are committed twice: ``notebooks/NN_name.py`` (jupytext py:percent, the reviewed source) and
``notebooks/NN_name.ipynb`` (the same cells, no outputs; regenerate with ``make notebooks``). Executed copies
go to ``OUT/notebooks/NN_name.ipynb`` beside the results. A notebook that fails leaves its executed copy with
the traceback there, and :class:`NotebookFailed` names the notebook and the cell.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

from . import atomic

REPO_ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = REPO_ROOT / "notebooks"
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


class NotebookFailed(RuntimeError):
    """A notebook raised: carries the notebook, the failing cell and the executed copy's path."""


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

    src = NOTEBOOK_DIR / f"{name}.ipynb"
    if not src.exists():
        raise FileNotFoundError(f"{src}: notebook missing (run `make notebooks` to build it from {name}.py)")
    out_dir = Path(out_dir).resolve()
    dest_dir = Path(executed_dir) if executed_dir is not None else out_dir / "notebooks"
    dest_dir.mkdir(parents=True, exist_ok=True)
    dest = dest_dir / f"{name}.ipynb"
    params = {"OUT_DIR": str(out_dir), **parameters}
    try:
        pm.execute_notebook(str(src), str(dest), parameters=params, kernel_name="python3", cwd=str(REPO_ROOT),
                            progress_bar=progress, execution_timeout=timeout, start_timeout=120)
    except PapermillExecutionError as err:
        raise NotebookFailed(f"notebook {name} failed in cell {err.cell_index} (execution count "
                             f"{err.exec_count}): {err.ename}: {err.evalue}\n  executed copy with the traceback: "
                             f"{dest}") from None
    return dest


def reproduce(*, profile: str = "quick", out_dir: str | os.PathLike = "results/quick",
              figures_dir: str | os.PathLike = "paper_figures", device: str = "auto", seed: int | None = None,
              notebooks: list[str] | None = None, roots: dict[str, str | None] | None = None) -> dict[str, Any]:
    """All notebooks in order at ``profile``; a progress line per notebook; timings in ``OUT/reproduce.json``.

    Args:
        profile: ``smoke``, ``quick`` (default main job), ``full`` or ``paper``.
        out_dir: results folder (data, runs, store, executed notebooks).
        figures_dir: where notebook 09 writes the tables and figures (the committed ``paper_figures/``).
        device: ``auto`` / ``cpu`` / ``cuda``.
        seed: first seed (the profile lists the seeds of the multi-seed tables).
        notebooks: a subset of :data:`NOTEBOOKS` (default all, in order).
        roots: real dataset roots replacing the stand-ins (``vkitti2``, ``kitti``, ``void``, ``kitti_real``).
    """
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    names = notebooks or NOTEBOOKS
    params: dict[str, Any] = {"PROFILE": profile, "DEVICE": device, "FIGURES_DIR": str(Path(figures_dir).resolve())}
    if seed is not None:
        params["SEED"] = seed
    for key, value in (roots or {}).items():
        if value is not None:
            params[f"{key.upper()}_ROOT"] = str(value)
    timings: dict[str, float] = {}
    t_all = time.perf_counter()
    for i, name in enumerate(names, 1):
        t0 = time.perf_counter()
        print(f"[{i}/{len(names)}] {name} ...", flush=True)
        try:
            run_notebook(name, out_dir=out, parameters=params)
        except NotebookFailed as err:
            print(f"[{i}/{len(names)}] {name} FAILED after {time.perf_counter() - t0:.0f} s\n{err}", file=sys.stderr,
                  flush=True)
            atomic.write_json(out / "reproduce.json", {"profile": profile, "seconds": timings, "failed": name,
                                                       "error": str(err)})
            raise
        timings[name] = round(time.perf_counter() - t0, 1)
        print(f"[{i}/{len(names)}] {name} done in {timings[name]:.0f} s "
              f"(total {time.perf_counter() - t_all:.0f} s)", flush=True)
    summary = {"profile": profile, "seconds": timings, "total_seconds": round(time.perf_counter() - t_all, 1)}
    atomic.write_json(out / "reproduce.json", summary)
    return summary
