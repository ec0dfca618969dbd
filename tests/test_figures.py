"""Figure builders: the axes they promise, the curves they draw, the files they write, the README."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from metacomp_lite.reporting import paper_figures as F
from metacomp_lite.reporting import report_writer as report


def _frames(lengths: dict[str, int], seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    parts = [pd.DataFrame({"video": v, "frame": np.arange(n) + 5, "index": np.arange(n),
                           "rmse": 1000 + 100 * rng.random(n)}) for v, n in lengths.items()]
    return pd.concat(parts, ignore_index=True)


def _frames_by_label(lengths=None) -> dict[str, pd.DataFrame]:
    lengths = lengths or {"short": 6, "long": 25}
    return {lab: _frames(lengths, seed=i) for i, lab in enumerate(F.CURVE_LABELS)}


def _fig4_inputs(n=2, h=8, w=24):
    rng = np.random.default_rng(1)
    images = rng.random((n, 3, h, w))
    preds = {lab: [1 + 30 * rng.random((1, h, w)) for _ in range(n)] for lab in F.FIG4_LABELS}
    gts = [np.where(rng.random((h, w)) < 0.3, 2 + 20 * rng.random((h, w)), 0.0) for _ in range(n)]
    return images, preds, gts


def test_figure_4_axes_and_colour_scale_from_ground_truth():
    images, preds, gts = _fig4_inputs()
    fig = F.figure_4(images, preds, gts)
    # 2 rows x (image + 4 methods) panels + one colour bar per row
    assert len(fig.axes) == 2 * 5 + 2
    im = fig.axes[1].images[0]  # row 0, L_f
    valid = gts[0][gts[0] > 0]
    assert im.get_clim() == pytest.approx((valid.min(), valid.max()))
    # a missing method keeps the layout; a list of (3,H,W) images works like an array
    preds.pop("BML+OA")
    assert len(F.figure_4(list(images), preds).axes) == 12
    assert len(F.figure_4(images, preds, gts, show_gt=True).axes) == 2 * 6 + 2


def test_figure_4_rejects_inconsistent_inputs():
    images, preds, _ = _fig4_inputs()
    preds["L_f"] = preds["L_f"][:1]
    with pytest.raises(ValueError, match="L_f"):
        F.figure_4(images, preds)
    with pytest.raises(ValueError, match="gts"):
        F.figure_4(images, {}, show_gt=True)


def test_figure_5_four_panels_on_the_shortest_video():
    fbl = _frames_by_label()
    fig = F.figure_5(fbl)
    assert len(fig.axes) == 4
    assert "short" in fig.get_suptitle()
    # panel (b) draws DML and DML+OA, with the per-frame RMSE of the chosen video as y data
    lines = fig.axes[1].get_lines()
    assert len(lines) == 2
    want = fbl["DML"][fbl["DML"]["video"] == "short"]["rmse"].to_numpy()
    assert np.allclose(lines[0].get_ydata(), want)
    # an explicit video, and a video nobody has
    assert "long" in F.figure_5(fbl, "long").get_suptitle()
    with pytest.raises(ValueError, match="nowhere"):
        F.figure_5(fbl, "nowhere")


def test_figure_6_running_mean_of_the_longest_video():
    fbl = _frames_by_label()
    window = 4
    fig = F.figure_6(fbl, window=window)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert "long" in ax.get_title()
    lines = ax.get_lines()
    assert len(lines) == 2 * len(F.CURVE_LABELS)  # raw + running mean per label
    raw = fbl["L_f"][fbl["L_f"]["video"] == "long"]["rmse"].to_numpy()
    # trailing mean with a growing window at the start, computed independently with cumulative sums
    c = np.cumsum(np.insert(raw, 0, 0.0))
    idx = np.arange(1, len(raw) + 1)
    lo = np.maximum(idx - window, 0)
    expected = (c[idx] - c[lo]) / (idx - lo)
    assert np.allclose(lines[1].get_ydata(), expected)
    with pytest.raises(ValueError, match="columns"):
        F.figure_6({"L_f": pd.DataFrame({"video": ["a"], "rmse": [1.0]})})


@pytest.mark.parametrize("builder", [F.figure_network, F.figure_dml, F.figure_online])
def test_schematics_are_single_axis_drawings(builder):
    fig = builder()
    assert len(fig.axes) == 1
    assert len(fig.axes[0].patches) >= 6  # boxes and arrows
    assert len(fig.axes[0].texts) >= 3


def test_save_figure_writes_png_and_pdf(tmp_path):
    paths = F.save_figure(F.figure_dml(), tmp_path / "sub" / "fig_dml.png", dpi=60)
    assert [p.name for p in paths] == ["fig_dml.png", "fig_dml.pdf"]
    png, pdf = (p.read_bytes() for p in paths)
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 1000
    assert pdf.startswith(b"%PDF") and len(pdf) > 1000
    assert not [p for p in (tmp_path / "sub").iterdir() if ".tmp-" in p.name]
    # no dates in the files: the same figure saved again gives the same bytes
    again = F.save_figure(F.figure_dml(), tmp_path / "again", dpi=60)
    assert [p.read_bytes() for p in again] == [png, pdf]


class _FakeTable:
    def __init__(self, name):
        self.name, self.title, self.caption, self.summary = name, name.upper(), f"caption of {name}", "summary"

    def to_markdown(self):
        return f"| col |\n|---|\n| {self.name}-cell |"


def test_write_readme_mentions_every_table_and_figure(tmp_path):
    tables = {n: _FakeTable(n) for n in ("table_1", "table_2", "table_5")}
    figs = {"figure_5": tmp_path / "figure_5.png", "figure_dml": tmp_path / "schematics" / "figure_dml",
            "figure_x": {"path": tmp_path / "x.png", "text": "custom text"}}
    claims = [{"id": "1", "claim": "OA helps", "table": "Table I", "holds": True, "evidence": "a|b",
               "paper_holds": True}, {"id": "4b", "claim": "best everywhere", "table": "Table I", "holds": None,
                                      "evidence": "", "paper_holds": False}]
    path = report.write_readme(tmp_path, tables, claims, figs, {"profile": "quick", "commit": "abc123",
                                                            "date": "2026-01-01", "seconds": 12.5})
    text = path.read_text()
    for n in tables:
        assert f"{n}.csv" in text and f"{n}.tex" in text and f"{n}-cell" in text
    for link in ("figure_5.png", "figure_5.pdf", "schematics/figure_dml.png", "x.png", "custom text"):
        assert link in text
    assert F.FIGURE_TEXT["figure_5"] in text
    assert "quick" in text and "abc123" in text and "2026-01-01" in text
    assert "1 of 2 claims hold" in text and "a/b" in text  # pipes in evidence cannot break the table


def test_frames_from_store_reads_the_per_frame_table_of_each_label(tmp_path):
    frames = _frames({"v0": 4})
    (tmp_path / "store" / "frames").mkdir(parents=True)
    frames.to_csv(tmp_path / "store" / "frames" / "k1.csv", index=False)
    base = {"method": "lf", "use_coarse": True, "source": "vkitti2", "train_density": 0.05, "target": "kitti",
            "test_density": float("nan"), "condition": "", "mae": 1.0, "rmse": 2.0, "imae": 3.0, "irmse": 4.0}
    store = pd.DataFrame([{**base, "label": "L_f", "oa": False, "seed": 1, "frames_csv": "store/frames/k1.csv"},
                          {**base, "label": "L_f", "oa": False, "seed": 0, "frames_csv": "store/frames/k1.csv"},
                          {**base, "label": "L_f+OA", "oa": True, "seed": 0, "frames_csv": "store/frames/gone.csv"}])
    got = F.frames_from_store(store, tmp_path, labels=["L_f", "DML"])
    assert list(got) == ["L_f"]  # DML is not in the store
    pd.testing.assert_frame_equal(got["L_f"], frames)
    with pytest.raises(FileNotFoundError, match="gone.csv"):
        F.frames_from_store(store, tmp_path, labels=["L_f+OA"])
