"""The result store belongs to one profile.

A notebook's ``OUT_DIR = None`` means ``results/<PROFILE>``; every store row records its profile; writing rows of
one profile into a store of another is refused, and so is building a table from a store that mixes profiles; a
store written before the ``profile`` column existed still reads. A generated world that is not there yet says
which notebook or command makes it.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pandas as pd
import pytest
import torch

from metacomp_lite import experiments as X
from metacomp_lite.reporting import report_writer as R
from metacomp_lite.study import result_store as ST


@pytest.fixture(autouse=True)
def _keep_threads():
    threads = torch.get_num_threads()  # context() applies the profile's thread count: keep the session's
    yield
    torch.set_num_threads(threads)


def _kitti_ctx(tmp_path: Path, profile: str = "smoke") -> X.Context:
    from fixtures import write_kitti_tree

    if not (tmp_path / "kitti").exists():
        write_kitti_tree(tmp_path / "kitti", drives={"2011_09_26_drive_0001_sync": range(5, 9)}, size=(24, 40))
    return X.context(profile, tmp_path / "out", roots={"kitti": tmp_path / "kitti"}, progress=False)


def test_out_dir_none_follows_the_profile(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ctx = X.context("smoke", None, progress=False)
    assert ctx.out == Path("results/smoke")
    assert ctx.store_path.resolve() == (tmp_path / "results" / "smoke" / "store" / "results.csv").resolve()
    assert ctx.roots["kitti"] == Path("results/smoke/data/kitti")
    assert X.context("smoke", progress=False).out == Path("results/smoke")  # None is the default
    # an explicit folder (make reproduce, the pipeline) is kept as given
    assert X.context("smoke", tmp_path / "elsewhere", progress=False).out == tmp_path / "elsewhere"


def test_notebooks_default_out_dir_to_none():
    for nb in sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("0*.py")):
        lines = [ln for ln in nb.read_text().splitlines() if ln.startswith("OUT_DIR =")]
        assert len(lines) == 1 and lines[0].startswith("OUT_DIR = None  # None: results/<PROFILE>"), nb.name


def test_evaluate_cells_rows_carry_the_profile(tmp_path):
    ctx = _kitti_ctx(tmp_path)
    got = X.evaluate_cells(ctx, [dict(method="nearest", oa=False, target="kitti")]).iloc[0]
    assert got["profile"] == "smoke"
    assert "profile" in X.STORE_COLUMNS
    on_disk = pd.read_csv(ctx.store_path)
    assert list(on_disk.columns) == X.STORE_COLUMNS and set(on_disk["profile"]) == {"smoke"}
    assert set(X.read_store(ctx.store_path)["profile"]) == {"smoke"}


def test_writing_into_a_store_of_another_profile_is_refused(tmp_path):
    ctx = _kitti_ctx(tmp_path)
    X.evaluate_cells(ctx, [dict(method="nearest", oa=False, target="kitti")])
    before = ctx.store_path.read_text()
    quick = _kitti_ctx(tmp_path, "quick")  # the same folder, another profile
    assert quick.store_path == ctx.store_path
    with pytest.raises(ValueError) as err:
        X.evaluate_cells(quick, [dict(method="nearest", oa=False, target="kitti")])
    msg = str(err.value)
    assert "'smoke'" in msg and "'quick'" in msg and str(ctx.store_path) in msg
    with pytest.raises(ValueError, match="quick"):  # the writer itself refuses too
        ST.write_store(quick, X.read_store(quick))
    assert ctx.store_path.read_text() == before  # nothing was replaced


def _store_row(profile: str | None, seed: int = 0) -> dict:
    row = {"key": f"k{seed}-{profile}", "label": "L_f", "method": "lf", "use_coarse": True, "oa": False,
           "source": "vkitti2", "train_density": 0.05, "target": "kitti", "test_density": math.nan, "condition": "",
           "seed": seed, "mae": 1000.0, "rmse": 2000.0, "imae": 3.0, "irmse": 4.0, "n_videos": 1, "n_frames": 4,
           "skipped": 0, "frames_csv": "store/frames/x.csv", "run_dir": "runs/x", "seconds": 1.0}
    if profile is not None:
        row["profile"] = profile
    return row


def test_tables_refuse_a_store_that_mixes_profiles():
    mixed = pd.DataFrame([_store_row("smoke", 0), _store_row("quick", 1)])
    for build in (lambda s: R.table_1(s, "kitti"), R.table_2, R.table_3, R.table_4, R.table_5):
        with pytest.raises(ValueError, match=r"mixes profiles \['quick', 'smoke'\]"):
            build(mixed)
    one = pd.DataFrame([_store_row("quick", 0), _store_row("quick", 1)])
    assert R.table_1(one, "kitti").value("L_f", "RMSE") == pytest.approx(2000.0)


def test_an_old_store_without_the_profile_column_reads(tmp_path):
    ctx = _kitti_ctx(tmp_path)
    old_columns = [c for c in X.STORE_COLUMNS if c not in ("profile", "per_video", "fps")]  # an old store had none
    ctx.store_path.parent.mkdir(parents=True)
    pd.DataFrame([_store_row(None)])[old_columns].to_csv(ctx.store_path, index=False)
    store = X.read_store(ctx)
    assert list(store["profile"]) == ["smoke"]  # missing: the reading context's profile
    assert list(X.read_store(ctx.store_path)["profile"]) == [""]  # a bare path: unknown
    assert R.table_1(pd.read_csv(ctx.store_path), "kitti").value("L_f", "RMSE") == pytest.approx(2000.0)
    assert R.table_1(store, "kitti").value("L_f", "RMSE") == pytest.approx(2000.0)
    # new rows of the same profile join it; the old row is then stored with the profile
    X.evaluate_cells(ctx, [dict(method="nearest", oa=False, target="kitti")])
    on_disk = pd.read_csv(ctx.store_path)
    assert set(on_disk["profile"]) == {"smoke"} and len(on_disk) == 2


def test_a_missing_generated_world_says_how_to_make_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ctx = X.context("smoke", None, progress=False)  # a fresh clone: results/smoke/data does not exist
    with pytest.raises(FileNotFoundError) as err:
        X.evaluate_cells(ctx, [dict(method="nearest", oa=False, target="kitti")])
    msg = str(err.value)
    assert "dataset root not found" in msg and "01_data_preparation" in msg
    assert "metacomp prepare synthetic --profile smoke" in msg and "make reproduce" in msg
    with pytest.raises(FileNotFoundError, match="01_data_preparation"):
        X.train_model(ctx, method="lf")
    with pytest.raises(FileNotFoundError, match="01_data_preparation"):
        X.curve_sets(ctx)
    assert not (tmp_path / "results" / "smoke" / "store" / "results.csv").exists()  # no row was stored


def test_the_store_file_does_not_depend_on_the_order_the_cells_finished(tmp_path):
    """A pool finishes cells in an order that timing decides; the written store (and so every mean over its rows, a
    float sum) is the same for any order, and rows of one key keep their order (the last one is the one read)."""
    ctx = X.context("smoke", tmp_path / "out", progress=False)
    rows = [{**_store_row("smoke", seed), "rmse": r, "per_video": "", "fps": 1.0}
            for seed, r in enumerate((0.1, 0.2, 0.3, 1e16, -1e16))]
    assert sum(r["rmse"] for r in rows) != sum(r["rmse"] for r in reversed(rows))  # order matters to a float sum
    texts = []
    for order in (rows, list(reversed(rows)), rows[2:] + rows[:2]):
        ST.write_store(ctx, pd.DataFrame(order))
        texts.append(ctx.store_path.read_text())
    assert texts[0] == texts[1] == texts[2]
    twice = [{**rows[0], "rmse": 1.0}, {**rows[0], "rmse": 2.0}] + rows[1:]
    ST.write_store(ctx, pd.DataFrame(list(reversed(twice))))
    store = X.read_store(ctx)
    assert list(store[store["key"] == rows[0]["key"]]["rmse"]) == [2.0, 1.0]


def test_keys_that_look_like_numbers_are_read_back_as_the_same_strings(tmp_path):
    """A key is a 12-digit hex digest; "609343e40439" parses as 6.09e40444 (inf) and "123456789012" as an integer, and
    a store whose keys all look so came back as floats, which the key-order sort of the next write refused."""
    ctx = X.context("smoke", tmp_path / "out", progress=False)
    keys = ["609343e40439", "123456789012"]
    for chosen in ([keys[0]], keys):
        ST.write_store(ctx, pd.DataFrame([{**_store_row("smoke", i), "key": k, "per_video": "", "fps": 1.0}
                                          for i, k in enumerate(chosen)]))
        store = X.read_store(ctx)
        assert list(store["key"]) == sorted(chosen)
        ST.write_store(ctx, store)  # the next write sorts them as strings
        assert list(X.read_store(ctx)["key"]) == sorted(chosen)


def test_one_cell_asked_for_by_two_tables_keeps_the_frames_either_asks_for(tmp_path, monkeypatch):
    """The prefetch hands notebook 05's Table I cells (Fig. 4 keeps their predicted frames) and S2's copies of the
    same cells (no frames kept) to one call: the cell is evaluated once and keeps the union of the frames, in either
    order, so that notebook 05 finds it finished instead of evaluating it again."""
    from metacomp_lite.study import scheduler as S

    calls = []
    real_job = S._eval_job
    monkeypatch.setattr(S, "_eval_job",
                        lambda cell, *a, **k: calls.append(cell["keep_frames"]) or real_job(cell, *a, **k))
    plain = dict(method="nearest", oa=False, target="kitti")
    orders = ([{**plain, "keep_frames": (1,)}, plain], [plain, {**plain, "keep_frames": (1, 3)}, plain])
    for i, order in enumerate(orders):
        ctx = _kitti_ctx(tmp_path / str(i))
        calls.clear()
        X.evaluate_cells(ctx, order)
        want = tuple(sorted({f for c in order for f in c.get("keep_frames", ())}))
        assert calls == [want]  # one evaluation, with every frame either copy keeps
        key = X.cell_spec(ctx, **plain)["key"]
        assert sorted(int(k.split("/")[1]) for k in ST.load_predictions(ctx, key)) == list(want)
        X.evaluate_cells(ctx, [{**plain, "keep_frames": want}])  # the asking table finds it finished
        assert calls == [want]


def test_the_store_lock_keeps_a_second_process_out_until_the_first_is_done(tmp_path):
    """evaluate_cells reads, merges and writes the store under ``store_lock``: a process that asks for the lock while
    another holds it gets it only after the holder released it (two notebooks side by side cannot drop each other's
    rows). Ordering only, no timing: the holder writes 'out' before releasing; the waiter looks for it once it holds."""
    import subprocess  # noqa: PLC0415
    import sys  # noqa: PLC0415
    import textwrap  # noqa: PLC0415

    ctx = X.context("smoke", tmp_path / "out", progress=False)
    flag_in, flag_out = tmp_path / "in", tmp_path / "out.flag"
    holder = textwrap.dedent(f"""
        import time
        from pathlib import Path
        from types import SimpleNamespace
        from metacomp_lite.study.result_store import store_lock
        with store_lock(SimpleNamespace(store_path=Path({str(ctx.store_path)!r}))):
            Path({str(flag_in)!r}).write_text("in")
            time.sleep(1.0)
            Path({str(flag_out)!r}).write_text("out")
    """)
    proc = subprocess.Popen([sys.executable, "-c", holder])
    try:
        for _ in range(600):  # until the holder is inside (its import takes a while)
            if flag_in.exists() or proc.poll() is not None:
                break
            time.sleep(0.1)
        assert flag_in.exists(), "the holder never took the lock"
        with ST.store_lock(ctx):
            assert flag_out.exists()  # the holder had finished its critical section
    finally:
        proc.wait(timeout=120)
    assert proc.returncode == 0
