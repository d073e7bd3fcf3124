"""gpdmp numerical core: DMPs, the global parametric model, model selection, baselines, PoWER.

Pure numpy/scipy/scikit-learn: no I/O, no web, no simulator. The service (`gpdmp.service`) and
the worker (`gpdmp.worker`) are thin layers over it. See docs/core-api.md for the shapes.

The names below are loaded on first use (PEP 562), not on ``import gpdmp``: every
``gpdmp.service`` and ``gpdmp.worker`` module is imported through this package, and their
command lines must be able to set thread limits before numpy loads (and answer ``--help``
without loading scikit-learn).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gpdmp.baselines import GPR, LWR, METHODS, Estimator, NearestNeighbour, make_estimator
    from gpdmp.dmp import (
        DMP,
        IMITATION_METHODS,
        BatchTrajectory,
        DMPConfig,
        Trajectory,
        WeightsError,
        imitate,
        parse_weights,
        rollout_batch,
    )
    from gpdmp.model import PolynomialModel
    from gpdmp.power import CorrelatedNoise, PowerConfig, PowerResult, exploration_gamma, power
    from gpdmp.selection import (
        CRITERIA,
        SelectionResult,
        SelectionSettings,
        fit_global_model,
        select_orders,
    )
    from gpdmp.stats import SufficientStats

__all__ = [
    "CRITERIA", "DMP", "GPR", "IMITATION_METHODS", "LWR", "METHODS", "BatchTrajectory",
    "CorrelatedNoise", "Estimator",
    "DMPConfig", "NearestNeighbour", "PolynomialModel", "PowerConfig", "PowerResult",
    "SelectionResult", "SelectionSettings", "SufficientStats", "Trajectory", "exploration_gamma",
    "fit_global_model",
    "WeightsError", "imitate", "make_estimator", "parse_weights", "power", "rollout_batch",
    "select_orders",
]


# Public name -> the module that defines it.
_HOME = {name: module for module, names in {
    "gpdmp.baselines": ("GPR", "LWR", "METHODS", "Estimator", "NearestNeighbour", "make_estimator"),
    "gpdmp.dmp": ("DMP", "IMITATION_METHODS", "BatchTrajectory", "DMPConfig", "Trajectory",
                  "WeightsError", "imitate", "parse_weights", "rollout_batch"),
    "gpdmp.model": ("PolynomialModel",),
    "gpdmp.power": ("CorrelatedNoise", "PowerConfig", "PowerResult", "exploration_gamma",
                    "power"),
    "gpdmp.selection": ("CRITERIA", "SelectionResult", "SelectionSettings", "fit_global_model",
                        "select_orders"),
    "gpdmp.stats": ("SufficientStats",),
}.items() for name in names}


def __getattr__(name: str) -> Any:
    module = _HOME.get(name)
    if module is None:
        raise AttributeError(f"module 'gpdmp' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


class _Package(types.ModuleType):
    """Keeps ``gpdmp.power`` the function when the submodule of the same name is imported.

    Importing ``gpdmp.power`` (the module) sets the package's attribute ``power`` to it; with
    the names loaded eagerly, the function was bound after that and won. Loaded lazily, the
    import would come later and replace the function, so the package refuses that one rebinding
    (``from gpdmp.power import ...`` reads sys.modules and is unaffected).
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _HOME and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
