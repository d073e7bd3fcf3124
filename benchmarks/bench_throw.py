"""Throw simulation benchmark: rollout speed beside ball-in-cup's, and one learned throw.

Run with ``python -m benchmarks throw``; writes ``benchmarks/results/throw_sim.md`` and
``benchmarks/results/throw_sim_trajectories.png``. About a minute on 1 thread.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import mujoco
import numpy as np

from benchmarks._env import write_results
from gpdmp.environments.ball_in_cup.demonstration import (
    imitate_demonstration as cup_demonstration,
)
from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
from gpdmp.environments.throw import plots
from gpdmp.environments.throw.demonstration import imitate_demonstration
from gpdmp.environments.throw.environment import ThrowEnvironment
from gpdmp.environments.throw.sim.scene import CONTROL_SPEC, STATE
from gpdmp.worker.learn import learn

RESULTS = Path(__file__).resolve().parent / "results"
BATCH = 32
REPEATS = 7
NTHREAD = 1  # the machine is shared: one rollout thread
TASK = {"distance": 1.2, "height": 0.15}


def _best(fns: dict, repeats: int = REPEATS) -> dict[str, tuple[float, float]]:
    """Best (wall, CPU) seconds of each callable over ``repeats`` round-robin timings."""
    wall = {name: float("inf") for name in fns}
    cpu = dict(wall)
    for _ in range(repeats):
        for name, fn in fns.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[name] = min(wall[name], time.perf_counter() - w0)
            cpu[name] = min(cpu[name], time.process_time() - c0)
    return {name: (wall[name], cpu[name]) for name in fns}


def main() -> None:
    throw = ThrowEnvironment(nthread=NTHREAD)
    cup = BallInCupEnvironment(nthread=NTHREAD)
    try:
        dmp = imitate_demonstration()
        cup_dmp = cup_demonstration()
        w = np.repeat(dmp.weights[None], BATCH, axis=0)
        cw = np.repeat(cup_dmp.weights[None], BATCH, axis=0)
        ev = throw.evaluator
        # The bare rollout of the same controls (what the evaluator adds: DMP, copies, scoring).
        pos, vel = throw.controls(dmp.config, w)
        n_steps = pos.shape[1]
        state0 = np.zeros((BATCH, mujoco.mj_stateSize(ev.scene, STATE)))
        state0[:, 1:3] = state0[:, 3:5] = pos[:, 0]
        control = np.concatenate([pos, vel, np.ones((BATCH, n_steps, 1))], axis=2)
        control[:, throw.release_step(dmp.config):, 4] = 0
        models = ev.models((1.2, 0.15), np.ones(BATCH), np.ones(BATCH))
        no_air = [_without_air(m) for m in models]
        assert ev._pool is not None
        pool, datas = ev._pool, ev._datas
        fns = {
            "throw: evaluator, unperturbed": lambda: throw.evaluate(dmp.config, w, TASK),
            "throw: evaluator, perturbed (draws, per-rollout mass and drag)":
                lambda: throw.evaluate(dmp.config, w, TASK, seed=1),
            "throw: bare mujoco.rollout, same controls":
                lambda: pool.rollout(models, datas, state0, control, control_spec=CONTROL_SPEC),
            "throw: bare mujoco.rollout, no air (density 0)":
                lambda: pool.rollout(no_air, datas, state0, control, control_spec=CONTROL_SPEC),
            "ball-in-cup: evaluator, perturbed (its default level)":
                lambda: cup.evaluate(cup_dmp.config, cw, {"length": 0.37}, seed=1),
        }
        steps = {name: (cup.n_steps(cup_dmp.config) if name.startswith("ball") else n_steps)
                 for name in fns}
        times = _best(fns)
        cup_name = "ball-in-cup: evaluator, perturbed (its default level)"
        cup_step_cpu = times[cup_name][1] / (BATCH * steps[cup_name])
        rows = []
        for name, (wall, cpu) in times.items():
            per_step_cpu = cpu / (BATCH * steps[name])
            rows.append(f"| {name} | {steps[name] * ev.dt:.2f} | {wall / BATCH * 1e3:.2f} | "
                        f"{cpu / BATCH * 1e3:.2f} | {per_step_cpu * 1e6:.1f} | "
                        f"{per_step_cpu / cup_step_cpu:.2f} |")
        t0 = time.perf_counter()
        learned = learn(throw, dmp, TASK, seed=0)
        wall_learn = time.perf_counter() - t0
        res = throw.evaluate(dmp.config, np.stack([dmp.weights, learned.weights]), TASK,
                             traces=True)
        plots.trajectories(res, (TASK["distance"], TASK["height"]), ev.spec,
                           RESULTS / "throw_sim_trajectories.png",
                           labels=["demonstration's imitation", "learned (seed 0)"],
                           title=f"basket at {TASK}")
    finally:
        throw.close()
        cup.close()
    body = "\n".join([
        f"Batches of {BATCH} rollouts on {NTHREAD} thread (the machine is shared), best of "
        f"{REPEATS} round-robin timings; the throw's rollout is its DMP (0.8 s) and the hold "
        f"(0.6 s), dt = {ev.dt} s. CPU time is this process's, all threads; the last column "
        "compares CPU time per simulated step with ball-in-cup's evaluator measured in the "
        "same run.",
        "",
        "| what | simulated s per rollout | wall ms per rollout | CPU ms per rollout | "
        "CPU us per step | per step vs ball-in-cup |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        f"Learning at {TASK} from the demonstration, seed 0: converged {learned.converged}, "
        f"{learned.rollouts} exploration + {learned.check_rollouts} stop-test rollouts, "
        f"nominal return {learned.reward:.3f}, {wall_learn:.1f} s wall.",
        "",
        "![initial and learned throw](throw_sim_trajectories.png)",
        "",
    ])
    path = write_results("throw_sim.md", "Throw simulation benchmark", body)
    print(f"wrote {path}")


def _without_air(m: mujoco.MjModel) -> mujoco.MjModel:
    out = copy.copy(m)
    out.opt.density = 0.0
    return out


if __name__ == "__main__":
    main()
