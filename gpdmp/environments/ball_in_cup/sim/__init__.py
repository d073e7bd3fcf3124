"""Ball-in-a-cup simulation in MuJoCo: scene generation, reward, perturbations, evaluator."""

from gpdmp.environments.ball_in_cup.sim.evaluate import Evaluator, Result
from gpdmp.environments.ball_in_cup.sim.perturb import S1, Perturbation
from gpdmp.environments.ball_in_cup.sim.scene import CupSpec, build_mjcf, check_length, load_scene

__all__ = ["S1", "CupSpec", "Evaluator", "Perturbation", "Result", "build_mjcf", "check_length",
           "load_scene"]
