"""Simulation benchmark: evaluator speed, learning from the demonstration, validity range.

Run with ``python -m benchmarks sim``; writes ``benchmarks/results/sim.md`` and PNG figures
``benchmarks/results/sim_*.png``. About 2-4 minutes on 2 cores.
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
from worker import plots
from worker.learn import MAX_ROLLOUTS, imitate_demonstration, learn, load_demonstration
from worker.sim import perturb
from worker.sim.model import BALL, RIM, STATE
from worker.sim.reward import SETTLE_FRACTION
from worker.task import N_VALIDITY, BallInCupTask, valid_interval

RESULTS = Path(__file__).resolve().parent / "results"
LENGTH = 0.37
SEEDS = range(10)
SWEEP = np.round(np.arange(0.30, 0.4501, 0.01), 2)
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


def _python_loop(model, state0, ctrl) -> np.ndarray:
    """Plain Python mj_step loop: ctrl in, sensordata out, one rollout after another."""
    data = mujoco.MjData(model)
    n_roll, n_steps, _ = ctrl.shape
    sens = np.empty((n_roll, n_steps, model.nsensordata))
    for i in range(n_roll):
        mujoco.mj_resetData(model, data)
        mujoco.mj_setState(model, data, state0[i], STATE)
        for k in range(n_steps):
            data.ctrl[:] = ctrl[i, k]
            mujoco.mj_step(model, data)
            sens[i, k] = data.sensordata
    return sens


def speed(task: BallInCupTask, config, weights: np.ndarray) -> str:
    """Evaluator vs bare mujoco.rollout vs Python loop vs contacts off (nominal rollouts)."""
    ev = task.evaluator
    model = ev.model(LENGTH)
    pos, vel = task.controls(config, weights)
    n_roll, n_steps, _ = pos.shape
    # The exact inputs the evaluator builds, precomputed for the bare call.
    inputs = ev.inputs(LENGTH, pos, vel)
    state0, ctrl = inputs.state0, inputs.ctrl
    datas = [mujoco.MjData(model) for _ in range(NTHREAD)]
    nocontact = _no_contact_copy(model)
    n_loop = 8
    with mujoco.rollout.Rollout(nthread=NTHREAD) as pool, \
            mujoco.rollout.Rollout(nthread=0) as one_thread:
        rates = _best_rates({
            "bare": lambda: pool.rollout(model, datas, state0, ctrl),
            "evaluator": lambda: task.evaluate(config, weights, LENGTH),
            "perturbed": lambda: task.evaluate(config, weights, LENGTH, seed=0),
            "free": lambda: pool.rollout(nocontact, datas, state0, ctrl),
            "bare_1": lambda: one_thread.rollout(model, datas[:1], state0, ctrl),
        }, n_roll)
        loop = _best_rates({"loop": lambda: _python_loop(model, state0[:n_loop], ctrl[:n_loop])},
                           n_loop, repeats=2)["loop"]
        _, sens_bare = pool.rollout(model, datas, state0, ctrl)
    res = task.evaluate(config, weights, LENGTH, traces=True)
    identical = bool(np.array_equal(res.ball, sens_bare[:, :, BALL])
                     and np.array_equal(res.rim, sens_bare[:, :, RIM]))
    loop_identical = bool(np.array_equal(_python_loop(model, state0[:n_loop], ctrl[:n_loop]),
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
        row("evaluator with S1 perturbations (noise draws, per-rollout model copies)",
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


def _no_contact_copy(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of ``model`` with contacts disabled (the ball passes through the cup)."""
    m = copy.copy(model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return m


def learning(task: BallInCupTask, dmp) -> tuple[str, list]:
    """PoWER from the imitated demonstration at 0.37 m, several seeds."""
    rows, runs = [], []
    for seed in SEEDS:
        t0 = time.perf_counter()
        out = learn(task, dmp, LENGTH, seed=seed, max_rollouts=MAX_ROLLOUTS)
        wall = time.perf_counter() - t0
        runs.append(out)
        rows.append(f"| {seed} | {out.rollouts if out.converged else f'{MAX_ROLLOUTS}+ (cap)'} | "
                    f"{out.check_rollouts} | {out.reward:.3f} | {out.success} | {out.valid} | "
                    f"{out.unstable} | {wall:.1f} |")
    counts = [r.rollouts for r in runs if r.converged]
    n_conv = len(counts)
    med = statistics.median([r.rollouts if r.converged else 10**9 for r in runs])
    med_text = f"{med:.0f}" if med < 10**9 else f"> {MAX_ROLLOUTS}"
    md = "\n".join([
        f"From the imitated demonstration (55 kernels, return "
        f"{task.evaluate(dmp.config, dmp.weights[None], LENGTH).returns[0]:.3f}, no success) at "
        f"l = {LENGTH} m. PoWER: 11 initial rollouts, 1 per iteration, best-10 importance "
        f"sampling, exploration std 2.5 cm (cup position) at beta = 1; every exploration rollout "
        f"is perturbed (S1). Stop = the mean policy succeeds unperturbed AND is valid "
        f"({N_VALIDITY} consecutive perturbed successes). 'rollouts' counts exploration "
        f"rollouts (11 initial included); the stopping test's rollouts are listed apart.",
        "",
        "| seed | rollouts to success | stop-test rollouts | final return | success | valid | "
        "unstable | wall (s) |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"Converged: {n_conv} of {len(runs)}; rollouts to success: sorted "
        f"{sorted(counts)}; **median {med_text}** (target <= 150); mean "
        f"{statistics.mean(counts) if counts else float('nan'):.1f}.",
    ])
    return md, runs


def validity(task: BallInCupTask, runs: list) -> tuple[str, list]:
    """Validity range of each learned 0.37 m policy over 0.30-0.45 m."""
    header = "| seed | " + " | ".join(f"{x * 100:.0f}" for x in SWEEP) + " | valid interval |"
    rows = [header, "|---|" + "---|" * len(SWEEP) + "---|"]
    sweeps = []
    ok_low = ok_high = True
    for run in runs:
        v = task.validity_range(run.config, run.weights, SWEEP)
        sweeps.append(v)
        interval = valid_interval(v, LENGTH)
        ok_low &= not any(x.valid for x in v if x.length <= 0.33)
        ok_high &= not any(x.valid for x in v if x.length >= 0.41)
        text = "none" if interval is None else f"{interval[0]:.2f}-{interval[1]:.2f} m"
        rows.append(f"| {run.seed} | " + " | ".join(
            f"**{x.n_success}**" if x.valid else str(x.n_success) for x in v) + f" | {text} |")
    md = "\n".join([
        f"Perturbed successes out of {N_VALIDITY} (validity-test perturbations, bold = valid) at "
        f"each string length (cm) for the policy each seed learned at {LENGTH} m:",
        "",
        *rows,
        "",
        f"Fails at every length <= 0.33 m: {ok_low}; at every length >= 0.41 m: {ok_high}.",
    ])
    return md, sweeps


def s0_control(dmp) -> str:
    """Same protocol with no perturbation at all (the notes' S0), for comparison."""
    task0 = BallInCupTask(perturbation=perturb.NONE, nthread=NTHREAD)
    lines = []
    try:
        for seed in range(3):
            out = learn(task0, dmp, LENGTH, seed=seed, max_rollouts=MAX_ROLLOUTS)
            v = task0.validity_range(out.config, out.weights, SWEEP)
            ok = [f"{x.length:.2f}" for x in v if x.valid]
            lines.append(f"- seed {seed}: {out.rollouts} rollouts; valid at {', '.join(ok)} m")
    finally:
        task0.close()
    return "\n".join(lines)


def restarts(task: BallInCupTask, start) -> str:
    """PoWER at other lengths started from the learned 0.37 m policy (nearest-neighbour start)."""
    from gpdmp.dmp import DMP

    init = DMP(start.config, start.weights)
    lines = []
    for length in (0.34, 0.40):
        counts = []
        for seed in range(3):
            out = learn(task, init, length, seed=seed, max_rollouts=MAX_ROLLOUTS)
            counts.append(str(out.rollouts) if out.converged else f"{MAX_ROLLOUTS}+")
        r0 = task.evaluate(init.config, init.weights[None], length).returns[0]
        lines.append(f"- l = {length:.2f} m (initial return {r0:.3f}): rollouts to success "
                     f"{', '.join(counts)} (seeds 0-2, cap {MAX_ROLLOUTS})")
    return "\n".join(lines)


def main() -> None:
    """Run the simulation benchmark and write results/sim.md and the figures."""
    t_start = time.perf_counter()
    task = BallInCupTask(nthread=NTHREAD)
    dmp = imitate_demonstration()
    learn_md, runs = learning(task, dmp)
    best = next((r for r in runs if r.converged), runs[0])
    rng = np.random.default_rng(0)
    explore = best.weights[None] + rng.normal(0, 20.0, (BATCH, *best.weights.shape))
    speed_md = speed(task, best.config, explore)
    valid_md, sweeps = validity(task, runs)
    s0_md = s0_control(dmp)
    restart_md = restarts(task, best)
    # Figures
    plots.learning_curves([r.curve for r in runs], RESULTS / "sim_learning_curves.png",
                          labels=[f"seed {r.seed}" for r in runs],
                          title=f"PoWER from the demonstration at l = {LENGTH} m")
    res = task.evaluate(best.config, np.stack([dmp.weights, best.weights]), LENGTH, traces=True)
    plots.trajectories(res, RESULTS / "sim_trajectories.png",
                       labels=["imitated demonstration", f"learned (seed {best.seed})"],
                       title=f"l = {LENGTH} m")
    v0 = sweeps[runs.index(best)]
    plots.validity_range([x.length for x in v0], [x.n_success for x in v0], N_VALIDITY,
                         RESULTS / "sim_validity_range.png", trained_at=LENGTH,
                         title=f"policy learned at {LENGTH} m (seed {best.seed})")
    t_demo, demo = load_demonstration()
    commanded, _ = task.controls(dmp.config, dmp.weights[None])  # the DMP, then the hold
    plots.demonstration(t_demo, demo, np.arange(commanded.shape[1]) * task.evaluator.dt,
                        commanded[0], RESULTS / "sim_demonstration.png")
    physics = _physics_facts(task, dmp, runs)
    task.close()
    body = "\n\n".join([
        "## Speed", speed_md,
        "## Learning one primitive from the demonstration", learn_md,
        "## Validity range of the learned 0.37 m policy", valid_md,
        "## Restarting from the 0.37 m policy at other lengths",
        "Learning at a new length from the policy learned at 0.37 m (seed "
        f"{best.seed}), as the non-incremental baseline of the paper does:", restart_md,
        "## Control: no perturbations (S0)",
        "Same learning and validity protocol with every perturbation switched off:", s0_md,
        "## Physical sanity of the learned rollouts", physics,
        "## Figures",
        "\n\n".join(f"![{name}](sim_{name}.png)" for name in (
            "demonstration", "learning_curves", "trajectories", "validity_range")),
        f"Total benchmark time: {time.perf_counter() - t_start:.0f} s.",
    ])
    path = write_results("sim.md", "Ball-in-a-cup simulation benchmark", body)
    print(f"wrote {path}")


def _physics_facts(task: BallInCupTask, dmp, runs: list) -> str:
    """Tracking error, string stretch, ball sinking on landing, speeds, actuator force."""
    weights = np.stack([dmp.weights] + [r.weights for r in runs])
    res = task.evaluate(runs[0].config, weights, LENGTH, traces=True)
    pos, vel = task.controls(runs[0].config, weights)
    err = np.abs(res.rim[:, :, 1:] - pos).max()
    spec = task.evaluator.spec
    h = res.ball[..., 2] - res.rim[..., 2]
    dy = np.abs(res.ball[..., 1] - res.rim[..., 1])
    resting = -spec.depth + spec.ball_radius
    in_cup = (dy < spec.half_width) & (h < 0) & (h > -spec.depth - 0.005)
    sink = float(np.max(np.where(in_cup, resting - h, 0.0)))
    acc = np.gradient(vel, task.evaluator.dt, axis=1)
    force = spec.cup_mass * np.abs(acc).max()
    n_end = int(round(SETTLE_FRACTION * pos.shape[1]))
    hold_speed = np.abs(np.diff(res.rim[:, -n_end:, 1:], axis=1)).max() / task.evaluator.dt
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
