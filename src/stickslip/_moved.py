"""The import paths of the modules that moved into the layered packages in 0.2
(docs/architecture.md): each still imports, with a DeprecationWarning, as a module whose
names are those of the module at its new place. They go in the release after."""

from __future__ import annotations

import importlib
import sys
import types
import warnings
from importlib.abc import Loader, MetaPathFinder
from importlib.util import spec_from_loader

MOVED = {
    "stickslip.aside": "stickslip.simulate.aside",
    "stickslip.auc": "stickslip.analysis.auc",
    "stickslip.checkpoint": "stickslip.store.checkpoint",
    "stickslip.config": "stickslip.model.config",
    "stickslip.distributed": "stickslip.orchestrate.dask",  # and SPLIT's
    "stickslip.engine": "stickslip.model.engine",
    "stickslip.ensemble": "stickslip.orchestrate.ensemble",
    "stickslip.errors": "stickslip.model.errors",
    "stickslip.events": "stickslip.analysis.slips",  # and SPLIT's
    "stickslip.forecast_results": "stickslip.forecast.results",
    "stickslip.frame": "stickslip.model.frame",
    "stickslip.h5check": "stickslip.store.h5check",
    "stickslip.job": "stickslip.orchestrate.job",
    "stickslip.plots": "stickslip.present.plots",
    "stickslip.replay": "stickslip.simulate.replay",
    "stickslip.report": "stickslip.present.report",
    "stickslip.run": "stickslip.simulate.run",
    "stickslip.verdict": "stickslip.analysis.verdict",
}
# Old modules whose names are now in several: the first of MOVED, then these.
SPLIT = {"stickslip.distributed": ("stickslip.orchestrate.sweep", "stickslip.calibrate.trial",
                                   "stickslip.present.plots"),
         "stickslip.job": ("stickslip.orchestrate.stages",),
         "stickslip.events": ("stickslip.analysis.epochs", "stickslip.analysis.rise"),
         "stickslip.report": ("stickslip.present.page", "stickslip.present.figures")}  # fmt: skip
# Two old modules are packages now: their old names resolve through the package.
PACKAGED = {"stickslip.analysis": ("stickslip.analysis.runs",),
            "stickslip.forecast": tuple(f"stickslip.forecast.{m}" for m in (
                "driver", "evaluation", "models", "splits", "features", "labels",
                "measuring", "results"))}  # fmt: skip


def warn(old: str, new: str) -> None:
    warnings.warn(f"{old} moved to {new}; the old name goes in the next release",
                  DeprecationWarning, stacklevel=3)  # fmt: skip


def serving(label: str, places, on_found=None):
    """A module __getattr__ that serves the names of the modules `places` (dotted names,
    imported on first use), the first that has it; `on_found(name, place)` is called for
    each name served. A name none has: AttributeError naming `label`."""

    def __getattr__(name: str):
        if not name.startswith("__"):
            for place in places:
                module = importlib.import_module(place)
                if hasattr(module, name):
                    if on_found is not None:
                        on_found(name, place)
                    return getattr(module, name)
        raise AttributeError(f"module {label!r} has no attribute {name!r}")

    return __getattr__


def forwarder(package: str):
    """A package's module __getattr__ that serves the names of the module it replaced,
    each with a DeprecationWarning."""
    return serving(package, PACKAGED[package],
                   lambda name, place: warn(f"{package}.{name}", f"{place}.{name}"))  # fmt: skip


class _Moved(MetaPathFinder, Loader):
    """Finds an old module name and loads a module forwarding to the new one."""

    def find_spec(self, name, path=None, target=None):
        return spec_from_loader(name, self) if name in MOVED else None

    def create_module(self, spec):
        return types.ModuleType(spec.name, f"Deprecated: moved to {MOVED[spec.name]}.")

    def exec_module(self, module) -> None:
        old = module.__name__
        places = (MOVED[old], *SPLIT.get(old, ()))
        modules = [importlib.import_module(m) for m in places]  # an old name's import fails now
        module.__getattr__ = serving(old, places)
        module.__dir__ = lambda: sorted({n for m in modules for n in dir(m)})
        warn(old, MOVED[old])


def install() -> None:
    """Serve the old names (once per process), after every ordinary finder."""
    if not any(isinstance(f, _Moved) for f in sys.meta_path):
        sys.meta_path.append(_Moved())
