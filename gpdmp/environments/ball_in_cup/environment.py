"""The ball-in-cup environment: DMP weights and a task ``{"length": l}`` in, returns,
successes, validity out.

Glues the numerical core's DMP (``gpdmp.dmp.rollout_batch``) to the simulation
(``gpdmp.environments.ball_in_cup.sim.evaluate.Evaluator``): the DMP's position and velocity at
every sim step are the actuator controls, one DMP step per sim step. After the DMP's duration
the cup is brought to rest (velocity decaying with time constant ``STOP_TIME``) and held for
``hold`` seconds in all, so the ball can settle before success is judged. The hold is not the DMP
integrated past its duration: with imitated weights its forcing term does not vanish after T (the
last kernels' weights are large), and the cup would keep travelling, up to 0.8 m/s and 0.19 m, while
success is being judged.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from gpdmp import streams
from gpdmp.constants import N_VALIDITY
from gpdmp.dmp import DMPConfig, rollout_batch
from gpdmp.environments.ball_in_cup.sim import perturb
from gpdmp.environments.ball_in_cup.sim.evaluate import Evaluator, Result
from gpdmp.environments.ball_in_cup.sim.levels import Level, get_level
from gpdmp.environments.ball_in_cup.sim.scene import CupSpec, check_length
from gpdmp.worker.environment import KEYED_STREAMS, check_sim_config

HOLD = 0.6            # s the cup is held still after the DMP (the last 10 % lie inside it)
STOP_TIME = 0.05      # s time constant of the cup's stop at the start of the hold
# Perturbation streams (gpdmp.streams): every draw is keyed by (purpose, number, index) with a
# fixed-length key, so streams of different purposes never share a draw:
# - exploration of learning seed s: stream (EXPLORATION, s);
# - the stopping test of learning seed s: (STOP_TEST, s), each draw used once
#   (gpdmp.worker.learn), so the learner cannot fit a fixed set;
# - held-out verdicts (validity ranges, success rates): (HELDOUT, k), never seen by any learner;
# - calibration of the simulation against the paper's baselines: (CALIBRATION, k), disjoint from
#   every verdict draw;
# - VALIDITY_SEED: the fixed legacy validity stream (`validity`), kept for the simulation
#   benchmark's comparison with the earlier protocol only.
VALIDITY_SEED = streams.stream(streams.Purpose.ADHOC, 2**39 + 1000)
DIMS = ("y", "z")
POSITION_STD = 0.025  # m: largest cup-position std of the exploration at beta = 1 (notes)
# A swing is 2-3 s; a primitive far longer is a wrong file, and its rollouts (traces held in
# memory, a DMP map of T x N per config) would exhaust the machine before failing.
MAX_DURATION = 10.0   # s


# The streams above as the learner, `gpdmp-worker validate` and the experiments ask for them.
STREAMS = KEYED_STREAMS


def calibration_stream(k: int) -> int:
    """Calibration stream k (``gpdmp.environments.ball_in_cup.experiments.calibration``)."""
    return streams.stream(streams.Purpose.CALIBRATION, k)


@dataclasses.dataclass
class Validity:
    """Verdict of the validity test at one string length.

    Attributes
    ----------
    length : float
        String length (m).
    valid : bool
        All ``N_VALIDITY`` perturbed rollouts succeeded.
    n_success : int
        How many of them succeeded.
    unperturbed_return, unperturbed_success : float, bool
        The unperturbed rollout.
    """

    length: float
    valid: bool
    n_success: int
    unperturbed_return: float
    unperturbed_success: bool


class BallInCupEnvironment:
    """Ball-in-a-cup at any string length, for primitives with dims ("y", "z"): the skill
    ``ball-in-cup``'s environment (``gpdmp.worker.environment.Environment``); its task is
    ``{"length": l}``, the string length in m.

    The methods below :meth:`evaluate` (the validity test, held-out success rates) are this
    plugin's own, for its experiments and benchmarks; they take the string length (m).

    Parameters
    ----------
    spec : CupSpec or None
        Cup model parameters (default: the level's cup at 0.37 m; the length is per call).
    perturbation : perturb.Perturbation or None
        Magnitudes of perturbed rollouts (default: the level's).
    nthread : int or None
        Threads of the rollout pool.
    hold : float
        Seconds the cup is held at the DMP goal after the DMP's duration.
    level : str or None
        Calibration level (``gpdmp.environments.ball_in_cup.sim.levels``; None =
        ``DEFAULT_LEVEL``), which supplies ``spec`` and ``perturbation`` where they are not given.
    """

    def __init__(self, spec: CupSpec | None = None,
                 perturbation: perturb.Perturbation | None = None,
                 nthread: int | None = None, hold: float = HOLD,
                 level: str | None = None) -> None:
        self.level: Level = get_level(level)
        spec = spec if spec is not None else self.level.spec()
        perturbation = perturbation if perturbation is not None else self.level.perturbation
        self.evaluator = Evaluator(spec, perturbation, nthread)
        self.hold = hold

    streams = STREAMS
    position_std = POSITION_STD

    def close(self) -> None:
        """Stop the evaluator's thread pool."""
        self.evaluator.close()

    def check_config(self, config: DMPConfig) -> None:
        """Raise ValueError unless ``config`` drives this simulation (dims, dt, duration)."""
        check_sim_config(config, DIMS, self.evaluator.dt)
        if config.duration > MAX_DURATION:
            raise ValueError(f"primitive duration {config.duration} s exceeds {MAX_DURATION} s")

    def check_task(self, task: Mapping[str, Any]) -> None:
        """Raise ValueError unless the scene can model ``task``: ``{"length": l}`` with l longer
        than the ball's radius plus the perturbations' string jitter (a shorter string would
        pull the ball into the cup's floor). Whether l belongs to the skill is the skill's
        ``limits`` ([0.2, 0.6] m in assets/skills/ball-in-cup.json), checked by the service."""
        spec, jitter = self.evaluator.spec, self.evaluator.perturbation.length_jitter
        check_length(_length(task), spec.ball_radius + jitter)

    def n_steps(self, config: DMPConfig) -> int:
        """Steps T of a rollout of ``config``: the DMP's steps plus the hold."""
        return config.n_steps + int(round(self.hold / config.dt))

    def controls(self, config: DMPConfig, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Commanded cup position (m) and velocity (m/s) ``[P, T, 2]`` for weights [P, 2, N].

        Rows ``0..config.n_steps-1`` are the DMP; the rest is the hold: from the DMP's final
        position x_T and velocity v_T the cup stops smoothly, v(s) = v_T exp(-s / STOP_TIME),
        x(s) = x_T + v_T STOP_TIME (1 - exp(-s / STOP_TIME)).
        """
        traj = rollout_batch(config, weights)
        n_dmp, n_all = config.n_steps, self.n_steps(config)
        s = np.arange(1, n_all - n_dmp + 1) * config.dt
        decay = np.exp(-s / STOP_TIME)[None, :, None]
        pos = np.empty((traj.pos.shape[0], n_all, traj.pos.shape[2]))
        vel = np.empty_like(pos)
        pos[:, :n_dmp], vel[:, :n_dmp] = traj.pos, traj.vel
        x_end, v_end = traj.pos[:, -1:], traj.vel[:, -1:]
        pos[:, n_dmp:] = x_end + v_end * STOP_TIME * (1 - decay)
        vel[:, n_dmp:] = v_end * decay
        return pos, vel

    def evaluate(self, config: DMPConfig, weights: np.ndarray, task: Mapping[str, Any], *,
                 seed: int | None = None, indices: np.ndarray | None = None,
                 traces: bool = False) -> Result:
        """Roll out P weight sets ``[P, 2, N]`` at the task ``{"length": l}`` (m) in one call.

        ``seed`` None = the unperturbed robot; otherwise rollout i of the batch
        gets perturbation ``indices[i]`` (default i) of stream ``seed``.
        """
        self.check_config(config)
        pos, vel = self.controls(config, np.asarray(weights, dtype=float))
        return self.evaluator.simulate(_length(task), pos, vel, seed=seed, indices=indices,
                                       traces=traces)

    def perturbed_successes(self, config: DMPConfig, weights: np.ndarray, length: float,
                            seed: int = VALIDITY_SEED) -> int:
        """Successes among the validity test's ``N_VALIDITY`` perturbed rollouts of ``weights
        [2, N]`` at ``length`` (fixed perturbations 0..N-1 of stream ``seed``)."""
        w = np.repeat(np.asarray(weights, dtype=float)[None], N_VALIDITY, axis=0)
        return int(self.evaluate(config, w, {"length": length}, seed=seed).successes.sum())

    def validity(self, config: DMPConfig, weights: np.ndarray, length: float,
                 seed: int = VALIDITY_SEED) -> Validity:
        """The paper's test: is ``weights [2, N]`` valid at ``length``?

        Valid = ``N_VALIDITY`` consecutive perturbed rollouts (:meth:`perturbed_successes`)
        all succeed; the unperturbed rollout is reported alongside.
        """
        unperturbed = self.evaluate(config, np.asarray(weights, dtype=float)[None],
                                    {"length": length})
        n_ok = self.perturbed_successes(config, weights, length, seed)
        return Validity(float(length), n_ok == N_VALIDITY, n_ok, float(unperturbed.returns[0]),
                        bool(unperturbed.successes[0]))

    def validity_range(self, config: DMPConfig, weights: np.ndarray,
                       lengths: np.ndarray) -> list[Validity]:
        """:meth:`validity` at every length of ``lengths`` (m)."""
        return [self.validity(config, weights, float(length)) for length in lengths]

    def heldout_successes(self, config: DMPConfig, weights: np.ndarray, length: float,
                          streams: int, draws: int,
                          stream_of: Callable[[int], int] | None = None) -> np.ndarray:
        """Successes ``[streams, draws]`` (bool) of ``weights [2, N]`` at ``length`` on the
        held-out perturbation streams ``STREAMS.heldout(k)``, k < ``streams`` (or the streams
        ``stream_of(k)``, e.g. ``STREAMS.calibration``), draws 0..draws-1 of each (one batch
        per stream)."""
        stream_of = STREAMS.heldout if stream_of is None else stream_of
        w = np.repeat(np.asarray(weights, dtype=float)[None], draws, axis=0)
        return np.stack([self.evaluate(config, w, {"length": length},
                                       seed=stream_of(k)).successes
                         for k in range(streams)])


def _length(task: Mapping[str, Any]) -> float:
    """The string length (m) of a ball-in-cup task ``{"length": l}``."""
    if set(task) != {"length"}:
        raise ValueError(f"a ball-in-cup task is {{'length': l}} (string length in m), "
                         f"got {dict(task)}")
    return task["length"]


def valid_interval(verdicts: list[Validity], at: float) -> tuple[float, float] | None:
    """The contiguous valid interval (m) of a sweep that contains ``at``, or None."""
    lengths = [v.length for v in verdicts]
    i = int(np.argmin(np.abs(np.asarray(lengths) - at)))
    if not verdicts[i].valid:
        return None
    lo = hi = i
    while lo > 0 and verdicts[lo - 1].valid:
        lo -= 1
    while hi < len(verdicts) - 1 and verdicts[hi + 1].valid:
        hi += 1
    return lengths[lo], lengths[hi]
