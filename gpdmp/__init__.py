"""gpdmp numerical core: DMPs, the global parametric model, model selection, baselines, PoWER.

Pure numpy/scipy/scikit-learn: no I/O, no web, no simulator. The service (`service/`) and the
worker (`worker/`) are thin layers over it. See docs/core-api.md for the shapes.
"""

from gpdmp.baselines import GPR, LWR, METHODS, NearestNeighbour, make_estimator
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

__all__ = [
    "CRITERIA", "DMP", "GPR", "IMITATION_METHODS", "LWR", "METHODS", "BatchTrajectory",
    "CorrelatedNoise",
    "DMPConfig", "NearestNeighbour", "PolynomialModel", "PowerConfig", "PowerResult",
    "SelectionResult", "SelectionSettings", "Trajectory", "exploration_gamma", "fit_global_model",
    "WeightsError", "imitate", "make_estimator", "parse_weights", "power", "rollout_batch",
    "select_orders",
]
