"""``gpdmp-worker validate``: where in the task space a model version's predictions are valid.

For each task of a grid the service predicts a policy (``/predict`` at the pinned model version
with ``--method``); the skill's environment rolls it out ``--trials`` times on held-out
perturbations (one batched call per task) and the successes are posted to the service
(``POST /model/validity``), which stores them against the version.

The grid: ``--grid NAME=START:STOP:STEP`` (or ``NAME=V1,V2,...``) per task parameter, the
tasks being every combination; a parameter without ``--grid`` takes 16 evenly spaced values
over its nominal range (ball-in-cup: 0.30 to 0.45 m in 1 cm steps). ``--lengths SPEC`` is
ball-in-cup's shorthand for ``--grid length=SPEC``. Tasks are checked against the skill's
limits before anything runs. The safety gate: a predicted policy outside the robot's limits
(the plugin's, else the skill's) is not executed; its task is named on stderr and stored as not
run (``trials`` 0, ``unsafe``: why; not valid), as a campaign's validation job stores it.

Held-out perturbations: the environment's held-out stream 0 (``streams.heldout(0)``;
for ball-in-cup the first held-out stream of ``gpdmp.streams``). Learning never draws from it.
Trials are perturbations 0..trials-1 of that stream, so every version and method is tested on
the same perturbations.

Example::

    gpdmp-worker validate --service http://127.0.0.1:8000 --lengths 0.30:0.45:0.01
    gpdmp-worker validate --skill throw --grid distance=1:2:0.25 --grid height=0.2,0.4
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from typing import Any

from gpdmp.constants import DEFAULT_SKILL, METHODS, N_VALIDITY
from gpdmp.worker.heldout import measure
from gpdmp.worker.jobs_cli import environment_option, service_client, service_options
from gpdmp.worker.tasks import check_task, grid_tasks, parse_grid, parse_values, task_text

MAX_TRIALS = 10_000  # the service's limit per task
GRID_STEPS = 15      # a parameter's default grid: its nominal range in 15 steps (16 values)
EXIT_BAD_INPUT = 2


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The ``validate`` subcommand's arguments."""
    parser = subparsers.add_parser(
        "validate", help="test a model version's predictions over a grid of tasks and post it",
        description=__doc__.split("\n\n")[1])
    service_options(parser)
    parser.add_argument("--skill", default=DEFAULT_SKILL, help="default %(default)s")
    parser.add_argument("--version", type=int, default=None,
                        help="model version to test (default: the current one)")
    parser.add_argument("--method", choices=METHODS, default="model",
                        help="how the service predicts the tested policies (default %(default)s)")
    parser.add_argument("--grid", action="append", default=[], metavar="NAME=VALUES",
                        help="values of one task parameter: START:STOP:STEP inclusive, or a "
                             "comma list (repeatable; default per parameter: its nominal range "
                             "in 16 values)")
    parser.add_argument("--lengths", default=None, metavar="VALUES",
                        help="ball-in-cup's string lengths (m): the same as --grid "
                             "length=VALUES (default 0.30:0.45:0.01, the nominal range)")
    parser.add_argument("--trials", type=int, default=N_VALIDITY,
                        help="perturbed rollouts per task (default %(default)s)")
    parser.add_argument("--seed", type=int, default=None,
                        help="perturbation stream (default: the environment's first held-out "
                             "stream, gpdmp.streams.stream(HELDOUT, 0))")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    environment_option(parser)
    return parser


def _fail(message: str) -> int:
    print(f"gpdmp-worker: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _tasks(definition: Mapping[str, Any], grid: dict[str, list[float]], option: str
           ) -> list[dict[str, Any]]:
    """The grid's tasks, each within the skill's limits; ValueError naming ``option``."""
    try:
        tasks = grid_tasks(definition, grid, GRID_STEPS)
        for task in tasks:
            check_task(definition, task)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from None
    return tasks


def run(args: argparse.Namespace) -> int:
    """Measure and post; 0 when stored, 2 on bad input or a refusal by the service."""
    # Imported here, not at the top: `gpdmp-worker --help` builds this parser without numpy.
    from gpdmp.dmp import parse_weights
    from gpdmp.worker.client import ServiceError
    from gpdmp.worker.environment import parse_specs, plugin_for, robot_limits

    option = "--lengths" if args.lengths is not None else "--grid"
    try:
        grid = parse_grid(args.grid)
        if args.lengths is not None:
            if "length" in grid:
                raise ValueError("give the lengths once: --lengths or --grid length=...")
            grid["length"] = parse_values(args.lengths, "--lengths")
        if not 1 <= args.trials <= MAX_TRIALS:
            raise ValueError(f"--trials must be in [1, {MAX_TRIALS}], got {args.trials}")
        if args.seed is not None and args.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {args.seed}")
        plugin = plugin_for(args.skill, parse_specs(args.environment))
        # The plugin's skill definition checks the tasks before any request; without one the
        # service's is used (below).
        tasks = _tasks(plugin.definition, grid, option) if plugin.definition else None
    except ValueError as exc:
        return _fail(str(exc))
    with service_client(args) as client:
        try:
            # Pinned: an insert while we measure must not mix two versions in one evaluation.
            version = client.model(args.skill, args.version)["version"]
            config = client.dmp_config(args.skill)
            if tasks is None:
                tasks = _tasks(client.skill(args.skill), grid, option)

            def weights_at(task: dict[str, Any]):  # -> [D, N]
                pred = client.predict(args.skill, task, args.method, version=version)
                return parse_weights(config, pred["weights"])

            limits = robot_limits(plugin.definition) or robot_limits(client.skill(args.skill))
            unsafe: list[tuple[dict, str]] = []
            env = plugin.make()
            try:
                env.check_config(config)
                for task in tasks:
                    env.check_task(task)
                seed = env.streams.heldout(0) if args.seed is None else args.seed
                results = measure(env, config, weights_at, tasks, args.trials, seed,
                                  args.quiet, limits=limits, unsafe=unsafe)
            finally:
                env.close()
            for task, why in unsafe:
                print(f"{task_text(task)}: not run: {why}", file=sys.stderr)
            stored = client.post_validity({
                "skill": args.skill, "version": version, "method": args.method,
                "seed": seed, "results": results})
        except (ServiceError, ValueError) as exc:
            return _fail(str(exc))
    for item in stored["results"]:
        if item.get("unsafe"):
            print(f"{task_text(item['task'])}: not run (unsafe), not valid")
            continue
        mark = "valid" if item["valid"] else ""
        print(f"{task_text(item['task'])}: {item['successes']:>3}/{item['trials']} {mark}")
    print(f"stored validity evaluation {stored['id']} of model v{version} "
          f"(method {args.method}, seed {seed})")
    return 0
