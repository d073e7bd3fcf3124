"""Named calibration levels of the simulated task: cup geometry plus perturbation magnitudes.

A level fixes everything that decides how tolerant the task is: the cup's inner half-width and
depth (``gpdmp.environments.ball_in_cup.sim.scene.CupSpec``, filled into
``assets/ball_in_cup.xml``) and the perturbed robot's magnitudes
(``gpdmp.environments.ball_in_cup.sim.perturb.Perturbation``). The string length is per rollout.

- ``S1``: the level before calibration (cup 0.045 m half-width, 0.08 m deep; tracking noise
  1.5 mm). A policy learned at 0.37 m is valid there only.
- ``C1`` .. ``C19``: the settings tried by the calibration against the paper's two baselines
  (``gpdmp.environments.ball_in_cup.experiments.calibration``; table in
  ``benchmarks/results/paper/``). The cup size, the tracking noise and the string-length jitter
  vary; the ball's initial offset and velocity keep their S1 magnitudes.
  Superseded (issue 16): at the chosen C17 (a 21 cm cup) the imitated demonstration already
  succeeded, so learning was barely needed.
- ``S1``, ``F1`` .. ``F3``: the faithful candidates of the preregistered calibration
  (``benchmarks/results/paper/protocol.json``): a 9 cm cup (the 4 cm ball's toy), tracking
  noise 1.0 / 1.5 / 2.0 mm, depth 8 or 10 cm.
- ``DEFAULT_LEVEL``: the level the calibration chose; the default of ``BallInCupEnvironment()``,
  hence of the worker, the main job and the jobs.
"""

from __future__ import annotations

import dataclasses

from gpdmp.environments.ball_in_cup.sim import perturb
from gpdmp.environments.ball_in_cup.sim.scene import CupSpec


@dataclasses.dataclass(frozen=True)
class Level:
    """A named task tolerance: cup size (m) and perturbation magnitudes."""

    name: str
    half_width: float
    depth: float
    perturbation: perturb.Perturbation

    def spec(self, length: float = 0.37) -> CupSpec:
        """The cup of this level at string length ``length`` (m)."""
        return CupSpec(length, half_width=self.half_width, depth=self.depth)

    def to_dict(self) -> dict:
        return {"name": self.name, "half_width": self.half_width, "depth": self.depth,
                "perturbation": self.perturbation.to_dict()}


def _level(name: str, half_width: float, depth: float, tracking_std: float = 0.0015,
           length_jitter: float = 0.002) -> Level:
    return Level(name, half_width, depth,
                 dataclasses.replace(perturb.S1, tracking_std=tracking_std,
                                     length_jitter=length_jitter))


LEVELS: dict[str, Level] = {lv.name: lv for lv in (
    _level("S1", 0.045, 0.08),
    _level("C1", 0.060, 0.08),
    _level("C2", 0.075, 0.10),
    _level("C3", 0.075, 0.10, tracking_std=0.0010),
    _level("C4", 0.090, 0.12),
    _level("C5", 0.090, 0.12, tracking_std=0.0010),
    _level("C6", 0.090, 0.12, tracking_std=0.0025),
    _level("C7", 0.075, 0.10, tracking_std=0.0025),
    _level("C8", 0.105, 0.14),
    _level("C9", 0.105, 0.14, tracking_std=0.0025),
    _level("C10", 0.090, 0.12, length_jitter=0.005),
    _level("C11", 0.075, 0.10, length_jitter=0.005),
    _level("C12", 0.090, 0.12, tracking_std=0.0025, length_jitter=0.005),
    _level("C13", 0.060, 0.08, length_jitter=0.005),
    _level("C14", 0.105, 0.14, tracking_std=0.0040),
    _level("C15", 0.090, 0.12, tracking_std=0.0040),
    _level("C16", 0.075, 0.10, tracking_std=0.0035),
    _level("C17", 0.105, 0.14, tracking_std=0.0030, length_jitter=0.005),
    _level("C18", 0.105, 0.14, tracking_std=0.0040, length_jitter=0.005),
    _level("C19", 0.090, 0.12, tracking_std=0.0030, length_jitter=0.005),
    # The faithful candidates (issue 16, benchmarks/results/paper/protocol.json): the 9 cm
    # ball-in-a-cup toy of S1 with the demonstration made for it; only the arm's tracking
    # noise and the cup's depth vary.
    _level("F1", 0.045, 0.08, tracking_std=0.0010),
    _level("F2", 0.045, 0.08, tracking_std=0.0020),
    _level("F3", 0.045, 0.10),
)}
DEFAULT_LEVEL = "F2"


def get_level(name: str | None = None) -> Level:
    """The level called ``name`` (None = ``DEFAULT_LEVEL``); ValueError if unknown."""
    name = DEFAULT_LEVEL if name is None else name
    try:
        return LEVELS[name]
    except KeyError:
        raise ValueError(f"unknown level {name!r}; choose from {sorted(LEVELS)}") from None
