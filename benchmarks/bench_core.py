"""Core benchmarks: DMP fit/reproduction vs movement_primitives, batching, selection speed, the
sufficient statistics' refit and accuracy (benchmarks/bench_stats.py), and the model-selection
accuracy study. Writes benchmarks/results/core.md and core_*.png."""

from __future__ import annotations

import functools
import importlib.metadata as _md
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from benchmarks._env import write_results
from benchmarks.bench_stats import accuracy_study, bench_refit
from gpdmp.dmp import (
    DMP,
    _linear_responses,
    _response_map,
    clear_caches,
    imitate,
    integrate,
    rollout_batch,
)
from gpdmp.power import (
    CorrelatedNoise,
    PowerConfig,
    exploration_gamma,
    finite_difference,
    power,
)
from gpdmp.selection import CRITERIA, SelectionSettings, select_orders
from gpdmp.tour import synthetic_demonstration

RESULTS = os.path.join(os.path.dirname(__file__), "results")


def _times(fn: Callable[[], object], repeats: int) -> list[float]:
    """Wall times of ``repeats`` calls of fn() in seconds, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def median_time(fn: Callable[[], object], repeats: int = 15) -> float:
    """Median wall time of fn() in seconds (one warm-up call first)."""
    return float(np.median(_times(fn, repeats)))


def best_time(fn: Callable[[], object], repeats: int = 15) -> float:
    """Shortest wall time of fn() in seconds over `repeats` calls (one warm-up call first): on
    a shared machine the least disturbed call is the closest to the code's own cost."""
    return float(np.min(_times(fn, repeats)))


def round_robin(fns: dict[str, Callable[[], object]], repeats: int = 21) -> dict[str, float]:
    """Shortest wall time (s) of each function, the functions called in turn `repeats` times
    (after one warm-up round), so that all of them see the same phases of a shared machine's
    load and their ratios compare like with like."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: float(np.min(v)) for name, v in times.items()}


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


MP_NAME = "movement_primitives 0.9.1 (ridge on the forcing term)"
METHOD_LABELS = {"ridge": "gpdmp ridge (default)", "locally_weighted": "gpdmp eq. 6",
                 "trajectory": "gpdmp trajectory"}
DEMONSTRATION = os.path.join(os.path.dirname(__file__), os.pardir, "assets", "demonstration.csv")


def _prodmp_anchor(t: np.ndarray, pos: np.ndarray) -> dict | None:
    """ProDMP (mp_pytorch, extra ``anchors-torch``) on the same demo, or None if not installed.

    Its basis is precomputed when the object is built (a trapezoid integral per time step, so
    quadratic in the precomputed steps); ``pre_compute_length_factor=1`` precomputes exactly
    the demo's duration instead of the default 6 durations. Cold = build + the operation, cached
    = the operation on a built object.
    """
    try:
        import torch  # pyright: ignore[reportMissingImports] (optional extra)
        from mp_pytorch.mp import MPFactory  # pyright: ignore[reportMissingImports]
    except ImportError:
        return None
    torch.set_num_threads(1)

    def build():
        return MPFactory.init_mp(
            mp_type="prodmp", num_dof=2, tau=float(t[-1]), dtype=torch.float64,
            mp_args=dict(num_basis=55, basis_bandwidth_factor=2, num_basis_outside=0, alpha=25,
                         alpha_phase=2, dt=float(t[1] - t[0]), pre_compute_length_factor=1))

    times, trajs = torch.as_tensor(t), torch.as_tensor(pos)
    build_s = best_time(build, 1)
    mp = build()
    fit = best_time(lambda: mp.learn_mp_params_from_trajs(times, trajs), 7)
    params = mp.learn_mp_params_from_trajs(times, trajs)

    def reproduce():
        mp.update_inputs(times=times, **params)
        return mp.get_traj_pos().numpy()

    repro = best_time(reproduce, 7)
    return dict(fit=build_s + fit, fit_warm=fit, repro=build_s + repro, repro_warm=repro,
                rmse=rmse(reproduce(), pos), build=build_s,
                name=f"mp_pytorch {_md.version('mp_pytorch')} ProDMP (torch "
                     f"{torch.__version__}, trajectory least squares)")


def bench_imitation() -> tuple[str, dict]:
    import movement_primitives.dmp._dmp as mp_dmp
    from movement_primitives.dmp import DMP as MPDMP

    t, pos = synthetic_demonstration(duration=2.0, rate=500.0)
    rows: dict[str, dict[str, Any]] = {}

    def mp_fit():
        d = MPDMP(n_dims=2, execution_time=2.0, dt=0.002, n_weights_per_dim=55)
        d.imitate(t, pos)
        return d

    mp = mp_fit()
    # open_loop's step function defaults to the compiled "rk4-cython" when movement_primitives'
    # extension module imports, else to pure-Python "rk4": record which one ran.
    integrator = mp_dmp.DEFAULT_DMP_STEP_FUNCTION
    fits: dict[str, Callable[[], object]] = {MP_NAME: mp_fit}
    repros: dict[str, Callable[[], object]] = {MP_NAME: mp.open_loop}
    rows[MP_NAME] = dict(rmse=rmse(mp.open_loop()[1][: len(pos)], pos))
    for method, label in METHOD_LABELS.items():
        dmp = imitate(t, pos, dims=("y", "z"), method=method)

        def fit_cold(m=method):
            clear_caches()
            return imitate(t, pos, dims=("y", "z"), method=m)

        def repro_cold(dmp=dmp):
            clear_caches()
            return dmp.rollout()

        fits[label], repros[label] = fit_cold, repro_cold
        rows[label] = dict(
            fit_warm=best_time(functools.partial(imitate, t, pos, dims=("y", "z"), method=method)),
            repro_warm=best_time(dmp.rollout),
            rmse=rmse(dmp.rollout().pos, pos), weights=dmp.weights, config=dmp.config)
    for key, fns, repeats in (("fit", fits, 21), ("repro", repros, 9)):
        best = round_robin(fns, repeats)
        for label, seconds in best.items():
            rows[label][key] = seconds
            rows[label][f"{key}_ratio"] = seconds / best[MP_NAME]
    prodmp = _prodmp_anchor(t, pos)
    if prodmp is not None:
        # Not in the round robin (one build takes seconds): its best over its own calls.
        prodmp.update(fit_ratio=prodmp["fit"] / rows[MP_NAME]["fit"],
                      repro_ratio=prodmp["repro"] / rows[MP_NAME]["repro"])
        rows[prodmp.pop("name")] = prodmp
    def ms(r: dict, key: str) -> str:
        return f"{1e3 * r[key]:.2f}" if key in r else "-"

    lines = ["## DMP imitation and reproduction (2 s, 500 Hz, 2-D, 55 kernels per dimension)", "",
             "| implementation | fit ms cold | fit ratio vs mp (cold) | fit ms cached "
             "| reproduction ms cold | reproduction ratio vs mp (cold) | reproduction ms cached "
             "| RMSE mm |", "|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        ratio = {k: f"{r[k]:.3f}" if k in r else "-" for k in ("fit_ratio", "repro_ratio")}
        lines.append(f"| {name} | {ms(r, 'fit')} | {ratio['fit_ratio']} | "
                     f"{ms(r, 'fit_warm')} | {ms(r, 'repro')} | {ratio['repro_ratio']} "
                     f"| {ms(r, 'repro_warm')} | {1e3 * r['rmse']:.4f} |")
    m_cond = np.linalg.cond(_linear_responses(dmp.config, dmp.config.n_steps)[3][0])
    lines += ["", "Targets: RMSE <= 0.02 mm with the best option; fit and single reproduction "
              "ratio <= 1.0. Every time is the best of 9-21 calls (a shared 2-core machine: the "
              "least disturbed call). Cold with cold: gpdmp 'cold' first forgets its cached "
              "weight-to-trajectory map (`gpdmp.dmp.clear_caches`); movement_primitives "
              "has no cached path (every `imitate` builds its basis, every `open_loop` integrates "
              f"step by step, here with its `{integrator}` step function), so it has one column "
              "and the 'cached' columns compare gpdmp with ProDMP only. One BLAS and one torch "
              "thread for every row; the cold fits of all rows are called in turn (round robin, "
              "so all see the same load), and so are the cold reproductions. Condition number of "
              f"the kernels' position responses M [T, N] (the trajectory fit's design): "
              f"{m_cond:.3g}.", ""]
    if prodmp is not None:
        lines += [f"ProDMP's one-off basis construction (`MPFactory.init_mp`, its basis "
                  f"precomputed over the demo's 2 s only): {prodmp['build']:.2f} s, included in "
                  "its cold columns; its cached columns reuse the built object (no construction). "
                  "It fits weights and goal by least squares on the positions, like gpdmp's "
                  "trajectory option.", ""]
    else:
        lines += ["ProDMP anchor: not run (mp_pytorch and torch not installed; "
                  "`pip install -e '.[anchors-torch]'`).", ""]
    return "\n".join(lines), rows


def _weights_report(rows: dict) -> str:
    """Weight magnitude per imitation option (the numbers the global model regresses and PoWER
    explores) on the benchmark demo and on the worker's demonstration."""
    t_w, pos_w = (lambda a: (a[:, 0], a[:, 1:]))(
        np.loadtxt(DEMONSTRATION, delimiter=",", skiprows=1))
    lines = ["## Weights per imitation option (what the global model regresses, PoWER explores)",
             "", "||w|| is the Frobenius norm of weights [2, 55]; ||A_2 w|| the second "
             "difference with eq. 26's boundary rows (sqrt of PoWER's control cost w^T R w, "
             "the metric its exploration noise R^-1 lives in). The worker's demonstration is "
             "`assets/demonstration.csv` (2.4 s, 500 Hz, tremor and encoder noise).", "",
             "| option | demo | RMSE mm | ‖w‖ | ‖A_2 w‖ | largest weight (abs) |",
             "|---|---|---|---|---|---|"]
    a2 = finite_difference(55, 2)
    for method, label in METHOD_LABELS.items():
        for demo, (t, pos) in (("benchmark 2 s", synthetic_demonstration(2.0, 500.0)),
                               ("worker's 2.4 s", (t_w, pos_w))):
            d = imitate(t, pos, dims=("y", "z"), method=method)
            lines.append(f"| {label} | {demo} | {1e3 * rmse(d.rollout().pos, pos):.4f} | "
                         f"{np.linalg.norm(d.weights):.4g} | {np.linalg.norm(a2 @ d.weights.T):.4g}"
                         f" | {np.abs(d.weights).max():.4g} |")
    return "\n".join(lines + [""])


def bench_learner_from_imitation(seeds: int = 5) -> str:
    """PoWER from each imitation option on a toy objective: reach a via point off the demo."""
    t, pos = synthetic_demonstration(2.0, 500.0)
    # Target: the demo with a smooth 2 cm bump in y around t = 1 s (start and goal unchanged).
    target = pos.copy()
    target[:, 0] += 0.02 * np.exp(-0.5 * ((t - 1.0) / 0.15) ** 2)
    lines = ["## PoWER from each imitation option (toy objective, no simulator)", "",
             "Return exp(-RMSE(rollout, target)^2 / (5 mm)^2), target = the benchmark demo plus a "
             "2 cm Gaussian bump (std 0.15 s) in y at t = 1 s; gamma from "
             "`exploration_gamma(config, 0.005)`, 200 rollouts, seeds 0-"
             f"{seeds - 1}; median (min-max) over seeds.", "",
             "| start | return at start | final return | RMSE to target mm (final) |",
             "|---|---|---|---|"]
    for method, label in METHOD_LABELS.items():
        dmp = imitate(t, pos, dims=("y", "z"), method=method)

        def evaluate(w, cfg=dmp.config):
            err = rollout_batch(cfg, w).pos - target[None]
            return np.exp(-np.mean(err**2, axis=(1, 2)) / 0.005**2)

        config = PowerConfig(gamma=tuple(exploration_gamma(dmp.config, 0.005)),
                             max_rollouts=200, patience=0)
        finals = np.array([power(evaluate, dmp.weights, config, seed=s).final_return
                           for s in range(seeds)])
        start = float(evaluate(dmp.weights[None])[0])
        errs = 1e3 * 0.005 * np.sqrt(-np.log(finals))
        lines.append(f"| {label} | {start:.3f} | {np.median(finals):.3f} ({finals.min():.3f}-"
                     f"{finals.max():.3f}) | {np.median(errs):.2f} ({errs.min():.2f}-"
                     f"{errs.max():.2f}) |")
    return "\n".join(lines + [""])


def bench_batching() -> str:
    t, pos = synthetic_demonstration()
    dmp = imitate(t, pos, dims=("y", "z"))
    config = dmp.config
    w = dmp.weights[None] + np.random.default_rng(0).normal(0, 10, (64, 2, 55))
    resp = _response_map(config, config.n_steps).reshape(-1, 57)
    inputs = np.concatenate([np.broadcast_to(np.array([config.start, config.goal]).T,
                                             (64, 2, 2)), w * config.amplitude[:, None]], axis=2)

    def batch_contiguous():
        b = rollout_batch(config, w)
        return [np.ascontiguousarray(a) for a in (b.pos, b.vel, b.acc)]

    best = round_robin({
        "batch": lambda: rollout_batch(config, w),
        "copied": batch_contiguous,
        "singles": lambda: [DMP(config, wp).rollout() for wp in w],
        "products": lambda: [resp @ x.T for x in inputs],
        "one_product": lambda: resp @ inputs.reshape(-1, 57).T,
    })
    batched, copied, singles = best["batch"], best["copied"], best["singles"]
    products, one_product = best["products"], best["one_product"]
    stepwise = best_time(lambda: [integrate(config, wp) for wp in w], 3)
    flops = 2.0 * resp.shape[0] * resp.shape[1] * inputs.shape[0] * inputs.shape[1]
    return "\n".join([
        "## Batched rollout of 64 weight sets (2 s at 500 Hz, 2-D, 55 kernels; one BLAS thread)",
        "", "| method | ms for 64 | 64 x `DMP.rollout` / this |", "|---|---|---|",
        f"| `rollout_batch`, one call (pos/vel/acc views of the product's [3, T, P, D] output) "
        f"| {1e3 * batched:.2f} | **{singles / batched:.1f}x** |",
        f"| `rollout_batch` + contiguous [P, T, D] copies of pos, vel, acc | {1e3 * copied:.2f} "
        f"| {singles / copied:.1f}x |",
        f"| 64 x `DMP.rollout` (what a user calls for one policy; map cached) "
        f"| {1e3 * singles:.2f} | 1 |",
        f"| 64 x the bare product [3T, N + 2] @ [N + 2, D] a single rollout is "
        f"| {1e3 * products:.2f} | {singles / products:.2f} |",
        f"| the bare product [3T, N + 2] @ [N + 2, 64 D] a batch is | {1e3 * one_product:.2f} "
        f"| {singles / one_product:.1f}x |",
        f"| 64 x step-by-step integration (`integrate`, the pure-Python reference) "
        f"| {1e3 * stepwise:.1f} | {singles / stepwise:.3f} |", "",
        "Target: the batch >= 10x faster than 64 `DMP.rollout` calls (the bold figure). A single "
        f"rollout is already one matrix product with the cached map: the bare product is "
        f"{100 * products / singles:.0f} % of `DMP.rollout`'s time, the rest is call overhead. "
        f"The batch does the same arithmetic ({flops / 1e6:.0f} MFLOP for 64), so it can only "
        f"save memory traffic: each single product reads the {resp.nbytes / 1e6:.2f} MB map for "
        f"D = 2 columns ({64 * resp.nbytes / products / 1e9:.1f} GB/s over the 64, bound by "
        f"that read), the batch reads it once and is bound by arithmetic "
        f"({flops / one_product / 1e9:.1f} GFLOP/s on one core). Their ratio is the ceiling of "
        "the batch's speed-up on this machine; the only ways past it are less arithmetic (e.g. "
        "positions only) or a slower single rollout. ",
        "The contiguous-copy row is what a caller pays who needs each rollout contiguous. Best "
        "of 21 calls each, the first five rows called in turn (round robin); `integrate` best "
        "of 3.", ""])


def bench_selection_speed() -> str:
    rng = np.random.default_rng(0)
    k = 1000
    tasks = rng.uniform(0.30, 0.45, k)
    w = rng.normal(0, 1, (k, 2, 55)) + np.outer(tasks, np.ones(110)).reshape(k, 2, 55)
    crit = tuple(c for c in CRITERIA if c != "loo")
    fast = median_time(lambda: select_orders(tasks, w, criteria=crit), 9)
    full = median_time(lambda: select_orders(tasks, w), 9)
    return "\n".join([
        "## Model selection speed (K = 1000, N = 55, D = 2, orders 0-4)", "",
        f"- all criteria but LOO: {1e3 * fast:.2f} ms (target <= 50 ms)",
        f"- all criteria including exact LOO (hat matrix): {1e3 * full:.2f} ms", ""])


def _truth(order: int, x: np.ndarray, shapes: np.ndarray) -> np.ndarray:
    """Weights [K, N] of a polynomial truth of the given order in normalised x [K]."""
    out = np.outer(np.ones_like(x), shapes[0])
    for j in range(1, order + 1):
        out = out + np.outer(x**j, shapes[j])
    return out


def selection_study(draws: int = 300) -> tuple[str, dict]:
    """How often each criterion picks the true order (constant, linear, quadratic truths)."""
    rng = np.random.default_rng(42)
    n = 55
    grid = np.linspace(0, 1, n)
    shapes = np.stack([200 * np.sin(np.pi * grid), 80 * np.sin(2 * np.pi * grid),
                       60 * np.cos(1.5 * np.pi * grid)])
    smooth = CorrelatedNoise(n)
    noises = {
        "power (R^-1, std ~10 mid-way)": lambda size: smooth.sample(rng, size, 0.1),
        "moving average (width 9, std ~6)": lambda size: np.stack(
            [np.convolve(rng.normal(0, 20, n + 8), np.ones(9) / 9, "valid")
             for _ in range(size)]),
    }
    ks = list(range(3, 11))
    results: dict = {}
    for noise_name, draw in noises.items():
        for order in (0, 1, 2):
            for k in ks:
                hits = dict.fromkeys(CRITERIA, 0)
                for _ in range(draws):
                    lengths = np.sort(rng.uniform(0.30, 0.45, k))
                    x = (lengths - 0.375) / 0.075
                    w = _truth(order, x, shapes) + draw(k)
                    sel = select_orders(lengths, w[:, None, :], SelectionSettings())
                    for c in CRITERIA:
                        hits[c] += sel.chosen(c)[0] == order
                results[(noise_name, order, k)] = {c: 100.0 * v / draws for c, v in hits.items()}
    lines = [f"## Model-selection accuracy ({draws} draws per cell, % choosing the true order)", "",
             "Truth: w(l) = sum_j x^j v_j over normalised string length x in [-1, 1] (l uniform "
             "in 0.30-0.45 m), N = 55, one dimension, max order 4, admissible J <= K - 1, "
             "modified BIC with s re-estimated from the linear fit (defaults). Signal: v_0 peak "
             "200, v_1 peak 80, v_2 peak 60. AIC, BIC and AICc use the paper's penalty (J, "
             "the number of basis functions) against a likelihood over K x N weights "
             "(isotropic MLE variance, gpdmp.selection), so they pick the highest admissible "
             "order unless its cost is infinite (AICc where K - J - 1 <= 0).", ""]
    for noise_name in noises:
        lines += [f"### noise: {noise_name}", "",
                  "| truth | K | " + " | ".join(CRITERIA) + " |",
                  "|---|---|" + "---|" * len(CRITERIA)]
        for order in (0, 1, 2):
            for k in ks:
                r = results[(noise_name, order, k)]
                lines.append(f"| order {order} | {k} | "
                             + " | ".join(f"{r[c]:.0f}" for c in CRITERIA) + " |")
        lines.append("")
    return "\n".join(lines), {"results": results, "ks": ks, "noises": list(noises)}


def plot_study(study: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(study["noises"]), 3, figsize=(12, 6.5), sharey=True)
    for i, noise in enumerate(study["noises"]):
        for order in (0, 1, 2):
            ax = axes[i, order]
            for c in CRITERIA:
                ax.plot(study["ks"], [study["results"][(noise, order, k)][c] for k in study["ks"]],
                        marker="o", label=c)
            ax.set_title(f"truth order {order}; {noise.split(' (')[0]} noise", fontsize=9)
            ax.set_xlabel("K primitives")
            ax.set_ylim(-5, 105)
        axes[i, 0].set_ylabel("% true order chosen")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_reproduction(path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, pos = synthetic_demonstration()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    reproductions = {m: imitate(t, pos, dims=("y", "z"), method=m).rollout().pos
                     for m in METHOD_LABELS}
    for d, name in enumerate(("y", "z")):
        axes[0, d].plot(t, pos[:, d], "k", lw=3, alpha=0.4, label="demonstration")
        for method, rep in reproductions.items():
            axes[0, d].plot(t, rep[:, d], lw=1, label=method)
            axes[1, d].semilogy(t, 1e3 * np.abs(rep[:, d] - pos[:, d]) + 1e-9, lw=1,
                                label=method)
        axes[0, d].set_ylabel(f"{name} [m]")
        axes[1, d].set_ylabel(f"|{name} error| [mm]")
        axes[1, d].set_xlabel("t [s]")
    axes[0, 0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parts = []
    # One BLAS thread for the timed sections: on a shared 2-core machine two BLAS threads
    # contend with other processes and the timings of small products swing by 10x.
    with threadpool_limits(1):
        print("imitation vs movement_primitives (and ProDMP if installed) ...", flush=True)
        text, rows = bench_imitation()
        parts.append(text)
        parts.append(_weights_report(rows))
        print("PoWER from each imitation ...", flush=True)
        parts.append(bench_learner_from_imitation())
        print("batching ...", flush=True)
        parts.append(bench_batching())
    print("selection speed ...", flush=True)
    parts.append(bench_selection_speed())
    print("insert + refit, full vs sufficient statistics (a few minutes) ...", flush=True)
    with threadpool_limits(1):
        parts.append(bench_refit())
    print("sufficient statistics accuracy (100,000 inserts and retractions: minutes) ...",
          flush=True)
    parts.append(accuracy_study())
    print("selection accuracy study (about a minute) ...", flush=True)
    text, study = selection_study()
    parts.append(text)
    plot_study(study, os.path.join(RESULTS, "core_selection_accuracy.png"))
    plot_reproduction(os.path.join(RESULTS, "core_reproduction.png"))
    parts.append("Figures: `core_selection_accuracy.png`, `core_reproduction.png`.")
    path = write_results("core.md", "Numerical core benchmarks", "\n".join(parts))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
