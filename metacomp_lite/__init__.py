"""metacomp-lite: a reproduction of MetaComp (learning to adapt for online depth completion).

The package is three layers, each importing only the ones below it (docs/architecture.md draws them;
tests/test_layers.py enforces it):

- :mod:`metacomp_lite.method` — MetaComp itself: networks, losses, geometry, the meta-learning steps, training,
  online adaptation, data readers, sparsification, metrics, checkpoints. What a user imports to run the method on
  their own data; it imports nothing from the two layers above.
- :mod:`metacomp_lite.study` — this reproduction's grid of runs: profiles, run specs, the scheduler, the result
  store, the reference fills, learning curves and diagnostics.
- :mod:`metacomp_lite.reporting` — what the study's results become: tables, claims and their statistics, figures,
  the paper's numbers, the README writer, notebook export.

At the top: :mod:`metacomp_lite.experiments` (the notebooks' one import), :mod:`metacomp_lite.reproduce` (runs the
notebooks in order) and :mod:`metacomp_lite.cli` (the ``metacomp`` command).

The modules' former flat names (``metacomp_lite.online``, ``metacomp_lite.tables``, ...) still import, as the same
module objects, with a :class:`MovedModuleWarning`; they go in the next release (:data:`MOVED`).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

__version__ = "0.1.0"


class MovedModuleWarning(DeprecationWarning):
    """A module was imported under its former flat name (shown by default, once per place that imports it)."""


warnings.simplefilter("default", MovedModuleWarning)

#: former name -> new name, under ``metacomp_lite.`` (a package's submodules follow it: ``data.kitti`` ->
#: ``method.data.kitti``)
MOVED = {
    "atomic": "method.atomic", "augment": "method.augment", "checkpoint": "method.checkpoint",
    "defaults": "method.defaults", "distributed": "method.distributed", "evaluation_io": "method.evaluation_io",
    "geometry": "method.geometry", "losses": "method.losses", "meta": "method.meta", "metrics": "method.metrics",
    "model": "method.model", "online": "method.online", "runs": "method.runs", "sparsify": "method.sparsify",
    "train": "method.train", "utils": "method.utils", "data": "method.data", "nets": "method.nets",
    "profiles": "study.profiles", "specs": "study.run_specs", "scheduler": "study.scheduler",
    "store": "study.result_store", "references": "study.reference_fills", "diagnostics": "study.inner_step_diagnostic",
    "curves": "study.learning_curves", "pose_check": "study.pose_check",
    "table": "reporting.table_layout", "tables": "reporting.paper_tables", "claims": "reporting.statistics",
    "paper_claims": "reporting.paper_claims", "paper_numbers": "reporting.paper_numbers",
    "figures": "reporting.paper_figures", "schematics": "reporting.schematics", "viz": "reporting.notebook_views",
    "report": "reporting.report_writer", "notebook_export": "reporting.notebook_export",
    "rerun": "reporting.rerun_verdicts", "capacity": "reporting.depthnet_figures",
    "meta_budget": "reporting.meta_budget", "pipeline": "reproduce",
}


def _new_name(fullname: str) -> str | None:
    """``metacomp_lite.<former>[.sub]`` -> its new full name; None for a name that did not move."""
    prefix, _, rest = fullname.partition(".")
    if prefix != __name__ or not rest:
        return None
    head, _, sub = rest.partition(".")
    if head not in MOVED:
        return None
    return f"{__name__}.{MOVED[head]}" + (f".{sub}" if sub else "")


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} moved to {new}; the former name goes in the next release (docs/architecture.md)",
                  MovedModuleWarning, stacklevel=3)


class _Alias(importlib.abc.Loader):
    """Loads a former name as the module of its new name (the same object: state and monkeypatches are shared)."""

    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec):  # noqa: ANN001, ANN201 - importlib's protocol
        _warn(spec.name, self.new)
        return importlib.import_module(self.new)

    def exec_module(self, module) -> None:  # noqa: ANN001 - the module is already executed under its new name
        return None


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):  # noqa: ANN001, ANN201, ARG002 - importlib's protocol
        new = _new_name(fullname)
        if new is None:
            return None
        return importlib.util.spec_from_loader(fullname, _Alias(new), is_package=False)


if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _MovedFinder())


def __getattr__(name: str):  # noqa: ANN202 - ``metacomp_lite.tables`` after a bare ``import metacomp_lite``
    if name in MOVED:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
