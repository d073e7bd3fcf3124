"""Learning one primitive at one task with PoWER in an environment, any plugin's.

The policy is the DMP's weights [D, N]; PoWER (``gpdmp.power``) proposes one rollout per
iteration after 11 initial ones, each run on the perturbed robot (the environment's stream
``streams.exploration(seed)``, rollout number = index in the stream), the return being the
environment's (eq. 28 for ball-in-cup). The learner knows no skill: the environment
(``gpdmp.worker.environment.Environment``) takes the task dict as the job gave it, offers the
perturbation streams and sets the exploration scale.

Stopping rule (every rollout it runs is counted in ``Learned.check_rollouts``; on a robot each
is a real trial):

1. Gate, free: a test is considered only after an update whose preceding exploration rollout
   succeeded (exploration rollouts are perturbed executions of policies near the mean).
2. Test: the paper's validity test on the mean policy, run sequentially on FRESH perturbations
   (stream ``streams.stop_test(seed)``, each draw used once, never again): up to
   ``N_VALIDITY`` rollouts, ending at the first failure; only the rollouts up to and including
   that failure are counted (a robot would stop there), and only those draws are consumed.
   The policy passes with ``N_VALIDITY`` consecutive successes. A learner cannot fit this test:
   every attempt sees new perturbations.
3. Budget: after a failed test of c rollouts, the next test waits until c more exploration
   rollouts have run. So the stopping test never costs more than the learning it judges:
   check_rollouts <= exploration rollouts + N_VALIDITY + 1 (the 1 is the final unperturbed rollout).

The final policy's unperturbed return and success are reported (one rollout).
Verdicts on the learned primitive belong on held-out streams (``streams.heldout(k)``), never on
the stopping test's draws.

Safety gate (``limits``, the robot's: gpdmp.safety): nothing outside them is ever handed to the
environment. A start outside them raises :class:`UnsafePolicy` before any rollout; PoWER's
exploration samples outside them are skipped (never executed, drawn again) and counted in
``Learned.skipped``, not as rollouts (they are no robot trials); the stopping test and the final
rollout run the mean, which stays inside (a convex combination of executed samples, gpdmp.power)
and is checked all the same: a test of a mean outside is not run (counted in ``skipped`` too).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gpdmp.constants import MAX_ROLLOUTS, MAX_SEED, N_VALIDITY
from gpdmp.dmp import DMP, DMPConfig, parse_weights
from gpdmp.power import PowerConfig, exploration_gamma, power
from gpdmp.safety import RobotLimits, peaks, within_limits
from gpdmp.worker.environment import Environment, Task


class UnsafePolicy(ValueError):
    """A policy outside the robot's limits, refused before anything moved; ``violations`` say
    what it exceeds (gpdmp.safety.Peaks.violations)."""

    def __init__(self, what: str, violations: list[str]) -> None:
        super().__init__(f"{what} is outside the robot's limits: {'; '.join(violations)}")
        self.violations = violations


def check_policy(config: DMPConfig, weights: np.ndarray, limits: RobotLimits | None,
                 what: str = "the starting policy") -> None:
    """UnsafePolicy unless the rollout of ``weights`` [D, N] is within ``limits`` (None: no
    limits declared, nothing to check)."""
    if limits is None:
        return
    found = peaks(config, np.asarray(weights, float)[None])
    if not found.within(limits)[0]:
        raise UnsafePolicy(what, found.violations(limits))


def check_seed(seed: int) -> int:
    """Validate a learning seed ([0, MAX_SEED) = [0, 2**32)); return it as int."""
    if not 0 <= int(seed) < MAX_SEED:
        raise ValueError(f"seed must be in [0, 2**32), got {seed}")
    return int(seed)


@dataclasses.dataclass(kw_only=True)
class Learned:
    """A learned primitive and how it was learned.

    Attributes
    ----------
    config : DMPConfig
    weights : ndarray [D, N]
    task : dict
        The task it was learned at, the skill's task dict as given (e.g. ``{"length": 0.37}``).
    reward : float
        Return of the final policy on the unperturbed robot.
    success : bool
        Unperturbed success.
    converged : bool
        Stopped by the stopping test (``N_VALIDITY`` consecutive successes on fresh
        perturbations at ``task``) rather than by the rollout cap; :attr:`valid` says the same.
    rollouts : int
        PoWER exploration rollouts used (11 initial included).
    check_rollouts : int
        Rollouts spent on the stopping tests and the final unperturbed rollout (not exploration,
        not counted above).
    curve : list[tuple[int, float, float]]
        (rollout, return, best return so far) per exploration rollout.
    seed : int
        Seed of PoWER's exploration and of the exploration rollouts' perturbations.
    unstable : int
        Rollouts the simulator could not simulate (scored 0, reported).
    stop_tests : int
        Stopping tests run (passed or failed).
    level : str or None
        Calibration level of the environment it was learned in (None: the environment has none).
    skipped : int
        Policies outside the robot's limits that were not executed: PoWER's exploration samples
        (drawn again) and stopping tests of a mean outside (not rollouts, not in any count above).
    """

    config: DMPConfig
    weights: np.ndarray
    task: dict[str, Any]
    reward: float
    success: bool
    converged: bool
    rollouts: int
    check_rollouts: int
    curve: list[tuple[int, float, float]]
    seed: int
    unstable: int = 0
    stop_tests: int = 0
    level: str | None = None
    skipped: int = 0

    @property
    def valid(self) -> bool:
        """Passed the stopping test at ``task``: the same fact as :attr:`converged`."""
        return self.converged

    @property
    def total_rollouts(self) -> int:
        """Every rollout executed: exploration plus stopping tests plus the final check."""
        return self.rollouts + self.check_rollouts

    def to_dict(self, skill: str) -> dict:
        """The primitive JSON written by ``gpdmp-worker learn --out``."""
        return {
            "skill": skill,
            "task": dict(self.task),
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
            "skipped_samples": self.skipped,
            "learning_curve": [{"rollout": i, "return": r, "best": b} for i, r, b in self.curve],
        }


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


def learn(env: Environment, dmp: DMP, task: Task, *, seed: int = 0,
          max_rollouts: int = MAX_ROLLOUTS, position_std: float | None = None,
          progress: Callable[[dict], None] | None = None,
          limits: RobotLimits | None = None) -> Learned:
    """Run PoWER from ``dmp`` at ``task`` until the policy passes the stopping test.

    Parameters
    ----------
    env : Environment
    dmp : DMP
        Initial policy (config and weights [D, N]).
    task : dict
        The skill's task dict (e.g. ``{"length": 0.37}``), handed to the environment unchanged.
    seed : int
        Seeds PoWER's exploration, the perturbations of the exploration rollouts (stream
        ``env.streams.exploration(seed)``) and those of the stopping test
        (``env.streams.stop_test(seed)``).
    max_rollouts : int
        Cap on exploration rollouts.
    position_std : float or None
        Exploration scale: largest position std at beta = 1 (sets PoWER's gamma); None = the
        environment's ``position_std``.
    progress : callable or None
        Called with ``{"rollouts", "return", "best", "check_rollouts", "skipped"}`` after every
        exploration rollout; an exception raised there aborts learning (it propagates).
    limits : RobotLimits or None
        The robot's limits (module docstring: the safety gate); None: nothing is checked.

    Returns
    -------
    Learned

    Raises
    ------
    UnsafePolicy
        The start ``dmp`` is outside ``limits`` (before any rollout).
    """
    task = dict(task)
    env.check_task(task)
    seed = check_seed(seed)
    config = dmp.config
    env.check_config(config)
    check_policy(config, dmp.weights, limits)
    explore = env.streams.exploration(seed)
    test = _StopTest(env, config, task, env.streams.stop_test(seed), limits)
    unstable_before = _unstable(env)

    def evaluate(weights: np.ndarray) -> np.ndarray:
        start = test.explored
        idx = np.arange(start, start + len(weights))
        res = env.evaluate(config, weights, task, seed=explore, indices=idx)
        test.explored += len(weights)
        test.last_explore_success = bool(res.successes[-1])
        return res.returns

    def callback(record: dict) -> None:
        if progress is not None:
            progress({"rollouts": record["rollouts"], "return": float(record["returns"][-1]),
                      "best": float(record["best"]), "check_rollouts": test.rollouts,
                      "skipped": record["skipped"] + test.skipped})

    def admissible(weights: np.ndarray) -> np.ndarray:
        assert limits is not None  # passed to PoWER only with limits
        return within_limits(config, weights, limits)

    std = env.position_std if position_std is None else position_std
    gamma = tuple(float(g) for g in exploration_gamma(config, std))
    # patience=0: only the stopping test (or the cap) ends learning.
    # final_evaluation=False: `evaluate` is the perturbed robot; the final policy is judged
    # on the unperturbed one below.
    pcfg = PowerConfig(n_initial=11, n_best=10, batch_size=1, max_rollouts=max_rollouts,
                       gamma=gamma, patience=0, final_evaluation=False)
    result = power(evaluate, dmp.weights, pcfg, seed=seed, callback=callback, stop=test,
                   admissible=None if limits is None else admissible)
    check_policy(config, result.theta, limits, "the learned policy")
    unperturbed = env.evaluate(config, result.theta[None], task)
    test.rollouts += 1
    return Learned(config=config, weights=result.theta, task=task,
                   reward=float(unperturbed.returns[0]),
                   success=bool(unperturbed.successes[0]),
                   converged=result.stopped_by == "stop", rollouts=result.n_rollouts,
                   check_rollouts=test.rollouts, curve=list(result.curve), seed=seed,
                   unstable=_unstable(env) - unstable_before, stop_tests=test.n_tests,
                   level=getattr(getattr(env, "level", None), "name", None),
                   skipped=result.skipped + test.skipped)


def _unstable(env: Environment) -> int:
    # Rollouts the simulator could not simulate. Only a simulator counts them: another
    # environment plugin (gpdmp.worker.environment), e.g. a real robot, need not have the counter.
    return int(getattr(getattr(env, "evaluator", None), "n_unstable", 0))


class _StopTest:
    """The stopping rule of the module docstring; called by PoWER with each updated mean."""

    def __init__(self, env: Environment, config: DMPConfig, task: Task, stream: int,
                 limits: RobotLimits | None = None) -> None:
        self.env, self.config, self.task, self.stream = env, config, task, stream
        self.limits = limits
        self.skipped = 0                 # tests not run: the mean outside the limits
        self.explored = 0                # exploration rollouts so far
        self.last_explore_success = False
        self.rollouts = 0                # rollouts of the stopping tests (and the final check)
        self.n_tests = 0
        self._used = 0                   # draws of the stop stream consumed
        self._next_allowed = 0           # exploration count from which a test may run

    def __call__(self, theta: np.ndarray) -> bool:
        if not self.last_explore_success or self.explored < self._next_allowed:
            return False
        if self.limits is not None and not within_limits(self.config, theta, self.limits)[0]:
            self.skipped += 1
            return False
        w = np.repeat(theta[None], N_VALIDITY, axis=0)
        idx = np.arange(self._used, self._used + N_VALIDITY)
        ok = self.env.evaluate(self.config, w, self.task, seed=self.stream,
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
