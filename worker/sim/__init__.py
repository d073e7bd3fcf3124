"""Ball-in-a-cup simulation in MuJoCo: model generation, reward, perturbations, evaluator."""

from worker.sim.evaluate import Evaluator, Result
from worker.sim.model import CupSpec, build_mjcf, check_length, load_model
from worker.sim.perturb import S1, Perturbation

__all__ = ["S1", "CupSpec", "Evaluator", "Perturbation", "Result", "build_mjcf", "check_length",
           "load_model"]
