"""The tidy result store: its columns, reading, writing, normalising and selecting cells.

The store is ``OUT/store/results.csv``, one row per evaluation *cell* (see :data:`STORE_COLUMNS`), with the
per-frame table of each row in ``OUT/store/frames/<key>.csv`` and the depth maps kept for Fig. 4 in
``OUT/store/predictions/<key>.safetensors``. A store belongs to one profile (its ``profile`` column).
Units: RMSE and MAE in mm, iRMSE and iMAE in 1/km; densities are fractions of pixels (NaN = native).

:func:`select` is the one way to select the rows of a cell; :func:`index_store` prepares a store for many
selections (the table builders).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..method import atomic

__all__ = ["STORE_COLUMNS", "FILL_REFERENCES", "REFERENCE_SOURCE", "ANY", "profile_name", "read_store",
           "main_job_store", "check_store_profile", "write_store", "store_lock", "frames_of", "load_predictions",
           "save_predictions", "nan_if_none", "normalise_store", "StoreIndex", "index_store", "select"]

STORE_COLUMNS = ["key", "profile", "label", "method", "use_coarse", "oa", "source", "train_density", "target",
                 "test_density", "condition", "seed", "mae", "rmse", "imae", "irmse", "n_videos", "n_frames",
                 "skipped", "per_video", "frames_csv", "run_dir", "seconds", "fps"]
#: ``per_video``: JSON {video: {mae, rmse, imae, irmse}} of the cell (the units of the claims' paired bootstrap,
#: :mod:`metacomp_lite.reporting.statistics`). ``seconds``: the cell's job (reading included); ``fps``: frames per second of its
#: adaptation (the frames over the sum of their wall times, :func:`metacomp_lite.method.evaluation_io.frames_per_second`;
#: NaN in a store written before the column existed).

#: Reference rows that need no model (metacomp_lite.study.reference_fills): their store rows have method ``nearest`` /
#: ``classical`` and source ``"none"`` (they use no training data).
FILL_REFERENCES = ("nearest", "classical")
REFERENCE_SOURCE = "none"

ANY = object()  # "do not filter on this field" (:func:`select`)
_REQUIRED = ["label", "method", "use_coarse", "oa", "source", "train_density", "target", "test_density",
             "condition", "seed", "mae", "rmse", "imae", "irmse"]
_CELL_KEYS = ["label", "method", "use_coarse", "oa", "source", "train_density", "target", "test_density",
              "condition"]


# ============================================================================ files

def profile_name(ctx: Any) -> str:
    """The name of a context's profile (``""`` for a resolved profile dict without one); ``ctx``: anything with a
    ``profile`` dict (:class:`metacomp_lite.study.run_specs.Context`)."""
    return str(ctx.profile.get("name") or "")


def read_store(ctx_or_path: Any) -> pd.DataFrame:
    """The result store as a DataFrame (empty, with the store's columns, when nothing ran yet).

    Every row carries the ``profile`` it was evaluated under. A store written before that column existed (or a row
    with it empty) is read as belonging to the reading context's profile (``ctx.profile["name"]``) when a
    :class:`~metacomp_lite.study.run_specs.Context` (anything with a ``store_path``) is given, and with ``profile`` ``""``
    (unknown, compatible with any profile) when only a path is given.
    """
    is_ctx = hasattr(ctx_or_path, "store_path")
    path = ctx_or_path.store_path if is_ctx else Path(ctx_or_path)
    if not path.exists():
        return pd.DataFrame(columns=STORE_COLUMNS)
    # a key is a hex digest: one like "609343e40439" or "123456789012" would otherwise be read as a number (inf here)
    df = pd.read_csv(path, keep_default_na=True, dtype={"key": str})
    if "per_video" not in df.columns:  # a store written before the column existed: no per-video units
        df["per_video"] = ""
    if "fps" not in df.columns:  # a store written before the column existed: no measured speed
        df["fps"] = float("nan")
    fill = profile_name(ctx_or_path) if is_ctx else ""
    if "profile" not in df.columns:
        df.insert(1 if "key" in df.columns else 0, "profile", fill)
    else:
        prof = df["profile"].astype(object)
        df["profile"] = prof.where(prof.notna() & (prof.astype(str).str.strip() != ""), fill).astype(str)
    return df


def main_job_store(ctx: Any, store: pd.DataFrame | None = None) -> pd.DataFrame:
    """The rows of the main job's tables: ``store`` (default: :func:`read_store` of ``ctx``) without the rows of seeds
    that the profile does not list (``ctx.seeds``, Table I and the supplementary tables, and ``ctx.grid_seeds``, Tables
    II-V). Studies outside ``make reproduce`` (notebook 11, many seeds) add Table I's cells at further seeds to the same
    store; the paper's tables, claims and the meta-budget curve stay those of the profile's seeds."""
    df = read_store(ctx) if store is None else store
    if not len(df):
        return df
    keep = {int(s) for s in list(ctx.seeds) + list(ctx.grid_seeds)}
    seeds = pd.to_numeric(df["seed"], errors="coerce")
    return df[seeds.isin(keep) | seeds.isna()]


def check_store_profile(ctx: Any, df: pd.DataFrame) -> None:
    """Refuse to put rows of the context's profile into a store that holds rows of another profile."""
    mine = profile_name(ctx)
    if "profile" not in df.columns or not mine:
        return
    others = sorted({str(p) for p in df["profile"].dropna() if str(p).strip() and str(p) != mine})
    if others:
        raise ValueError(f"result store {ctx.store_path} holds rows of profile(s) {others}; refusing to write rows "
                         f"of profile {mine!r} into it (a store belongs to one profile: use out_dir=None, i.e. "
                         f"results/{mine}, or another out_dir)")


def write_store(ctx: Any, df: pd.DataFrame) -> None:
    """Write the store of ``ctx`` (its ``store_path``) atomically, in :data:`STORE_COLUMNS` order, refusing rows of
    another profile (:func:`check_store_profile`).

    Rows are sorted by ``key`` (a stable sort: rows of one key keep their order), so that the file, and every mean the
    tables take over its rows, does not depend on the order in which a pool of workers finished the cells (a sum of
    floats depends on its order in the last digit)."""
    check_store_profile(ctx, df)
    if "fps" not in df.columns:  # rows of a store read before the column existed
        df = df.assign(fps=float("nan"))
    df = df.sort_values("key", kind="mergesort")
    ctx.store_path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(ctx.store_path, df[STORE_COLUMNS].to_csv(index=False))


@contextlib.contextmanager
def store_lock(ctx: Any) -> Iterator[None]:
    """Hold an exclusive lock on the store of ``ctx`` (``results.csv.lock`` beside it, ``fcntl.flock``) while a read,
    merge and write of the store runs, so that two processes adding rows at once (two notebooks side by side, two
    Jupyter kernels on one results folder) cannot drop each other's rows. Where ``fcntl`` is missing (Windows) it
    does not lock."""
    try:
        import fcntl  # noqa: PLC0415
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    ctx.store_path.parent.mkdir(parents=True, exist_ok=True)
    with open(ctx.store_path.with_name(ctx.store_path.name + ".lock"), "a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def nan_if_none(x: float | None) -> float:
    """A store number: None (a native density, a missing value) as NaN."""
    return math.nan if x is None else float(x)


def save_predictions(out_dir: Path, key: str, predictions: dict[str, dict[int, Any]]) -> None:
    """Kept predicted depth maps (for Fig. 4) as safetensors: name '<video>/<index>'."""
    from ..method.checkpoint import save_weights  # noqa: PLC0415

    flat = {f"{video}/{i}": depth for video, frames in predictions.items() for i, depth in frames.items()}
    if flat:
        save_weights(out_dir / "store" / "predictions" / f"{key}.safetensors", flat, kind="predictions")


def load_predictions(ctx: Any, key: str) -> dict[str, Any]:
    """The depth maps kept by :func:`metacomp_lite.study.scheduler.evaluate_cell` (``keep_frames``) for store row ``key``."""
    from ..method.checkpoint import load_weights  # noqa: PLC0415

    return load_weights(ctx.out / "store" / "predictions" / f"{key}.safetensors", kind="predictions")


def frames_of(ctx: Any, row: dict[str, Any] | pd.Series) -> pd.DataFrame:
    """The per-frame table of one store row."""
    return pd.read_csv(ctx.out / row["frames_csv"])


# ============================================================================ selecting cells


def _as_bool(x: Any) -> bool:
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, str):
        s = x.strip().lower()
        if s in ("true", "1", "yes"):
            return True
        if s in ("false", "0", "no", ""):
            return False
        raise ValueError(f"result store: cannot read {x!r} as a boolean (use_coarse / oa)")
    if isinstance(x, (int, float, np.integer, np.floating)) and not (isinstance(x, float) and math.isnan(x)):
        return bool(x)
    raise ValueError(f"result store: cannot read {x!r} as a boolean (use_coarse / oa)")


def normalise_store(store: pd.DataFrame) -> pd.DataFrame:
    """The store with clean dtypes: booleans, float densities (NaN = native), ``condition`` "" not NaN.

    A CSV round trip turns ``condition ""`` into NaN and may read booleans as strings; this undoes both.
    When the same cell and seed appear more than once (an evaluation redone under a changed configuration),
    the **last** row wins.

    Args:
        store: DataFrame with at least the columns label, method, use_coarse, oa, source, train_density,
            target, test_density, condition, seed, mae, rmse, imae, irmse.
    Returns:
        A new DataFrame (the input is not modified).
    Raises:
        ValueError: a required column is missing or a value cannot be read, or the ``profile`` column (optional:
            older stores lack it) holds more than one profile (every table builder refuses such a store).
    """
    if not isinstance(store, pd.DataFrame):
        raise ValueError(f"result store must be a pandas DataFrame, got {type(store).__name__}")
    missing = [c for c in _REQUIRED if c not in store.columns]
    if missing:
        raise ValueError(f"result store lacks the columns {missing}; expected metacomp_lite.experiments."
                         f"STORE_COLUMNS (got {list(store.columns)})")
    if "profile" in store.columns:  # a store written before the column existed has none: one profile assumed
        profiles = sorted({str(p).strip() for p in store["profile"].dropna()} - {"", "nan"})
        if len(profiles) > 1:
            raise ValueError(f"result store mixes profiles {profiles}: a table is built from the rows of one profile "
                             f"(select them, e.g. store[store['profile'] == {profiles[0]!r}])")
    df = store.copy()
    cond = df["condition"].astype(object)
    df["condition"] = cond.where(cond.notna(), "").astype(str).str.strip()
    for c in ("label", "method", "source", "target"):
        df[c] = df[c].astype(str)
    for c in ("use_coarse", "oa"):
        df[c] = df[c].map(_as_bool).astype(bool)
    for c in ("train_density", "test_density", "mae", "rmse", "imae", "irmse"):
        df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    df["seed"] = pd.to_numeric(df["seed"], errors="raise").astype(int)
    return df.drop_duplicates(subset=_CELL_KEYS + ["seed"], keep="last").reset_index(drop=True)


def _density_mask(values: np.ndarray, d: Any) -> np.ndarray:
    if d is ANY:
        return np.ones(len(values), dtype=bool)
    if d is None or (isinstance(d, float) and math.isnan(d)):
        return np.isnan(values)
    return np.isclose(values, float(d), rtol=0.0, atol=1e-9)


class StoreIndex:
    """A normalised store (:func:`normalise_store`) grouped by (label, source, target, condition) for fast
    selections (:func:`select`)."""

    def __init__(self, df: pd.DataFrame) -> None:
        self.df = df
        self.empty = df.iloc[0:0]
        self.groups = {k: (g, g["train_density"].to_numpy(float), g["test_density"].to_numpy(float))
                       for k, g in df.groupby(["label", "source", "target", "condition"], sort=False)}


def index_store(store: pd.DataFrame | StoreIndex) -> StoreIndex:
    """``store`` normalised and indexed for :func:`select` (an index is returned as it is)."""
    return store if isinstance(store, StoreIndex) else StoreIndex(normalise_store(store))


def _group_rows(hit: tuple[pd.DataFrame, np.ndarray, np.ndarray], train_density: Any, test_density: Any,
                native_as: float | None) -> pd.DataFrame:
    g, tr, te = hit
    base = _density_mask(tr, train_density)
    mask = base & _density_mask(te, test_density)
    if (not mask.any() and native_as is not None and test_density is not None and test_density is not ANY
            and math.isclose(float(test_density), float(native_as), abs_tol=1e-9)):
        mask = base & np.isnan(te)
    return g[mask]


def select(store: pd.DataFrame | StoreIndex, label: Any = ANY, *, source: Any = ANY, target: Any = ANY,
           train_density: Any = ANY, test_density: Any = None, condition: Any = "", native_as: float | None = None,
           use_coarse: Any = ANY, seed: Any = ANY) -> pd.DataFrame:
    """The store rows of one cell (one row per seed): the one way to select cells.

    Args:
        store: the result store DataFrame, or its :func:`index_store` (faster for many selections).
        label: the row name (``DML+OA``, ``nearest``, ``CoarseNet only (L_f)`` ...).
        source, target: the training domain (``none`` for the fills) and the target.
        train_density, test_density: fractions of pixels; None selects native-density rows (NaN).
        condition: the Table V condition (``""``: none).
        native_as: with ``native_as`` equal to ``test_density``, a cell that has no row at that explicit density
            takes its native-density rows instead.
        use_coarse, seed: further filters.
    Every argument may be :data:`ANY` (no filter on that field).
    Returns:
        The selected rows of the normalised store (empty with the store's columns when none).
    """
    st = index_store(store)
    keys = (label, source, target, condition)
    if ANY not in keys:
        hit = st.groups.get(keys)
        parts = [] if hit is None else [_group_rows(hit, train_density, test_density, native_as)]
    else:
        parts = [_group_rows(hit, train_density, test_density, native_as) for k, hit in st.groups.items()
                 if all(want is ANY or k[i] == want for i, want in enumerate(keys))]
    rows = pd.concat(parts) if len(parts) > 1 else parts[0] if parts else st.empty
    if use_coarse is not ANY:
        rows = rows[rows["use_coarse"] == bool(use_coarse)]
    if seed is not ANY:
        rows = rows[rows["seed"] == seed]
    return rows
