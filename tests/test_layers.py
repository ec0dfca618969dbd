"""The package's layers: the method imports nothing from the study or the report, the study nothing from the report,
and the modules' former flat names still import (the same module objects) with a MovedModuleWarning."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import metacomp_lite

PKG_DIR = Path(metacomp_lite.__file__).parent
#: layer -> the top-level parts of the package it must not import
FORBIDDEN = {"method": {"study", "reporting", "experiments", "reproduce", "cli"},
             "study": {"reporting", "experiments", "reproduce", "cli"}}


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every module a file imports (absolute names, relative ones resolved), with its line."""
    parts = list(path.relative_to(PKG_DIR.parent).with_suffix("").parts)
    package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            if node.module is None:  # from . import a, b: each name may be a module
                found += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
            else:
                found.append((node.lineno, mod))
    return found


def _layer_violations(layer: str) -> list[str]:
    bad = []
    for path in sorted((PKG_DIR / layer).rglob("*.py")):
        for line, name in _imports(path):
            parts = name.split(".")
            if parts[0] == "metacomp_lite" and len(parts) > 1 and parts[1] in FORBIDDEN[layer]:
                bad.append(f"{path.relative_to(PKG_DIR.parent)}:{line} imports {name}")
    return bad


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_lower_layers_import_nothing_from_the_layers_above(layer):
    assert _layer_violations(layer) == []


def test_the_layer_check_sees_a_violation(tmp_path, monkeypatch):
    # the check itself can fail: a method module that imports the study is reported, relative or absolute
    fake = tmp_path / "metacomp_lite"
    (fake / "method").mkdir(parents=True)
    (fake / "method" / "bad.py").write_text("from ..study import profiles\nimport metacomp_lite.reporting.statistics\n")
    monkeypatch.setattr(sys.modules[__name__], "PKG_DIR", fake)
    assert [v.split(" imports ")[1] for v in _layer_violations("method")] == [
        "metacomp_lite.study", "metacomp_lite.reporting.statistics"]


def test_every_module_imports_and_the_package_has_no_flat_module_left():
    flat = sorted(p.stem for p in PKG_DIR.glob("*.py") if p.stem != "__init__")
    assert flat == ["cli", "experiments", "reproduce"]
    for path in sorted(PKG_DIR.rglob("*.py")):
        rel = path.relative_to(PKG_DIR.parent).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.parts[-1] == "__init__" else rel.parts)
        importlib.import_module(name)


@pytest.mark.parametrize("old", sorted(metacomp_lite.MOVED))
def test_a_former_name_is_the_moved_module_with_a_warning(old):
    new = importlib.import_module(f"metacomp_lite.{metacomp_lite.MOVED[old]}")
    sys.modules.pop(f"metacomp_lite.{old}", None)
    with pytest.warns(metacomp_lite.MovedModuleWarning, match=f"metacomp_lite.{old} moved to {new.__name__}"):
        mod = importlib.import_module(f"metacomp_lite.{old}")
    assert mod is new


def test_a_former_submodule_name_and_a_from_import_of_a_former_name():
    from metacomp_lite.method.data import kitti

    for name in ("metacomp_lite.data", "metacomp_lite.data.kitti"):
        sys.modules.pop(name, None)
    with pytest.warns(metacomp_lite.MovedModuleWarning):
        from metacomp_lite.data.kitti import load_kitti  # noqa: PLC0415
    assert load_kitti is kitti.load_kitti


def test_the_warning_is_shown_to_a_script_by_default():
    # a reader's script, run with no warning filters of its own, is told where the module went
    code = "import metacomp_lite.tables as t; print(t.__name__)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "metacomp_lite.reporting.paper_tables"
    assert "MovedModuleWarning: metacomp_lite.tables moved to metacomp_lite.reporting.paper_tables" in res.stderr


def test_new_names_import_without_any_warning():
    code = ("import warnings; warnings.simplefilter('error');"
            "import metacomp_lite.experiments as X, metacomp_lite.cli, metacomp_lite.reproduce; print(X.views.__name__)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "metacomp_lite.reporting.notebook_views"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.import_module("metacomp_lite.method.online")
