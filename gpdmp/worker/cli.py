"""Command line of the gpdmp worker: ``learn`` one primitive here, ``validate`` a model version,
``run``, ``submit``, ``status`` and ``cancel`` learning jobs of a service
(``gpdmp.worker.jobs_cli``), or run an ``experiment`` a plugin ships.

Exit codes of ``learn``: 0 learned (success and valid), 2 bad input (nothing simulated), 3
rollout cap reached before success and validity (the primitive is written anyway, marked not
converged). The job commands' codes are in ``gpdmp.worker.jobs_cli``.

Example::

    gpdmp-worker learn --length 0.37 --init demonstration --seed 0 --out out/l037.json \\
        --plot out/plots
    gpdmp-worker learn --skill reach --task x=0.4 --task y=0.1 --init demonstration
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gpdmp.constants import DEFAULT_SKILL, MAX_ROLLOUTS
from gpdmp.worker.tasks import check_task, parse_task, task_text

# Each command imports what it needs inside its function: `gpdmp-worker --help` and a bad
# argument stay instant (no numpy, MuJoCo, matplotlib or httpx loaded).
if TYPE_CHECKING:
    from gpdmp.dmp import DMP
    from gpdmp.worker.environment import Environment, EnvironmentPlugin

MAX_ROLLOUTS_LIMIT = 100_000
EXIT_BAD_INPUT = 2
EXIT_NOT_CONVERGED = 3  # the primitive is still written, but it is not a success
# Experiments are found like environments: entry points, here named after the experiment, whose
# object is ``main(argv) -> exit code`` (ball-in-cup's ``paper``: pyproject.toml).
EXPERIMENT_GROUP = "gpdmp.experiments"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gpdmp-worker", description="The gpdmp worker: learn primitives here, or run, "
        "submit, follow and cancel the learning jobs of a service.")
    sub = parser.add_subparsers(dest="command", required=True)
    learn = sub.add_parser(
        "learn", help="learn one primitive at one task with PoWER in the skill's environment",
        description="Run PoWER in the skill's environment (ball-in-cup: the MuJoCo simulation) "
                    "from initial weights until the policy succeeds and passes the validity "
                    "test (10 consecutive perturbed successes), then write the learned "
                    "primitive as JSON.")
    learn.add_argument("--skill", default=DEFAULT_SKILL, help="default %(default)s")
    learn.add_argument("--length", type=float, help="string length l (m) of ball-in-cup")
    learn.add_argument("--task", action="append", default=[], metavar="NAME=VALUE",
                       help="a task parameter (repeatable; VALUE a number, or a,b,c for a "
                            "vector parameter)")
    learn.add_argument("--init", required=True, metavar="demonstration|FILE",
                       help="'demonstration' (the skill's, e.g. ball-in-cup's imitation of "
                            "assets/demonstration.csv) or a primitive JSON as --out writes it")
    learn.add_argument("--seed", type=int, default=0,
                       help="seed of exploration and perturbations (default %(default)s)")
    learn.add_argument("--max-rollouts", type=int, default=MAX_ROLLOUTS,
                       help="cap on PoWER exploration rollouts (default %(default)s)")
    learn.add_argument("--out", type=Path, default=None,
                       help="write the learned primitive JSON here (default: stdout)")
    learn.add_argument("--plot", type=Path, default=None, metavar="DIR",
                       help="write learning-curve and trajectory PNGs into DIR")
    learn.add_argument("--quiet", action="store_true", help="no progress bar")
    from gpdmp.worker import (  # light: heavy imports happen in their run()
        campaign_cli,
        jobs_cli,
        validate,
    )

    jobs_cli.environment_option(learn)
    jobs_cli.add_parsers(sub)
    validate.add_parser(sub)
    campaign_cli.add_parser(sub)
    experiment = sub.add_parser(
        "experiment", help="run an experiment an installed plugin ships (ball-in-cup: paper)",
        description="Run the experiment NAME (entry point group gpdmp.experiments) with ARGS; "
                    "`gpdmp-worker experiment NAME --help` shows its options.")
    experiment.add_argument("name", metavar="NAME", help="e.g. paper (the paper's Section IV)")
    experiment.add_argument("args", nargs=argparse.REMAINDER, metavar="ARGS",
                            help="the experiment's own options (passed on as they are)")
    from gpdmp.logfmt import LEVELS
    from gpdmp.version import add_version

    add_version(parser)
    for command in sub.choices.values():  # an option of every command: `run --log-level debug`
        command.add_argument("--log-level", choices=LEVELS, default="info",
                             help="lines at this level and above, on stderr (default info; "
                                  "debug: run's progress at every heartbeat)")
        add_version(command)  # but validate's --version is the model version it tests
    return parser


def _fail(message: str) -> int:
    print(f"gpdmp-worker: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _validated(args: argparse.Namespace, plugin: EnvironmentPlugin, env: Environment
               ) -> tuple[dict[str, Any], DMP]:
    """(task, initial DMP) from ``args``; ValueError with the message for any bad input.

    Everything is checked before any simulation starts, the output places included: an
    unwritable --out or --plot would otherwise fail only after the whole learning run.
    """
    from gpdmp.worker.learn import check_seed, load_primitive

    task = parse_task(args.task, args.length)
    if plugin.definition is not None:  # the skill's limits, as the service checks them
        check_task(plugin.definition, task)
    env.check_task(task)
    try:
        check_seed(args.seed)
    except ValueError as exc:
        raise ValueError(f"--seed: {exc}") from None
    if not 1 <= args.max_rollouts <= MAX_ROLLOUTS_LIMIT:
        raise ValueError(f"--max-rollouts must be in [1, {MAX_ROLLOUTS_LIMIT}], "
                         f"got {args.max_rollouts}")
    if args.out is not None:
        if args.out.is_dir():
            raise ValueError(f"--out {args.out} is a directory, not a file")
        if not args.out.parent.is_dir():
            raise ValueError(f"directory of --out {args.out} does not exist")
        if not os.access(args.out.parent, os.W_OK):
            raise ValueError(f"directory of --out {args.out} is not writable")
    if args.plot is not None:
        try:
            args.plot.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"cannot create --plot directory {args.plot}: "
                             f"{exc.strerror or exc}") from None
    dmp = plugin.demonstration() if args.init == "demonstration" else load_primitive(args.init)
    try:
        env.check_config(dmp.config)
    except ValueError as exc:
        raise ValueError(f"init primitive does not fit the environment: {exc}") from None
    return task, dmp


def _learn(args: argparse.Namespace) -> int:
    from gpdmp.worker.environment import parse_specs, plugin_for, robot_limits

    try:
        plugin = plugin_for(args.skill, parse_specs(args.environment))
    except ValueError as exc:
        return _fail(str(exc))
    env = plugin.make()  # ball-in-cup: a thread pool, nothing simulated; validation needs it
    try:
        try:
            task, dmp = _validated(args, plugin, env)
            learned = learn_with_progress(env, dmp, task, seed=args.seed,
                                          max_rollouts=args.max_rollouts, quiet=args.quiet,
                                          limits=robot_limits(plugin.definition))
        except (ValueError, OSError) as exc:  # a start outside the limits too (UnsafePolicy)
            return _fail(str(exc))
        if args.plot is not None:
            from gpdmp.worker import plots  # matplotlib: only when figures are asked for

            plots.primitive_figures(plugin, env, dmp, learned, args.plot)
    finally:
        env.close()
    text = json.dumps(learned.to_dict(args.skill), indent=1)
    if args.out is None:
        print(text)
    else:
        args.out.write_text(text + "\n")
    status = "converged" if learned.converged else "NOT converged (rollout cap reached)"
    print(f"{status}: {task_text(task)}, {learned.rollouts} rollouts "
          f"(+{learned.check_rollouts} for the stopping test), reward {learned.reward:.3f}, "
          f"success {learned.success}, valid {learned.valid}"
          + (f", {learned.unstable} unstable rollouts" if learned.unstable else "")
          + (f", {learned.skipped} samples outside the robot's limits skipped"
             if learned.skipped else ""),
          file=sys.stderr)
    return 0 if learned.converged else EXIT_NOT_CONVERGED


def learn_with_progress(env, dmp, task, *, seed: int, max_rollouts: int, quiet: bool = False,
                        limits=None):
    """`gpdmp.worker.learn.learn` with a progress bar on stderr (rollouts, current and best
    return), behind the safety gate of ``limits`` (gpdmp.safety.RobotLimits or None)."""
    from tqdm import tqdm

    from gpdmp.worker.learn import learn

    bar = tqdm(total=max_rollouts, unit="rollout", disable=quiet, file=sys.stderr,
               desc=f"PoWER {task_text(task)}")

    def progress(record: dict) -> None:
        bar.n = record["rollouts"]
        bar.set_postfix(current=f"{record['return']:.3f}", best=f"{record['best']:.3f}",
                        refresh=False)
        bar.refresh()

    try:
        return learn(env, dmp, task, seed=seed, max_rollouts=max_rollouts, progress=progress,
                     limits=limits)
    finally:
        bar.close()


def _experiment(args: argparse.Namespace) -> int:
    """Load the experiment's entry point and hand it the rest of the command line."""
    found = {point.name: point for point in entry_points(group=EXPERIMENT_GROUP)}
    if args.name not in found:
        return _fail(f"no experiment '{args.name}' is installed (entry point group "
                     f"{EXPERIMENT_GROUP}: {', '.join(sorted(found)) or 'none'})")
    return int(found[args.name].load()(args.args))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``gpdmp-worker`` and ``python -m gpdmp.worker``; returns the exit code."""
    args = _parser().parse_args(argv)
    from gpdmp import logfmt

    # One line per event (claims, completions, failures, retries) on stderr, in the project's
    # key=value format (gpdmp.logfmt), so that stdout stays the commands' output.
    logfmt.configure(args.log_level, sys.stderr)
    logging.getLogger("httpx").setLevel(logging.WARNING)  # not a line per request
    try:
        if args.command == "learn":
            return _learn(args)
        if args.command == "experiment":
            return _experiment(args)
        if args.command == "validate":
            from gpdmp.worker import validate

            return validate.run(args)
        from gpdmp.worker import campaign_cli, jobs_cli

        return jobs_cli.run(args, campaign_cli.run if args.command == "campaign" else None)
    except KeyboardInterrupt:  # Ctrl-C: one line, no traceback (`run` hands its job back itself)
        print(f"\ngpdmp-worker {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
