"""Simulation benchmark: evaluator speed, learning from the demonstration, validity range.

Run with ``python -m benchmarks sim``; writes ``benchmarks/results/sim.md`` and PNG figures
``benchmarks/results/sim_*.png``. About 3-6 minutes on 2 cores. Verdicts are held out
(``gpdmp.environments.ball_in_cup.experiments.common``): success rates on perturbation streams
no learner saw.
"""

from __future__ import annotations

import copy
import os
import statistics
import time
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np

from benchmarks._env import write_results
from gpdmp.constants import N_VALIDITY
from gpdmp.environments.ball_in_cup import plots as bic_plots
from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration, load_demonstration
from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
from gpdmp.environments.ball_in_cup.experiments.common import VALID_RATE, sweep, valid_range
from gpdmp.environments.ball_in_cup.sim import perturb
from gpdmp.environments.ball_in_cup.sim.levels import DEFAULT_LEVEL
from gpdmp.environments.ball_in_cup.sim.reward import SETTLE_FRACTION
from gpdmp.environments.ball_in_cup.sim.scene import BALL, RIM, STATE
from gpdmp.worker import plots
from gpdmp.worker.learn import MAX_ROLLOUTS, learn

RESULTS = Path(__file__).resolve().parent / "results"
LENGTH = 0.37
TASK = {"length": LENGTH}
SEEDS = range(10)
SWEEP = np.round(np.arange(0.30, 0.4501, 0.01), 2)
STREAMS, DRAWS = 3, 10      # held-out verdicts: streams x draws per length
BATCH = 64
NTHREAD = 2
REPEATS = 9


def _best_rates(fns: dict, n_rollouts: int, repeats: int = REPEATS
                ) -> dict[str, tuple[float, float]]:
    """(wall-clock, CPU-time) rollouts per second of each callable.

    Best of ``repeats`` timings, taken round-robin so that load from other processes hits all
    callables alike. CPU time (all threads of this process) is far less sensitive to that
    load than wall time, so the overhead ratios are computed on it as well.
    """
    wall = {name: float("inf") for name in fns}
    cpu = dict(wall)
    for _ in range(repeats):
        for name, fn in fns.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[name] = min(wall[name], time.perf_counter() - w0)
            cpu[name] = min(cpu[name], time.process_time() - c0)
    return {name: (n_rollouts / wall[name], n_rollouts / cpu[name]) for name in fns}


def _python_loop(mj_model, state0, ctrl) -> np.ndarray:
    """Plain Python mj_step loop: ctrl in, sensordata out, one rollout after another."""
    data = mujoco.MjData(mj_model)
    n_roll, n_steps, _ = ctrl.shape
    sens = np.empty((n_roll, n_steps, mj_model.nsensordata))
    for i in range(n_roll):
        mujoco.mj_resetData(mj_model, data)
        mujoco.mj_setState(mj_model, data, state0[i], STATE)
        for k in range(n_steps):
            data.ctrl[:] = ctrl[i, k]
            mujoco.mj_step(mj_model, data)
            sens[i, k] = data.sensordata
    return sens


def speed(env: BallInCupEnvironment, config, weights: np.ndarray) -> str:
    """Evaluator vs bare mujoco.rollout vs Python loop vs contacts off (nominal rollouts)."""
    ev = env.evaluator
    mj_model = ev.scene(LENGTH)
    pos, vel = env.controls(config, weights)
    n_roll, n_steps, _ = pos.shape
    # The exact inputs the evaluator builds, precomputed for the bare call.
    inputs = ev.inputs(LENGTH, pos, vel)
    state0, ctrl = inputs.state0, inputs.ctrl
    datas = [mujoco.MjData(mj_model) for _ in range(NTHREAD)]
    nocontact = _no_contact_copy(mj_model)
    n_loop = 8
    with mujoco.rollout.Rollout(nthread=NTHREAD) as pool, \
            mujoco.rollout.Rollout(nthread=0) as one_thread:
        rates = _best_rates({
            "bare": lambda: pool.rollout(mj_model, datas, state0, ctrl),
            "evaluator": lambda: env.evaluate(config, weights, TASK),
            "perturbed": lambda: env.evaluate(config, weights, TASK, seed=0),
            "free": lambda: pool.rollout(nocontact, datas, state0, ctrl),
            "bare_1": lambda: one_thread.rollout(mj_model, datas[:1], state0, ctrl),
        }, n_roll)
        loop = _best_rates({"loop": lambda: _python_loop(mj_model, state0[:n_loop], ctrl[:n_loop])},
                           n_loop, repeats=2)["loop"]
        _, sens_bare = pool.rollout(mj_model, datas, state0, ctrl)
    res = env.evaluate(config, weights, TASK, traces=True)
    assert res.ball is not None and res.rim is not None  # traces=True
    identical = bool(np.array_equal(res.ball, sens_bare[:, :, BALL])
                     and np.array_equal(res.rim, sens_bare[:, :, RIM]))
    loop_identical = bool(np.array_equal(_python_loop(mj_model, state0[:n_loop], ctrl[:n_loop]),
                                         sens_bare[:n_loop]))
    bare_wall, bare_cpu = rates["bare"]

    def row(label: str, rate: tuple[float, float]) -> str:
        wall, cpu = rate
        return (f"| {label} | {wall:.0f} | {wall * n_steps:,.0f} | {wall / bare_wall:.2f} | "
                f"{cpu:.0f} | {cpu / bare_cpu:.2f} |")

    md = "\n".join([
        f"Batch of {n_roll} rollouts of {n_steps} steps ({n_steps * ev.dt:.1f} s simulated, "
        f"dt = {ev.dt} s) at l = {LENGTH} m: the learned policy plus PoWER-sized exploration "
        f"noise, so the ball flies, hits the rim and lands (contacts happen). "
        f"{NTHREAD} threads unless noted; best of {REPEATS} round-robin timings. The 2 cores "
        f"are shared with other work (load average {os.getloadavg()[0]:.1f} at the end of "
        f"this section), so wall-clock figures vary by 20-40 % between runs; the CPU-time "
        f"columns (rollouts per CPU-second of this process, all threads) are steadier and "
        f"measure the evaluator's own overhead (DMP integration, reward, checks).",
        "",
        "| what | rollouts/s (wall) | steps/s (wall) | vs bare (wall) | rollouts per CPU-s "
        "| vs bare (CPU) |",
        "|---|---|---|---|---|---|",
        row("evaluator (DMP batch + mujoco.rollout + reward/success/instability checks)",
            rates["evaluator"]),
        row(f"evaluator with {env.level.name} perturbations (noise draws, per-rollout scene "
            "copies)",
            rates["perturbed"]),
        row("bare `mujoco.rollout`, precomputed controls", rates["bare"]),
        row("bare `mujoco.rollout`, 1 thread", rates["bare_1"]),
        row(f"plain Python `mj_step` loop (1 thread, {n_loop} rollouts)", loop),
        row("contacts off (`mjDSBL_CONTACT`), bare rollout (the ball falls through the cup)",
            rates["free"]),
        "",
        f"Evaluator traces are bit-identical to the bare call: {identical}; the Python loop's "
        f"sensor data too: {loop_identical}.",
    ])
    return md


def _no_contact_copy(mj_model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of ``mj_model`` with contacts disabled (the ball passes through the cup)."""
    m = copy.copy(mj_model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return m


def learning(env: BallInCupEnvironment, dmp) -> tuple[str, list]:
    """PoWER from the imitated demonstration at 0.37 m, several seeds."""
    rows, runs = [], []
    for seed in SEEDS:
        t0 = time.perf_counter()
        out = learn(env, dmp, TASK, seed=seed, max_rollouts=MAX_ROLLOUTS)
        wall = time.perf_counter() - t0
        runs.append(out)
        rows.append(f"| {seed} | {out.rollouts if out.converged else f'{MAX_ROLLOUTS}+ (cap)'} | "
                    f"{out.check_rollouts} | {out.total_rollouts} | {out.reward:.3f} | "
                    f"{out.success} | {out.unstable} | {wall:.1f} |")
    md = "\n".join([
        f"Level {env.level.name}. From the imitated demonstration (55 kernels, nominal return "
        f"{env.evaluate(dmp.config, dmp.weights[None], TASK).returns[0]:.3f}) at "
        f"l = {LENGTH} m. PoWER: 11 initial rollouts, 1 per iteration, best-10 importance "
        f"sampling, exploration std 2.5 cm (cup position) at beta = 1; every exploration rollout "
        f"is perturbed. Stopping rule (gpdmp.worker.learn): after an update whose exploration "
        f"rollout "
        f"succeeded, {N_VALIDITY} perturbed rollouts of the mean on fresh draws (each used "
        f"once), ending at the first failure; after a failed test of c rollouts the next waits "
        f"c exploration rollouts. 'exploration' counts PoWER's rollouts (11 initial included), "
        f"'stop test' the stopping rule's (and the final nominal rollout): every one is a "
        f"trial on a robot.",
        "",
        "| seed | exploration | stop test | total | final nominal return | nominal success | "
        "unstable | wall (s) |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"Converged: {sum(r.converged for r in runs)} of {len(runs)}; exploration "
        f"{_median_range([r.rollouts for r in runs])}, stop test "
        f"{_median_range([r.check_rollouts for r in runs])}, total "
        f"{_median_range([r.total_rollouts for r in runs])} (median (range)).",
    ])
    return md, runs


def _median_range(values: list[float]) -> str:
    return f"{statistics.median(values):.0f} ({min(values):.0f}-{max(values):.0f})"


def validity(env: BallInCupEnvironment, runs: list) -> tuple[str, list]:
    """Held-out validity range of each learned 0.37 m policy over 0.30-0.45 m."""
    header = "| seed | " + " | ".join(f"{x * 100:.0f}" for x in SWEEP) + " | valid interval |"
    rows = [header, "|---|" + "---|" * len(SWEEP) + "---|"]
    sweeps, ranges = [], []
    for run in runs:
        v = sweep(env, run.config, run.weights, SWEEP, streams=STREAMS, draws=DRAWS)
        sweeps.append(v)
        interval = valid_range(v, LENGTH)
        ranges.append(interval)
        text = "none" if interval is None else f"{interval[0]:.2f}-{interval[1]:.2f} m"
        rows.append(f"| {run.seed} | " + " | ".join(
            f"**{r:.0%}**" if ok else f"{r:.0%}" for r, ok in zip(v["rates"], v["valid"],
                                                                 strict=True))
            + f" | {text} |")
    got = [r for r in ranges if r]
    summary = ("none valid" if not got else
               f"{_median_range([r[0] * 100 for r in got])} to "
               f"{_median_range([r[1] * 100 for r in got])} cm")
    md = "\n".join([
        f"Level {env.level.name}. Held-out success rate ({STREAMS} streams x {DRAWS} perturbed "
        f"rollouts per length, streams no learner saw; bold = valid, rate >= {VALID_RATE:.0%}) "
        f"at each string length (cm) for the policy each seed learned at {LENGTH} m:",
        "",
        *rows,
        "",
        f"Valid interval around {LENGTH} m, lower to upper end (median (range)): {summary}; "
        f"no valid interval in {len(ranges) - len(got)} of {len(ranges)} seeds.",
    ])
    return md, sweeps


def s0_control(dmp) -> str:
    """Same protocol with no perturbation at all (the notes' S0), for comparison."""
    env0 = BallInCupEnvironment(perturbation=perturb.NONE, nthread=NTHREAD)
    lines = []
    try:
        for seed in range(3):
            out = learn(env0, dmp, TASK, seed=seed, max_rollouts=MAX_ROLLOUTS)
            v = sweep(env0, out.config, out.weights, SWEEP, streams=1, draws=N_VALIDITY)
            ok = [f"{x:.2f}" for x, good in zip(v["lengths"], v["valid"], strict=True) if good]
            lines.append(f"- seed {seed}: {out.rollouts} + {out.check_rollouts} rollouts; "
                         f"succeeds at {', '.join(ok) or 'no length'} m")
    finally:
        env0.close()
    return "\n".join(lines)


def restarts(env: BallInCupEnvironment, start) -> str:
    """PoWER at other lengths started from the learned 0.37 m policy (nearest-neighbour start)."""
    from gpdmp.dmp import DMP

    init = DMP(start.config, start.weights)
    lines = []
    for length in (0.34, 0.40):
        counts = []
        for seed in range(3):
            out = learn(env, init, {"length": length}, seed=seed, max_rollouts=MAX_ROLLOUTS)
            counts.append((str(out.rollouts) if out.converged else f"{MAX_ROLLOUTS}+")
                          + f" + {out.check_rollouts}")
        r0 = env.evaluate(init.config, init.weights[None], {"length": length}).returns[0]
        lines.append(f"- l = {length:.2f} m (initial nominal return {r0:.3f}): exploration + "
                     f"stop-test rollouts {', '.join(counts)} (seeds 0-2, cap {MAX_ROLLOUTS})")
    return "\n".join(lines)


def main() -> None:
    """Run the simulation benchmark and write results/sim.md and the figures."""
    t_start = time.perf_counter()
    env = BallInCupEnvironment(nthread=NTHREAD)
    dmp = imitate_demonstration()
    learn_md, runs = learning(env, dmp)
    best = next((r for r in runs if r.converged), runs[0])
    rng = np.random.default_rng(0)
    explore = best.weights[None] + rng.normal(0, 20.0, (BATCH, *best.weights.shape))
    speed_md = speed(env, best.config, explore)
    valid_md, sweeps = validity(env, runs)
    env_s1 = BallInCupEnvironment(nthread=NTHREAD, level="S1")
    learn_s1_md, runs_s1 = learning(env_s1, dmp)
    valid_s1_md, _ = validity(env_s1, runs_s1)
    env_s1.close()
    s0_md = s0_control(dmp)
    restart_md = restarts(env, best)
    # Figures
    plots.learning_curves([r.curve for r in runs_s1], RESULTS / "sim_learning_curves.png",
                          labels=[f"seed {r.seed}" for r in runs_s1],
                          title=f"PoWER from the demonstration at l = {LENGTH} m (level S1)")
    res = env.evaluate(best.config, np.stack([dmp.weights, best.weights]), TASK, traces=True)
    bic_plots.trajectories(res, RESULTS / "sim_trajectories.png",
                           labels=["imitated demonstration", f"learned (seed {best.seed})"],
                           title=f"l = {LENGTH} m, level {env.level.name}")
    v0 = sweeps[runs.index(best)]
    n_total = STREAMS * DRAWS
    bic_plots.validity_range(v0["lengths"], [round(r * n_total) for r in v0["rates"]], n_total,
                             RESULTS / "sim_validity_range.png", trained_at=LENGTH,
                             title=f"policy learned at {LENGTH} m (seed {best.seed}, level "
                                   f"{env.level.name}), held-out", valid=v0["valid"])
    t_demo, demo = load_demonstration()
    commanded, _ = env.controls(dmp.config, dmp.weights[None])  # the DMP, then the hold
    bic_plots.demonstration(t_demo, demo, np.arange(commanded.shape[1]) * env.evaluator.dt,
                            commanded[0], RESULTS / "sim_demonstration.png")
    physics = _physics_facts(env, dmp, runs)
    env.close()
    body = "\n\n".join([
        "## Speed", speed_md,
        f"## Learning one primitive from the demonstration (default level {DEFAULT_LEVEL})",
        learn_md,
        "## Held-out validity range of the learned 0.37 m policy", valid_md,
        "## The same at level S1 (the level before calibration)", learn_s1_md, valid_s1_md,
        "## Restarting from the 0.37 m policy at other lengths",
        "Learning at a new length from the policy learned at 0.37 m (seed "
        f"{best.seed}), as the non-incremental baseline of the paper does:", restart_md,
        "## Control: no perturbations (S0)",
        "Same learning protocol with every perturbation switched off (the stopping test then "
        "re-runs the same rollout), verdict = the unperturbed success:", s0_md,
        "## Physical sanity of the learned rollouts", physics,
        "## Figures",
        "\n\n".join(f"![{name}](sim_{name}.png)" for name in (
            "demonstration", "learning_curves", "trajectories", "validity_range")),
        f"Total benchmark time: {time.perf_counter() - t_start:.0f} s.",
    ])
    path = write_results("sim.md", "Ball-in-a-cup simulation benchmark", body)
    print(f"wrote {path}")


def _physics_facts(env: BallInCupEnvironment, dmp, runs: list) -> str:
    """Tracking error, string stretch, ball sinking on landing, speeds, actuator force."""
    weights = np.stack([dmp.weights] + [r.weights for r in runs])
    res = env.evaluate(runs[0].config, weights, TASK, traces=True)
    assert res.ball is not None and res.rim is not None  # traces=True
    pos, vel = env.controls(runs[0].config, weights)
    err = np.abs(res.rim[:, :, 1:] - pos).max()
    spec = env.evaluator.spec
    h = res.ball[..., 2] - res.rim[..., 2]
    dy = np.abs(res.ball[..., 1] - res.rim[..., 1])
    resting = -spec.depth + spec.ball_radius
    in_cup = (dy < spec.half_width) & (h < 0) & (h > -spec.depth - 0.005)
    sink = float(np.max(np.where(in_cup, resting - h, 0.0)))
    acc = np.gradient(vel, env.evaluator.dt, axis=1)
    force = spec.cup_mass * np.abs(acc).max()
    n_end = int(round(SETTLE_FRACTION * pos.shape[1]))
    hold_speed = np.abs(np.diff(res.rim[:, -n_end:, 1:], axis=1)).max() / env.evaluator.dt
    return "\n".join([
        f"Over the imitated demonstration and the {len(runs)} learned policies (nominal robot):",
        f"- cup tracking error (rim vs commanded position): max {err * 1e3:.2f} mm",
        f"- peak commanded cup speed {np.abs(vel).max():.2f} m/s, acceleration "
        f"{np.abs(acc).max():.1f} m/s^2 (cup inertial force ~{force:.0f} N; limit "
        f"{spec.force_limit:.0f} N per actuator)",
        f"- string stretch beyond l when it snaps taut: max {res.max_stretch.max() * 1e3:.1f} mm "
        f"(tendon limit time constant {spec.string_timeconst} s = 2 dt, MuJoCo's minimum)",
        f"- ball sinking into the cup floor on landing: max {sink * 1e3:.1f} mm",
        f"- cup speed during the last 10 % (the hold after the DMP): max "
        f"{hold_speed * 1e3:.1f} mm/s",
        f"- unstable rollouts flagged: {int(res.unstable.sum())}",
    ])


if __name__ == "__main__":
    main()
