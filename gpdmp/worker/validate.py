"""``gpdmp-worker validate``: where along the task axis a model version's predictions are valid.

For each string length tried the service predicts a policy (``/predict`` at the pinned model
version with ``--method``); the simulation rolls it out ``--trials`` times on held-out
perturbations (one batched evaluator call per length) and the successes are posted to the
service (``POST /model/validity``), which stores them against the version.

Held-out perturbations: stream ``HELD_OUT_SEED`` (2**42, the first of the held-out verdict
streams ``gpdmp.environments.ball_in_cup.environment.HELDOUT_STREAM_BASE + k``). Learning never
draws from them: exploration of seed s uses stream s in [0, 2**32), the learner's stopping test
stream ``gpdmp.environments.ball_in_cup.environment.STOP_STREAM_BASE + s`` (2**41 + s). Trials
are perturbations 0..trials-1 of that stream, so every version and method is tested on the same
perturbations.

Example::

    gpdmp-worker validate --service http://127.0.0.1:8000 --lengths 0.30:0.45:0.01
"""

from __future__ import annotations

import argparse
import math
import os
import sys

from gpdmp.constants import DEFAULT_SKILL, METHODS

# = gpdmp.environments.ball_in_cup.environment.HELDOUT_STREAM_BASE (not imported: MuJoCo is heavy)
HELD_OUT_SEED = 2**42
DEFAULT_TRIALS = 10  # the paper's validity test: 10 consecutive perturbed successes
MAX_TRIALS = 10_000  # the service's limit per task
MAX_LENGTHS = 1_000  # the service's limit per evaluation
EXIT_BAD_INPUT = 2


def parse_lengths(text: str) -> list[float]:
    """``START:STOP:STEP`` (inclusive, m) or a comma list -> lengths (m), ValueError if bad."""
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if not all(map(math.isfinite, (start, stop, step))) or step <= 0 or stop < start:
                raise ValueError
            count = math.floor((stop - start) / step + 1e-9) + 1
            if count > MAX_LENGTHS:
                raise ValueError
            # Rounded to the micrometre: 0.30 + 3 * 0.01 is not 0.33 in floating point.
            values = [round(start + i * step, 6) for i in range(count)]
        else:
            values = [float(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"--lengths must be START:STOP:STEP (STEP > 0, STOP >= START, at most "
                         f"{MAX_LENGTHS} lengths) or a comma list, got {text!r}") from None
    if len(set(values)) != len(values) or not all(map(math.isfinite, values)):
        raise ValueError(f"--lengths must be distinct finite numbers, got {text!r}")
    return values


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The ``validate`` subcommand's arguments."""
    parser = subparsers.add_parser(
        "validate", help="test a model version's predictions along the task axis and post it",
        description=__doc__.split("\n\n")[1])
    parser.add_argument("--service", default=os.environ.get("GPDMP_SERVICE_URL",
                                                            "http://127.0.0.1:8000"),
                        help="service URL (default: $GPDMP_SERVICE_URL or %(default)s)")
    parser.add_argument("--token", default=os.environ.get("GPDMP_API_TOKEN"),
                        help="API token (default: $GPDMP_API_TOKEN)")
    parser.add_argument("--skill", default=DEFAULT_SKILL, help="default %(default)s")
    parser.add_argument("--version", type=int, default=None,
                        help="model version to test (default: the current one)")
    parser.add_argument("--method", choices=METHODS, default="model",
                        help="how the service predicts the tested policies (default %(default)s)")
    parser.add_argument("--lengths", default="0.30:0.45:0.01",
                        help="string lengths (m): START:STOP:STEP inclusive, or a comma list "
                             "(default %(default)s)")
    parser.add_argument("--trials", type=int, default=DEFAULT_TRIALS,
                        help="perturbed rollouts per length (default %(default)s)")
    parser.add_argument("--seed", type=int, default=HELD_OUT_SEED,
                        help="perturbation stream, held out from learning (default 2**42)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def measure(env, config, weights_at, lengths: list[float], trials: int, seed: int,
            quiet: bool = False) -> list[dict]:
    """Per length: successes of ``trials`` perturbed rollouts of ``weights_at(length)`` [2, N].

    One batched evaluator call per length: the policy repeated ``trials`` times, rollout i with
    perturbation i of stream ``seed``. Returns the service's result items.
    """
    import numpy as np
    from tqdm import tqdm

    results = []
    bar = tqdm(lengths, unit="length", disable=quiet, file=sys.stderr, desc="validity")
    for length in bar:
        weights = np.repeat(np.asarray(weights_at(length), dtype=float)[None], trials, axis=0)
        outcome = env.evaluate(config, weights, length, seed=seed, indices=np.arange(trials))
        successes = int(outcome.successes.sum())
        results.append({"task": {"length": length}, "trials": trials, "successes": successes,
                        "mean_return": float(outcome.returns.mean())})
        bar.set_postfix(length=f"{length:.3f}", successes=f"{successes}/{trials}")
    return results


def _fail(message: str) -> int:
    print(f"gpdmp-worker: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def run(args: argparse.Namespace) -> int:
    """Measure and post; 0 when stored, 2 on bad input or a refusal by the service."""
    try:
        lengths = parse_lengths(args.lengths)
    except ValueError as exc:
        return _fail(str(exc))
    if not 1 <= args.trials <= MAX_TRIALS:
        return _fail(f"--trials must be in [1, {MAX_TRIALS}], got {args.trials}")
    if args.seed < 0:
        return _fail(f"--seed must be >= 0, got {args.seed}")
    from gpdmp.dmp import parse_weights
    from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
    from gpdmp.environments.ball_in_cup.sim.scene import check_length
    from gpdmp.worker.client import ServiceClient, ServiceError

    try:
        for length in lengths:
            check_length(length)
    except ValueError as exc:
        return _fail(f"--lengths: {exc}")
    with ServiceClient(args.service, token=args.token) as client:
        try:
            # Pinned: an insert while we measure must not mix two versions in one evaluation.
            version = client.model(args.skill, args.version)["version"]
            config = client.dmp_config(args.skill)

            def weights_at(length: float):  # -> [D, N]
                pred = client.predict(args.skill, {"length": length}, args.method,
                                      version=version)
                return parse_weights(config, pred["weights"])

            env = BallInCupEnvironment()
            try:
                env.check_config(config)
                results = measure(env, config, weights_at, lengths, args.trials, args.seed,
                                  args.quiet)
            finally:
                env.close()
            stored = client.post_validity({
                "skill": args.skill, "version": version, "method": args.method,
                "seed": args.seed, "results": results})
        except (ServiceError, ValueError) as exc:
            return _fail(str(exc))
    for item in stored["results"]:
        mark = "valid" if item["valid"] else ""
        print(f"l = {item['task']['length']:.3f} m: {item['successes']:>3}/{item['trials']} "
              f"{mark}")
    print(f"stored validity evaluation {stored['id']} of model v{version} "
          f"(method {args.method}, seed {args.seed})")
    return 0
