"""`make reproduce` leaves every executed notebook, cleaned and capped, beside the tables for readers; the sources
in notebooks/ stay without outputs."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import cv2
import nbformat
import numpy as np
import pytest

from metacomp_lite.method import atomic
from metacomp_lite import reproduce as pipeline
from metacomp_lite.study import run_specs
from metacomp_lite.reporting import notebook_export as NE

TINY = "00_tiny"


def _noise_png(side: int, seed: int = 0) -> bytes:
    """An incompressible RGB PNG of ``side`` x ``side`` pixels (about 3 bytes a pixel)."""
    img = np.random.default_rng(seed).integers(0, 256, size=(side, side, 3), dtype=np.uint8)
    return cv2.imencode(".png", img)[1].tobytes()


def _tiny_source(folder: Path) -> Path:
    """A two-cell notebook without outputs: parameters, then a progress bar, a widget and a large image."""
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    params = nbformat.v4.new_code_cell('PROFILE = "quick"\nOUT_DIR = ""')
    params.metadata["tags"] = ["parameters"]
    body = nbformat.v4.new_code_cell(
        "import sys, cv2, numpy as np\n"
        "from IPython.display import Image, display\n"
        "for k in range(50):\n"
        "    print(f'\\rframes {k + 1}/50', end='', file=sys.stderr)\n"
        "print(file=sys.stderr)\n"
        "print('profile', PROFILE)\n"
        "display({'application/vnd.jupyter.widget-view+json': {'model_id': 'x', 'version_major': 2, "
        "'version_minor': 0}, 'text/plain': 'HBox(children=(FloatProgress(value=0.0),))'}, raw=True)\n"
        "img = np.random.default_rng(0).integers(0, 256, size=(600, 600, 3), dtype=np.uint8)\n"
        "display(Image(data=cv2.imencode('.png', img)[1].tobytes()))")
    plot = nbformat.v4.new_code_cell(  # a notebook's figure: a pyplot-free Figure, shown as viz shows them
        "from matplotlib.figure import Figure\nfrom metacomp_lite.reporting.notebook_views import show_figure\n"
        "fig = Figure(figsize=(3, 2))\nfig.add_subplot().plot([0, 1], [1, 0])\nassert show_figure(fig)")
    nb.cells = [params, body, plot]
    path = folder / f"{TINY}.ipynb"
    nbformat.write(nb, path)
    return path


def _outputs(nb: dict) -> list[dict]:
    return [o for c in nb["cells"] for o in c.get("outputs", [])]


def test_reproduce_exports_each_executed_notebook_with_outputs_and_leaves_the_source_bare(tmp_path, monkeypatch):
    src_dir = tmp_path / "notebooks"
    src_dir.mkdir()
    source = _tiny_source(src_dir)
    before = source.read_bytes()
    monkeypatch.setattr(run_specs, "NOTEBOOK_DIR", src_dir)
    figures = tmp_path / "paper_figures"
    summary = pipeline.reproduce(profile="smoke", out_dir=tmp_path / "out", figures_dir=figures, device="cpu",
                                 notebooks=[TINY])

    assert source.read_bytes() == before  # papermill wrote elsewhere: the source has no outputs
    assert not _outputs(json.loads(before))
    executed = json.loads((tmp_path / "out" / "notebooks" / f"{TINY}.ipynb").read_text())
    export = tmp_path / "out" / pipeline.EXPORT_SUBDIR / f"{TINY}.ipynb"  # beside the results, not in figures
    assert summary["exported_notebooks"]["notebooks"] == [export.name]
    assert atomic.read_json(tmp_path / "out" / "reproduce.json")["exported_notebooks"]["bytes"] == export.stat().st_size
    nb = json.loads(export.read_text())
    nbformat.validate(nbformat.from_dict(nb))  # still a notebook a code host renders
    outs = _outputs(nb)
    text = "".join("".join(o.get("text", "")) for o in outs if o["output_type"] == "stream")
    assert "profile smoke" in text  # the injected parameters ran
    assert "frames 50/50" in text and "frames 49/50" not in text and "\r" not in text  # only the bar's last state
    assert not any(m in o.get("data", {}) for o in outs for m in NE.WIDGET_MIMES)
    raw_outs = _outputs(executed)  # what the cleaning removed was there in the executed copy
    assert any(NE.WIDGET_MIMES[0] in o.get("data", {}) for o in raw_outs)
    assert any("frames 49/50" in "".join(o.get("text", "")) for o in raw_outs)
    assert "widgets" not in nb["metadata"] and all("papermill" not in c["metadata"] for c in nb["cells"])
    noise, plot = [o["data"]["image/png"] for o in outs if "image/png" in o.get("data", {})]
    assert cv2.imdecode(np.frombuffer(base64.b64decode(plot), np.uint8), cv2.IMREAD_COLOR).shape[:2] == (144, 216)
    small = base64.b64decode(noise)
    assert len(small) <= NE.MAX_IMAGE_BYTES  # the 600x600 noise image (~1 MB) was downscaled, still a PNG
    assert cv2.imdecode(np.frombuffer(small, np.uint8), cv2.IMREAD_COLOR).shape[0] < 600
    raw = next(o["data"]["image/png"] for o in _outputs(executed) if "image/png" in o.get("data", {}))
    assert len(base64.b64decode(raw)) > NE.MAX_IMAGE_BYTES  # the results folder keeps the full executed copy
    assert NE.folder_bytes(export.parent) <= NE.MAX_TOTAL_BYTES
    assert not (figures / "notebooks").exists()


def _executed(path: Path, side: int, seed: int = 0) -> Path:
    """A hand-made executed notebook whose one output is an incompressible ``side`` x ``side`` PNG."""
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("display(img)")
    cell.outputs = [nbformat.v4.new_output("display_data",
                                           data={"image/png": base64.b64encode(_noise_png(side, seed)).decode(),
                                                 "text/plain": "<Figure>"})]
    nb.cells = [cell]
    nbformat.write(nb, path)
    return path


def test_the_size_cap_is_enforced_and_names_the_notebook(tmp_path):
    dest = tmp_path / "export"
    first = NE.export_notebook(_executed(tmp_path / "01_a.ipynb", 100), dest)
    used = first.stat().st_size
    assert used < 100_000
    big = _executed(tmp_path / "02_b.ipynb", 150, seed=1)  # ~70 kB of PNG: under max_image_bytes, kept as is
    with pytest.raises(NE.ExportTooLarge, match=r"02_b\.ipynb: not written.*passes the cap") as err:
        NE.export_notebook(big, dest, max_total_bytes=used + 50_000)
    assert not (dest / "02_b.ipynb").exists() and err.value.total > err.value.cap == used + 50_000
    NE.export_notebook(big, dest, max_total_bytes=used + 200_000)  # room enough: written
    # re-exporting a notebook replaces its copy: the cap counts it once
    NE.export_notebook(big, dest, max_total_bytes=NE.folder_bytes(dest))
    # a large image is downscaled to fit instead of filling the cap
    huge = NE.export_notebook(_executed(tmp_path / "03_c.ipynb", 800, seed=2), dest, max_image_bytes=50_000)
    assert huge.stat().st_size < 100_000


def test_reproduce_warns_and_records_a_notebook_over_the_cap(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(NE, "MAX_TOTAL_BYTES", 10_000)
    exports = {"dir": str(tmp_path / "export"), "notebooks": [], "bytes": 0, "errors": {}}
    pipeline._export(_executed(tmp_path / "05_big.ipynb", 200), exports)
    assert f"warning: {tmp_path / 'export' / '05_big.ipynb'}: not written" in capsys.readouterr().err
    assert list(exports["errors"]) == ["05_big"] and exports["notebooks"] == [] and exports["bytes"] == 0


def test_nothing_writes_outputs_into_the_source_notebooks():
    with pytest.raises(ValueError, match="source folder"):
        NE.export_notebook(run_specs.NOTEBOOK_DIR / f"{pipeline.NOTEBOOKS[0]}.ipynb", run_specs.NOTEBOOK_DIR)
    with pytest.raises(ValueError, match="would overwrite the source notebook"):
        pipeline.run_notebook(pipeline.NOTEBOOKS[0], out_dir=run_specs.REPO_ROOT, parameters={},
                              executed_dir=run_specs.NOTEBOOK_DIR)
