"""Held-out trials of predicted policies: what ``gpdmp-worker validate`` and a validation job
(gpdmp.worker.run) both measure. Light at import (numpy and tqdm load when it runs), and free of
the command lines, so the job loop and the CLI share it without importing each other."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

from gpdmp.worker.tasks import task_text


def measure(env, config, weights_at: Callable[[dict], Any], tasks: list[dict[str, Any]],
            trials: int, seed: int, quiet: bool = False, limits=None,
            unsafe: list[tuple[dict, str]] | None = None,
            curtail: Sequence[float] | None = None) -> list[dict]:
    """Per task: successes of ``trials`` perturbed rollouts of ``weights_at(task)`` [D, N].

    One batched call per task (a few with ``curtail``): the policy repeated, rollout i with
    perturbation i of stream ``seed``. Returns the service's result items, one per task in
    order. The safety gate: a policy outside ``limits`` (gpdmp.safety.RobotLimits; None: none
    declared) is never executed; its result is ``{"task", "trials": 0, "successes": 0,
    "unsafe": reason}`` (not valid: the robot may not run it; no rollout), and it is also
    appended to ``unsafe`` with the reason.

    ``curtail`` (thresholds; None: off): each task's trials stop once its valid / not valid
    decision at every threshold is fixed (gpdmp.campaign.curtail_at). They run in batches of
    `gpdmp.campaign.fewest_to_decide` draws (in draw order), so the environment, a simulator
    or a robot, executes exactly the trials the result counts; the rate is then not an
    unbiased estimate, the decision at those thresholds is the full one.
    """
    import numpy as np  # here, not at the top: --help builds this parser without numpy
    from tqdm import tqdm

    from gpdmp.campaign import fewest_to_decide
    from gpdmp.worker.learn import UnsafePolicy, check_policy

    results = []
    bar = tqdm(tasks, unit="task", disable=quiet, file=sys.stderr, desc="validity")
    for task in bar:
        policy = np.asarray(weights_at(task), dtype=float)
        try:
            check_policy(config, policy, limits, "the predicted policy")
        except UnsafePolicy as exc:
            if unsafe is not None:
                unsafe.append((task, str(exc)))
            results.append({"task": task, "trials": 0, "successes": 0, "mean_return": None,
                            "unsafe": str(exc)[:500]})
            bar.set_postfix(task=task_text(task), successes="unsafe")
            continue
        outcomes: list[bool] = []
        returns: list[float] = []
        while len(outcomes) < trials:
            batch = (trials - len(outcomes) if curtail is None else
                     fewest_to_decide(sum(outcomes), len(outcomes), trials, curtail))
            if batch == 0:
                break
            drawn = np.arange(len(outcomes), len(outcomes) + batch)
            outcome = env.evaluate(config, np.repeat(policy[None], batch, axis=0), task,
                                   seed=seed, indices=drawn)
            outcomes += [bool(x) for x in outcome.successes]
            returns += [float(x) for x in outcome.returns]
        successes = sum(outcomes)
        results.append({"task": task, "trials": len(outcomes), "successes": successes,
                        "mean_return": float(np.mean(returns)) if returns else None})
        bar.set_postfix(task=task_text(task), successes=f"{successes}/{len(outcomes)}")
    return results
