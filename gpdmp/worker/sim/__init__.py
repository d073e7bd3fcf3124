"""Ball-in-a-cup simulation in MuJoCo: scene generation, reward, perturbations, evaluator."""

from gpdmp.worker.sim.evaluate import Evaluator, Result
from gpdmp.worker.sim.perturb import S1, Perturbation
from gpdmp.worker.sim.scene import CupSpec, build_mjcf, check_length, load_scene

__all__ = ["S1", "CupSpec", "Evaluator", "Perturbation", "Result", "build_mjcf", "check_length",
           "load_scene"]
