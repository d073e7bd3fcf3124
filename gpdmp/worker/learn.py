"""Learning one ball-in-cup primitive at one string length with PoWER in the simulation.

The policy is the DMP's weights [2, 55] (dims "y", "z"); PoWER (``gpdmp.power``) proposes
one rollout per iteration after 11 initial ones, each simulated with the perturbed robot
(perturbation stream ``seed``, rollout number = index in the stream), the return being
eq. 28.

Stopping rule (every rollout it runs is counted in ``Learned.check_rollouts``; on a robot each
is a real trial):

1. Gate, free: a test is considered only after an update whose preceding exploration rollout
   succeeded (exploration rollouts are perturbed executions of policies near the mean).
2. Test: the paper's validity test on the mean policy, run sequentially on FRESH perturbations
   (stream ``STOP_STREAM_BASE + seed``, each draw used once, never again): up to
   ``N_VALIDITY`` rollouts, ending at the first failure; only the rollouts up to and including
   that failure are counted (a robot would stop there), and only those draws are consumed.
   The policy passes with ``N_VALIDITY`` consecutive successes. A learner cannot fit this test:
   every attempt sees new perturbations.
3. Budget: after a failed test of c rollouts, the next test waits until c more exploration
   rollouts have run. So the stopping test never costs more than the learning it judges:
   check_rollouts <= exploration rollouts + N_VALIDITY + 1 (the 1 is the final unperturbed rollout).

The final policy's unperturbed return and success are reported (one rollout).
Verdicts on the learned primitive belong on held-out streams
(``BallInCupEnvironment.heldout_successes``), never on the stopping test's draws.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gpdmp import assets
from gpdmp.constants import DEFAULT_SKILL, MAX_ROLLOUTS
from gpdmp.dmp import DMP, DMPConfig, imitate, parse_weights
from gpdmp.environments.ball_in_cup.environment import (
    DIMS,
    N_VALIDITY,
    STOP_STREAM_BASE,
    check_seed,
)
from gpdmp.environments.ball_in_cup.sim.scene import check_length
from gpdmp.power import PowerConfig, exploration_gamma, power
from gpdmp.worker.environment import Environment

DEMONSTRATION = assets.path("demonstration.csv")
N_KERNELS = 55
POSITION_STD = 0.025  # m: largest cup-position std of the exploration at beta = 1 (notes)


@dataclasses.dataclass
class Learned:
    """A learned primitive and how it was learned.

    Attributes
    ----------
    config : DMPConfig
    weights : ndarray [2, N]
    length : float
        Task parameter: string length (m).
    reward : float
        Return of the final policy on the unperturbed robot.
    success, valid : bool
        Unperturbed success; passed the stopping test (``N_VALIDITY`` consecutive successes on
        fresh perturbations) at ``length``.
    rollouts : int
        PoWER exploration rollouts used (11 initial included).
    check_rollouts : int
        Rollouts spent on the stopping tests and the final unperturbed rollout (not exploration,
        not counted above).
    converged : bool
        Stopped by the stopping test rather than by the rollout cap.
    curve : list[tuple[int, float, float]]
        (rollout, return, best return so far) per exploration rollout.
    seed : int
        Seed of PoWER's exploration and of the exploration rollouts' perturbations.
    unstable : int
        Rollouts MuJoCo could not simulate (scored 0, reported).
    stop_tests : int
        Stopping tests run (passed or failed).
    level : str or None
        Calibration level of the environment it was learned in (None: the environment has none).
    """

    config: DMPConfig
    weights: np.ndarray
    length: float
    reward: float
    success: bool
    valid: bool
    rollouts: int
    check_rollouts: int
    converged: bool
    curve: list[tuple[int, float, float]]
    seed: int
    unstable: int = 0
    stop_tests: int = 0
    level: str | None = ""

    @property
    def total_rollouts(self) -> int:
        """Every rollout executed: exploration plus stopping tests plus the final check."""
        return self.rollouts + self.check_rollouts

    @property
    def tag(self) -> str:
        """File name stem of this primitive's JSON and figures, e.g. ``l37cm_seed0``."""
        return f"l{self.length * 100:.0f}cm_seed{self.seed}"

    def to_dict(self) -> dict:
        """The primitive JSON written by ``gpdmp-worker learn --out``."""
        return {
            "skill": DEFAULT_SKILL,
            "task": {"length": self.length},
            "dmp": DMP(self.config, self.weights).to_dict(),
            "reward": self.reward,
            "success": self.success,
            "valid": self.valid,
            "rollouts": self.rollouts,
            "check_rollouts": self.check_rollouts,
            "converged": self.converged,
            "seed": self.seed,
            "unstable_rollouts": self.unstable,
            "stop_tests": self.stop_tests,
            "level": self.level,
            "learning_curve": [{"rollout": i, "return": r, "best": b} for i, r, b in self.curve],
        }


def load_demonstration(path: Path = DEMONSTRATION) -> tuple[np.ndarray, np.ndarray]:
    """Time stamps ``[T]`` (s) and cup positions ``[T, 2]`` (y, z in m) of a demonstration CSV."""
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1:3]


def imitate_demonstration(path: Path = DEMONSTRATION, dt: float = 0.002) -> DMP:
    """The 55-kernel DMP imitating the demonstration (core default fit), one step per sim step."""
    t, pos = load_demonstration(path)
    return imitate(t, pos, dims=DIMS, n_kernels=N_KERNELS, dt=dt)


def load_primitive(path: str | Path) -> DMP:
    """Read a primitive JSON (as ``learn --out`` writes it, or a bare DMP dict).

    Raises
    ------
    ValueError
        Unreadable file, not JSON, or weights that do not fit the config.
    """
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ValueError(f"cannot read init file {path}: {exc.strerror or exc}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"init file {path} is not JSON: {exc}") from None
    if not isinstance(d, dict):
        raise ValueError(f"init file {path} must hold a JSON object")
    d = d.get("dmp", d)
    try:
        config = DMPConfig.from_dict(d["config"])
        # The core writes weights per dimension name; a plain [D, N] list is accepted too.
        weights = parse_weights(config, d["weights"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"init file {path} is not a primitive (a DMP config and weights of "
                         f"shape [D, N] that fit it): {type(exc).__name__}: {exc}") from None
    return DMP(config, weights)


def learn(env: Environment, dmp: DMP, length: float, *, seed: int = 0,
          max_rollouts: int = MAX_ROLLOUTS, position_std: float = POSITION_STD,
          progress: Callable[[dict], None] | None = None) -> Learned:
    """Run PoWER from ``dmp`` at string length ``length`` (m) until it passes the stopping test.

    Parameters
    ----------
    env : BallInCupEnvironment
    dmp : DMP
        Initial policy (config and weights [2, N]).
    length : float
        String length (m).
    seed : int
        Seeds PoWER's exploration, the perturbations of the exploration rollouts (stream
        ``seed``) and those of the stopping test (stream ``STOP_STREAM_BASE + seed``).
    max_rollouts : int
        Cap on exploration rollouts.
    position_std : float
        Exploration scale: largest cup-position std (m) at beta = 1 (sets PoWER's gamma).
    progress : callable or None
        Called with ``{"rollouts", "return", "best", "check_rollouts"}`` after every
        exploration rollout; an exception raised there aborts learning (it propagates).

    Returns
    -------
    Learned
    """
    length = check_length(length)
    seed = check_seed(seed)
    config = dmp.config
    env.check_config(config)
    test = _StopTest(env, config, length, seed)
    unstable_before = _unstable(env)

    def evaluate(weights: np.ndarray) -> np.ndarray:
        start = test.explored
        idx = np.arange(start, start + len(weights))
        res = env.evaluate(config, weights, length, seed=seed, indices=idx)
        test.explored += len(weights)
        test.last_explore_success = bool(res.successes[-1])
        return res.returns

    def callback(record: dict) -> None:
        if progress is not None:
            progress({"rollouts": record["rollouts"], "return": float(record["returns"][-1]),
                      "best": float(record["best"]), "check_rollouts": test.rollouts})

    gamma = tuple(float(g) for g in exploration_gamma(config, position_std))
    # patience=0: only the stopping test (or the cap) ends learning.
    # final_evaluation=False: `evaluate` is the perturbed robot; the final policy is judged
    # on the unperturbed one below.
    pcfg = PowerConfig(n_initial=11, n_best=10, batch_size=1, max_rollouts=max_rollouts,
                       gamma=gamma, patience=0, final_evaluation=False)
    result = power(evaluate, dmp.weights, pcfg, seed=seed, callback=callback, stop=test)
    unperturbed = env.evaluate(config, result.theta[None], length)
    test.rollouts += 1
    converged = result.stopped_by == "stop"
    return Learned(config, result.theta, length, float(unperturbed.returns[0]),
                   bool(unperturbed.successes[0]), converged, result.n_rollouts, test.rollouts,
                   converged, list(result.curve), seed,
                   _unstable(env) - unstable_before, test.n_tests,
                   getattr(getattr(env, "level", None), "name", None))


def _unstable(env) -> int:
    # Rollouts the simulator could not simulate. Only a simulator counts them: another
    # environment plugin (gpdmp.worker.environment), e.g. a real robot, need not have the counter.
    return int(getattr(getattr(env, "evaluator", None), "n_unstable", 0))


class _StopTest:
    """The stopping rule of the module docstring; called by PoWER with each updated mean."""

    def __init__(self, env: Environment, config: DMPConfig, length: float,
                 seed: int) -> None:
        self.env, self.config, self.length = env, config, length
        self.stream = STOP_STREAM_BASE + seed
        self.explored = 0                # exploration rollouts so far
        self.last_explore_success = False
        self.rollouts = 0                # rollouts of the stopping tests (and the final check)
        self.n_tests = 0
        self._used = 0                   # draws of the stop stream consumed
        self._next_allowed = 0           # exploration count from which a test may run

    def __call__(self, theta: np.ndarray) -> bool:
        if not self.last_explore_success or self.explored < self._next_allowed:
            return False
        w = np.repeat(theta[None], N_VALIDITY, axis=0)
        idx = np.arange(self._used, self._used + N_VALIDITY)
        ok = self.env.evaluate(self.config, w, self.length, seed=self.stream,
                                indices=idx).successes
        # Sequential: a robot stops at the first failure, so only the draws up to it are
        # executed, counted and consumed; the batch simulated beyond it is discarded unseen.
        cost = N_VALIDITY if ok.all() else int(np.argmin(ok)) + 1
        self._used += cost
        self.rollouts += cost
        self.n_tests += 1
        if ok.all():
            return True
        self._next_allowed = self.explored + cost
        return False
