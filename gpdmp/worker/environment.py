"""The interface between the worker and its robots: what an environment is, how a plugin
describes one, and how the worker finds the plugins (entry points in ``gpdmp.environments``).

The job loop (``gpdmp.worker.run``), the learner (``gpdmp.worker.learn.learn``) and the service
never touch a simulator directly: they see an :class:`Environment` that rolls out P weight sets
at a task (the skill's task dict, e.g. ``{"length": 0.37}`` or ``{"x": 0.4, "y": 0.1}``) and
reports returns and successes. This module imports no implementation. Every environment, the
built-in MuJoCo ones included (``gpdmp.environments.ball_in_cup``, ``gpdmp.environments.throw``),
is a plugin: an entry point in the group ``gpdmp.environments``, named after its skill, whose
object is an :class:`EnvironmentPlugin` (or a callable returning one)::

    [project.entry-points."gpdmp.environments"]
    pouring = "mylab.pouring:plugin"

or, for one run, ``gpdmp-worker run --environment pouring=mylab.pouring:plugin``.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from gpdmp import streams
from gpdmp.dmp import DMP, DMPConfig
from gpdmp.safety import RobotLimits

ENTRY_POINT_GROUP = "gpdmp.environments"

# A task: the skill's task dict, parameter name -> a number (or a list of numbers for a vector
# parameter), exactly as the job or the command line gave it.
Task = Mapping[str, Any]


class Rollouts(Protocol):
    returns: np.ndarray    # [P] >= 0
    successes: np.ndarray  # [P] bool


@dataclass(frozen=True)
class Streams:
    """The perturbation streams an environment offers: for each use, the stream (the ``seed`` its
    ``evaluate`` takes) that use draws from. Rollout i of a call gets draw ``indices[i]`` of the
    stream; streams of different uses must never share a draw.

    Attributes
    ----------
    exploration : callable
        Learning seed s in [0, MAX_SEED) -> the stream of its exploration rollouts.
    stop_test : callable
        Learning seed s -> the stream of its stopping test (each draw used once).
    heldout : callable
        k = 0, 1, ... -> held-out stream k, which no learner draws from (verdicts:
        ``gpdmp-worker validate``, experiments).
    calibration : callable
        Optional: k = 0, 1, ... -> calibration stream k (tuning a simulator against
        reference figures), disjoint from every verdict draw.

    ``gpdmp.streams`` gives each use its own purpose in a fixed-length key, which makes them
    disjoint whatever the numbers; an environment without perturbations may return any ints.
    """

    exploration: Callable[[int], int]
    stop_test: Callable[[int], int]
    heldout: Callable[[int], int]
    calibration: Callable[[int], int] | None = None


def _keyed(purpose: streams.Purpose) -> Callable[[int], int]:
    return lambda number: streams.stream(purpose, number)


# The streams of an environment that draws with ``gpdmp.streams.draw_rng`` (both built-in
# plugins): each use is its own purpose, so no two uses share a draw whatever the numbers.
KEYED_STREAMS = Streams(exploration=_keyed(streams.Purpose.EXPLORATION),
                        stop_test=_keyed(streams.Purpose.STOP_TEST),
                        heldout=_keyed(streams.Purpose.HELDOUT),
                        calibration=_keyed(streams.Purpose.CALIBRATION))


class Environment(Protocol):
    """What the learner and the job loop need of a robot or simulator.

    The learner rolls out its exploration on stream ``streams.exploration(seed)``, its stopping
    test on ``streams.stop_test(seed)`` and the final check unperturbed (``seed=None``); a real
    robot may ignore the streams (its perturbations are real). ``position_std`` sets PoWER's
    exploration: the largest std of the DMP's position it causes at beta = 1, in the DMP's units
    (``gpdmp.power.exploration_gamma``). Optional: a simulator's ``evaluator.n_unstable``
    (rollouts it could not simulate) and ``level.name`` are reported when present.
    """

    streams: Streams
    position_std: float

    def check_config(self, config: DMPConfig) -> None:
        """Raise ValueError unless primitives of ``config`` can drive this environment."""

    def check_task(self, task: Task) -> None:
        """Raise ValueError for a task this environment cannot model (its physics). Whether a
        task belongs to the skill is the skill definition's ``limits``, which the service
        checks; this is only what the environment itself cannot run."""

    def evaluate(self, config: DMPConfig, weights: np.ndarray, task: Task, *,
                 seed: int | None = None, indices: np.ndarray | None = None) -> Rollouts:
        """Roll out weights ``[P, D, N]`` at ``task``; ``seed`` None = unperturbed, else
        rollout i gets draw ``indices[i]`` (default i) of stream ``seed``."""

    def close(self) -> None:
        """Release the environment (thread pools, a robot connection)."""


def check_sim_config(config: DMPConfig, dims: Sequence[str], dt: float) -> None:
    """ValueError unless ``config`` has the simulator's dims and one DMP step per sim step of
    ``dt`` (s): what every simulated environment's ``check_config`` starts with."""
    if tuple(config.dims) != tuple(dims):
        raise ValueError(f"primitive dims must be {tuple(dims)}, got {tuple(config.dims)}")
    if not np.isclose(config.dt, dt, rtol=0, atol=1e-9):
        raise ValueError(f"primitive dt {config.dt} s must equal the sim timestep "
                         f"{dt} s (one DMP step per sim step)")


def task_label(task: Task) -> str:
    """A file-name stem for a task, e.g. ``x0.4_y0.1`` (a vector parameter: ``p1-2-3``)."""
    def text(value: Any) -> str:
        values = value if isinstance(value, list | tuple) else [value]
        return "-".join(f"{float(v):g}" for v in values)
    return "_".join(f"{name}{text(value)}" for name, value in task.items())


@dataclass(frozen=True)
class EnvironmentPlugin:
    """How the worker runs the jobs of one skill: what a plugin's entry point names.

    Attributes
    ----------
    make : callable
        () -> the :class:`Environment` (once per worker process; reused across jobs).
    demonstration : callable
        () -> the skill's demonstrated policy as a DMP (a job's ``init: "demonstration"``).
    definition : dict or None
        The skill definition the plugin is made for, as ``POST /skills`` takes it (name,
        parameters with their ``limits``, DMP configuration, the robot's limits ``safety``,
        which the worker's safety gate then uses rather than the service's). ``gpdmp-worker
        learn`` and ``validate`` check a task against its limits before anything runs, the
        same limits the service checks; None: only the service checks them.
    label : callable
        task -> the file-name stem of its figures (default :func:`task_label`).
    figures : callable or None
        ``figures(environment, initial, learned, directory, stem) -> [Path]``: the plugin's own
        figures of one learned primitive (``gpdmp.worker.learn.Learned``), beside the learning
        curve that the worker draws for every skill (``--plot``).
    """

    make: Callable[[], Environment]
    demonstration: Callable[[], DMP]
    definition: Mapping[str, Any] | None = None
    label: Callable[[Task], str] = task_label
    figures: Callable[..., Sequence[Path]] | None = None


def robot_limits(definition: Mapping[str, Any] | None) -> RobotLimits | None:
    """The robot's limits a skill definition declares (its ``safety``, as ``POST /skills`` and
    ``GET /skills/{name}`` carry it); None when it declares none (or there is no definition).
    The safety gate of ``gpdmp.worker.learn``, the job loop and ``validate`` uses them."""
    if not definition or definition.get("safety") is None:
        return None
    return RobotLimits.from_dict(definition["safety"], definition["dmp"]["dims"])


def load_object(spec: str) -> Any:
    """``"package.module:attribute"`` -> the attribute (ValueError with the reason if not)."""
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise ValueError(f"expected 'module:attribute', got {spec!r}")
    try:
        return getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot load {spec!r}: {exc}") from None


def parse_specs(items: Sequence[str]) -> dict[str, str]:
    """``--environment SKILL=module:attribute`` options -> skill -> spec (ValueError if not)."""
    specs = {}
    for item in items:
        skill, _, spec = item.partition("=")
        if not skill or not spec:
            raise ValueError(f"--environment expects SKILL=module:attribute, got {item!r}")
        specs[skill] = spec
    return specs


def available(extra: Mapping[str, str] | None = None) -> dict[str, Callable[[], Any]]:
    """Skill name -> loader of its plugin: the installed entry points of ``gpdmp.environments``,
    then ``extra`` (name -> "module:attribute"), which overrides an entry point of that name."""
    found: dict[str, Callable[[], Any]] = {
        point.name: point.load for point in entry_points(group=ENTRY_POINT_GROUP)}
    for name, spec in (extra or {}).items():
        found[name] = functools.partial(load_object, spec)
    return found


class Environments:
    """The environment plugins of one worker process; each environment made on first use and
    reused."""

    def __init__(self, factories: Mapping[str, Callable[[], Any]]) -> None:
        self._factories = dict(factories)
        self._plugins: dict[str, EnvironmentPlugin] = {}
        self._made: dict[str, Environment] = {}

    @property
    def skills(self) -> list[str]:
        return sorted(self._factories)

    def plugin(self, skill: str) -> EnvironmentPlugin:
        """The plugin of ``skill``; KeyError if this worker has none, ValueError if it does not
        load or is not an :class:`EnvironmentPlugin`."""
        if skill not in self._plugins:
            if skill not in self._factories:
                raise KeyError(f"no environment for skill '{skill}' in this worker (installed: "
                               f"{', '.join(self.skills) or 'none'})")
            try:
                plugin = self._factories[skill]()
                # An entry point may name the plugin or a callable returning it.
                if not isinstance(plugin, EnvironmentPlugin) and callable(plugin):
                    plugin = plugin()
            except ValueError:
                raise
            except Exception as exc:  # noqa: BLE001 (a lab's package failing to import)
                raise ValueError(f"the environment plugin of skill '{skill}' does not load: "
                                 f"{type(exc).__name__}: {exc}") from exc
            if not isinstance(plugin, EnvironmentPlugin):
                raise ValueError(f"the environment plugin of skill '{skill}' is a "
                                 f"{type(plugin).__name__}, not an EnvironmentPlugin")
            self._plugins[skill] = plugin
        return self._plugins[skill]

    def get(self, skill: str) -> Environment:
        if skill not in self._made:
            self._made[skill] = self.plugin(skill).make()
        return self._made[skill]

    def close(self) -> None:
        for environment in self._made.values():
            environment.close()
        self._made.clear()


def plugin_for(skill: str, extra: Mapping[str, str] | None = None) -> EnvironmentPlugin:
    """The plugin of ``skill`` among the installed ones and ``extra`` (as :func:`available`);
    ValueError with the reason if there is none or it does not load."""
    try:
        return Environments(available(extra)).plugin(skill)
    except KeyError as exc:
        raise ValueError(exc.args[0]) from None
