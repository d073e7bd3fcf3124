"""Held-out trials of predicted policies: what ``gpdmp-worker validate`` and a validation job
(gpdmp.worker.run) both measure. Light at import (numpy and tqdm load when it runs), and free of
the command lines, so the job loop and the CLI share it without importing each other."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from gpdmp.worker.tasks import task_text


def measure(env, config, weights_at: Callable[[dict], Any], tasks: list[dict[str, Any]],
            trials: int, seed: int, quiet: bool = False, limits=None,
            unsafe: list[tuple[dict, str]] | None = None) -> list[dict]:
    """Per task: successes of ``trials`` perturbed rollouts of ``weights_at(task)`` [D, N].

    One batched call per task: the policy repeated ``trials`` times, rollout i with
    perturbation i of stream ``seed``. Returns the service's result items. The safety gate:
    a policy outside ``limits`` (gpdmp.safety.RobotLimits; None: none declared) is never
    executed; its task is left out of the results and appended to ``unsafe`` with the reason
    (it was not tested, so it is no evidence either way).
    """
    import numpy as np  # here, not at the top: --help builds this parser without numpy
    from tqdm import tqdm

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
            continue
        weights = np.repeat(policy[None], trials, axis=0)
        outcome = env.evaluate(config, weights, task, seed=seed, indices=np.arange(trials))
        successes = int(outcome.successes.sum())
        results.append({"task": task, "trials": trials, "successes": successes,
                        "mean_return": float(outcome.returns.mean())})
        bar.set_postfix(task=task_text(task), successes=f"{successes}/{trials}")
    return results
