"""Design sweeps on Dask's distributed scheduler: many scenarios in one command.

``prpr_nlp.sweep(path_or_dict, out, scheduler=None, workers=None, resume=False,
progress=None)`` runs a sweep file (docs/sweeps.md); this package is callable, so the
same call works as ``prpr_nlp.sweep.sweep(...)``. Importing it imports no Dask: the
engine (:mod:`.engine`) is loaded when a sweep runs.

Modules: :mod:`.spec` (the sweep file and its points), :mod:`.tasks` (one case of one
point, on a worker), :mod:`.engine` (Dask), :mod:`.results` (sweep.csv, sweep.md),
:mod:`.plots` (figures) and :mod:`.cli` (the ``sweep`` subcommand).
"""

from __future__ import annotations

import sys
import types


def sweep(source, out, scheduler=None, workers=None, resume=False, progress=None):
    """Run a sweep; see :func:`prpr_nlp.sweep.engine.sweep`."""
    from .engine import sweep as run_sweep

    return run_sweep(source, out, scheduler=scheduler, workers=workers, resume=resume, progress=progress)


def load_sweep(source):
    """Read and validate a sweep file; see :func:`prpr_nlp.sweep.spec.load_sweep`."""
    from .spec import load_sweep as load

    return load(source)


class _CallableModule(types.ModuleType):
    """``prpr_nlp.sweep(...)``: the package attribute is this module, so calling it runs a sweep."""

    def __call__(self, *args, **kwargs):
        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule

__all__ = ["load_sweep", "sweep"]
