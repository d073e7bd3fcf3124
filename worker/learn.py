"""Learning one ball-in-cup primitive at one string length with PoWER in the simulation.

The policy is the DMP's weights [2, 55] (dims "y", "z"); PoWER (``gpdmp.power``) proposes
one rollout per iteration after 11 initial ones, each simulated with the perturbed robot
(perturbation stream ``seed``, rollout number = index in the stream), the return being
eq. 28. Learning stops when the mean policy succeeds without perturbation AND passes the
paper's validity test (10 consecutive perturbed successes, fixed perturbations): the primitive
then works on the imperfect robot, which is what the database should store.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gpdmp.dmp import DMP, DMPConfig, imitate
from gpdmp.power import PowerConfig, exploration_gamma, power
from worker.sim.model import ASSETS, check_length
from worker.task import DIMS, N_VALIDITY, BallInCupTask, check_seed

SKILL = "ball-in-cup"
DEMONSTRATION = ASSETS / "demonstration.csv"
N_KERNELS = 55
POSITION_STD = 0.025  # m: largest cup-position std of the exploration at beta = 1 (notes)
MAX_ROLLOUTS = 400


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
        Return of the final policy on the nominal (unperturbed) robot.
    success, valid : bool
        Nominal success; the validity test at ``length``.
    rollouts : int
        PoWER exploration rollouts used (11 initial included).
    check_rollouts : int
        Rollouts spent on the stopping test and the final verdict (nominal rollouts and
        validity tests, each policy's at most once; not exploration, not counted above).
    converged : bool
        Stopped by the success-and-validity test rather than by the rollout cap.
    curve : list[tuple[int, float, float]]
        (rollout, return, best return so far) per exploration rollout.
    seed : int
        Seed of PoWER's exploration and of the exploration rollouts' perturbations.
    unstable : int
        Rollouts MuJoCo could not simulate (scored 0, reported).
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

    @property
    def tag(self) -> str:
        """File name stem of this primitive's JSON and figures, e.g. ``l37cm_seed0``."""
        return f"l{self.length * 100:.0f}cm_seed{self.seed}"

    def to_dict(self) -> dict:
        """The primitive JSON written by ``gpdmp-worker learn --out``."""
        return {
            "skill": SKILL,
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
        raw = d["weights"]
        # The core writes weights per dimension name; a plain [D, N] list is accepted too.
        rows = [raw[k] for k in config.dims] if isinstance(raw, dict) else raw
        # Strict numbers, as the service takes them: numpy would read "1.5" and true as floats.
        if not all(isinstance(v, int | float) and not isinstance(v, bool)
                   for row in rows for v in row):
            raise ValueError("weights must be JSON numbers")
        weights = np.asarray(rows, dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"init file {path} is not a primitive (DMP config + weights): "
                         f"{exc!r}") from None
    if weights.shape != (config.n_dims, config.n_kernels):
        raise ValueError(f"init file {path}: weights have shape {list(weights.shape)}, expected "
                         f"[{config.n_dims}, {config.n_kernels}] from its DMP config")
    if not np.all(np.isfinite(weights)):
        raise ValueError(f"init file {path}: weights must be finite")
    return DMP(config, weights)


def learn(task: BallInCupTask, dmp: DMP, length: float, *, seed: int = 0,
          max_rollouts: int = MAX_ROLLOUTS, position_std: float = POSITION_STD,
          progress: Callable[[dict], None] | None = None) -> Learned:
    """Run PoWER from ``dmp`` at string length ``length`` (m) until success and validity.

    Parameters
    ----------
    task : BallInCupTask
    dmp : DMP
        Initial policy (config and weights [2, N]).
    length : float
        String length (m).
    seed : int
        Seeds PoWER's exploration and the perturbations of the exploration rollouts.
    max_rollouts : int
        Cap on exploration rollouts.
    position_std : float
        Exploration scale: largest cup-position std (m) at beta = 1 (sets PoWER's gamma).
    progress : callable or None
        Called with ``{"rollouts", "return", "best"}`` after every exploration rollout.

    Returns
    -------
    Learned
    """
    length = check_length(length)
    seed = check_seed(seed)
    config = dmp.config
    task.check_config(config)
    verdict = _Verdict(task, config, length)
    counter = {"explore": 0}
    unstable_before = task.evaluator.n_unstable

    def evaluate(weights: np.ndarray) -> np.ndarray:
        start = counter["explore"]
        idx = np.arange(start, start + len(weights))
        counter["explore"] += len(weights)
        return task.evaluate(config, weights, length, seed=seed, indices=idx).returns

    def stop(theta: np.ndarray) -> bool:
        return verdict.nominal(theta)[1] and verdict.valid(theta)

    def callback(record: dict) -> None:
        if progress is not None:
            progress({"rollouts": record["rollouts"], "return": float(record["returns"][-1]),
                      "best": float(record["best"])})

    gamma = tuple(float(g) for g in exploration_gamma(config, position_std))
    # patience=0: only success-and-validity (or the cap) ends learning, as the issue asks.
    # final_evaluation=False: `evaluate` is the perturbed robot; the verdict below judges the
    # final policy on the nominal one instead.
    pcfg = PowerConfig(n_initial=11, n_best=10, batch_size=1, max_rollouts=max_rollouts,
                       gamma=gamma, patience=0, final_evaluation=False)
    result = power(evaluate, dmp.weights, pcfg, seed=seed, callback=callback, stop=stop)
    # The final policy is the mean the last stop test judged: its verdicts are reused.
    reward, success = verdict.nominal(result.theta)
    return Learned(config, result.theta, length, reward, success, verdict.valid(result.theta),
                   result.n_rollouts, verdict.rollouts, result.stopped_by == "stop",
                   [tuple(c) for c in result.curve], seed,
                   task.evaluator.n_unstable - unstable_before)


class _Verdict:
    """Nominal rollout and validity test of the latest mean policy, each simulated at most
    once per policy: the stop test and the final verdict share them."""

    def __init__(self, task: BallInCupTask, config: DMPConfig, length: float) -> None:
        self.task, self.config, self.length = task, config, length
        self.rollouts = 0  # simulated here, apart from exploration
        self._theta: np.ndarray | None = None
        self._nominal: tuple[float, bool] | None = None
        self._valid: bool | None = None

    def _judge(self, theta: np.ndarray) -> None:
        if self._theta is None or not np.array_equal(theta, self._theta):
            self._theta, self._nominal, self._valid = theta.copy(), None, None

    def nominal(self, theta: np.ndarray) -> tuple[float, bool]:
        """(return, success) of ``theta [2, N]`` on the unperturbed robot."""
        self._judge(theta)
        if self._nominal is None:
            res = self.task.evaluate(self.config, theta[None], self.length)
            self.rollouts += 1
            self._nominal = float(res.returns[0]), bool(res.successes[0])
        return self._nominal

    def valid(self, theta: np.ndarray) -> bool:
        """The validity test of ``theta [2, N]`` (``N_VALIDITY`` perturbed successes)."""
        self._judge(theta)
        if self._valid is None:
            n_ok = self.task.perturbed_successes(self.config, theta, self.length)
            self.rollouts += N_VALIDITY
            self._valid = n_ok == N_VALIDITY
        return self._valid
