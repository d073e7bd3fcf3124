"""The worker's safety gate in real MuJoCo: nothing outside the robot's limits is ever handed to
the environment (a guard around it fails the test if it is), a start outside them is refused
before any rollout, exploration samples outside them are skipped and counted."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpdmp import assets
from gpdmp.constants import N_VALIDITY
from gpdmp.dmp import DMP
from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
from gpdmp.model import PolynomialModel
from gpdmp.safety import RobotLimits, peaks
from gpdmp.worker.learn import UnsafePolicy, learn

SKILL = json.loads(assets.path("skills", "ball-in-cup.json").read_text())
LIMITS = RobotLimits.from_dict(SKILL["safety"], SKILL["dmp"]["dims"])


class Guard:
    """An environment that fails the test if it is ever asked to execute a trajectory outside
    ``limits``; counts what it executed."""

    def __init__(self, env, limits: RobotLimits) -> None:
        self.env, self.limits, self.executed = env, limits, 0
        self.streams, self.position_std = env.streams, env.position_std

    def check_config(self, config):
        self.env.check_config(config)

    def check_task(self, task):
        self.env.check_task(task)

    def evaluate(self, config, weights, task, **kwargs):
        found = peaks(config, weights)
        bad = np.flatnonzero(~found.within(self.limits))
        if bad.size:
            pytest.fail(f"asked to execute an unsafe trajectory: "
                        f"{found.violations(self.limits, int(bad[0]))}")
        self.executed += len(weights)
        return self.env.evaluate(config, weights, task, **kwargs)

    def close(self):
        pass


def test_an_extrapolated_start_outside_the_limits_is_refused_before_any_rollout(env):
    """The deliberately unsafe model: fitted on four primitives that are safe, extrapolated to
    0.45 m (tests/core/test_safety.py::test_fig7_extrapolation_at_045)."""
    demo = imitate_demonstration()
    lengths = np.array([0.30, 0.33, 0.37, 0.40])
    weights = np.stack([demo.weights * (1.0 + 10.0 * (length - 0.37)) for length in lengths])
    start = PolynomialModel((1, 1)).fit(lengths[:, None], weights).predict([[0.45]])[0]
    guard = Guard(env, LIMITS)
    with pytest.raises(UnsafePolicy, match="starting policy is outside the robot's limits: "
                       "peak velocity of y 2.384 m/s above its limit 2; "):
        learn(guard, DMP(demo.config, start), {"length": 0.45}, limits=LIMITS)
    assert guard.executed == 0


def test_exploration_outside_the_limits_is_skipped_never_executed_and_counted(env):
    """Limits just above the demonstration's own peak speed: PoWER's exploration around it
    leaves them often; those samples are drawn again, never executed, and counted apart from
    the rollouts."""
    demo = imitate_demonstration()
    own = peaks(demo.config, demo.weights)
    tight = LIMITS.to_dict()
    tight["velocity"] = dict(zip(LIMITS.dims, (own.velocity[0] * 1.03).tolist(), strict=True))
    limits = RobotLimits.from_dict(tight, LIMITS.dims)
    guard = Guard(env, limits)
    seen: list[dict] = []
    learned = learn(guard, demo, {"length": 0.37}, seed=0, max_rollouts=25, limits=limits,
                    progress=seen.append)
    assert learned.skipped > 0 and learned.to_dict("ball-in-cup")["skipped_samples"] > 0
    assert learned.rollouts == len(learned.curve) <= 25
    # The guard saw exactly the rollouts (the stopping tests' whole batches are simulated, a
    # robot would stop at the first failure) and the final one: no skipped sample.
    assert guard.executed == learned.rollouts + N_VALIDITY * learned.stop_tests + 1
    assert seen[-1]["skipped"] == learned.skipped
    assert peaks(demo.config, learned.weights).within(limits)[0]
    # Ungated (no limits), the same seed executes samples outside these limits.
    free = learn(env, demo, {"length": 0.37}, seed=0, max_rollouts=11)
    assert free.skipped == 0


def test_validation_never_executes_a_predicted_policy_outside_the_limits(env):
    """`gpdmp-worker validate`'s measure (and a validation job's): the unsafe extrapolation is
    named and not run (a result with trials 0 and the reason: not valid), the safe tasks are
    tested; curtailed, a task's trials stop where its decision is fixed."""
    from gpdmp.worker.validate import measure

    demo = imitate_demonstration()
    lengths = np.array([0.30, 0.33, 0.37, 0.40])
    weights = np.stack([demo.weights * (1.0 + 10.0 * (length - 0.37)) for length in lengths])
    model = PolynomialModel((1, 1)).fit(lengths[:, None], weights)
    guard = Guard(env, LIMITS)
    unsafe: list = []
    results = measure(guard, demo.config, lambda task: model.predict([[task["length"]]])[0],
                      [{"length": 0.37}, {"length": 0.45}], trials=2, seed=0, quiet=True,
                      limits=LIMITS, unsafe=unsafe)
    assert [r["task"] for r in results] == [{"length": 0.37}, {"length": 0.45}]
    assert guard.executed == 2 and results[0]["trials"] == 2 and "unsafe" not in results[0]
    assert [task for task, _ in unsafe] == [{"length": 0.45}]
    assert "predicted policy is outside the robot's limits" in unsafe[0][1]
    assert results[1] == {"task": {"length": 0.45}, "trials": 0, "successes": 0,
                          "mean_return": None, "unsafe": unsafe[0][1]}
    # Curtailed at 0.9 of 10 draws: the trials kept are the prefix up to the decision.
    from gpdmp.campaign import curtail_at

    full = measure(env, demo.config, lambda task: demo.weights, [{"length": 0.37}], trials=10,
                   seed=0, quiet=True)
    curt = measure(env, demo.config, lambda task: demo.weights, [{"length": 0.37}], trials=10,
                   seed=0, quiet=True, curtail=[0.9])
    outcomes = env.evaluate(demo.config, np.repeat(demo.weights[None], 10, axis=0),
                            {"length": 0.37}, seed=0, indices=np.arange(10)).successes
    ran = curtail_at([bool(x) for x in outcomes], [0.9])
    assert curt[0]["trials"] == ran and curt[0]["successes"] == int(outcomes[:ran].sum())
    assert (curt[0]["successes"] / ran >= 0.9) == (full[0]["successes"] / 10 >= 0.9)
