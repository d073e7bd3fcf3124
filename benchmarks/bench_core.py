"""Core benchmarks: DMP fit/reproduction vs movement_primitives, batching, selection speed, and
the model-selection accuracy study. Writes benchmarks/results/core.md and core_*.png."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np

from benchmarks._env import write_results
from gpdmp.demo import synthetic_demonstration
from gpdmp.dmp import DMP, _linear_responses, imitate, integrate, rollout_batch
from gpdmp.power import CorrelatedNoise
from gpdmp.selection import CRITERIA, SelectionSettings, select_orders

RESULTS = os.path.join(os.path.dirname(__file__), "results")


def median_time(fn: Callable[[], object], repeats: int = 15) -> float:
    """Median wall time of fn() in seconds (one warm-up call first)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def bench_imitation() -> tuple[str, dict]:
    from movement_primitives.dmp import DMP as MPDMP

    t, pos = synthetic_demonstration(duration=2.0, rate=500.0)
    rows = {}

    def mp_fit():
        d = MPDMP(n_dims=2, execution_time=2.0, dt=0.002, n_weights_per_dim=55)
        d.imitate(t, pos)
        return d

    mp = mp_fit()
    rows["movement_primitives 0.9.1 (ridge, RK4)"] = dict(
        fit=median_time(mp_fit), repro=median_time(mp.open_loop, 7),
        rmse=rmse(mp.open_loop()[1][: len(pos)], pos))
    for method in ("ridge", "locally_weighted"):
        dmp = imitate(t, pos, dims=("y", "z"), method=method)

        def cold(dmp=dmp):
            _linear_responses.cache_clear()
            return dmp.rollout()

        rows[f"gpdmp {method}" + (" (eq. 6)" if method != "ridge" else " (default)")] = dict(
            fit=median_time(lambda m=method: imitate(t, pos, dims=("y", "z"), method=m)),
            repro=median_time(cold, 7), repro_warm=median_time(dmp.rollout),
            rmse=rmse(dmp.rollout().pos, pos))
    ref = rows["movement_primitives 0.9.1 (ridge, RK4)"]
    lines = ["## DMP imitation and reproduction (2 s, 500 Hz, 2-D, 55 kernels per dimension)", "",
             "| implementation | fit ms | fit ratio vs mp | reproduction ms (cold) | ratio vs mp "
             "| reproduction ms (cached map) | RMSE mm |", "|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        warm = f"{1e3 * r['repro_warm']:.2f}" if "repro_warm" in r else "-"
        lines.append(f"| {name} | {1e3 * r['fit']:.2f} | {r['fit'] / ref['fit']:.3f} | "
                     f"{1e3 * r['repro']:.2f} | {r['repro'] / ref['repro']:.3f} | {warm} | "
                     f"{1e3 * r['rmse']:.3f} |")
    lines += ["", "Targets: RMSE <= 0.5 mm with the best fit option; fit and single reproduction "
              "ratio <= 1.0. 'Cold' rebuilds the weight-to-trajectory map (cache cleared); "
              "'cached map' is every later rollout with the same start, goal and duration.", ""]
    return "\n".join(lines), rows


def bench_batching() -> str:
    t, pos = synthetic_demonstration()
    dmp = imitate(t, pos, dims=("y", "z"))
    w = dmp.weights[None] + np.random.default_rng(0).normal(0, 10, (64, 2, 55))
    batched = median_time(lambda: rollout_batch(dmp.config, w))
    singles = median_time(lambda: [DMP(dmp.config, wp).rollout() for wp in w], 7)
    stepwise = median_time(lambda: [integrate(dmp.config, wp) for wp in w], 3)
    return "\n".join([
        "## Batched rollout of 64 weight sets", "",
        "| method | ms for 64 | speed-up of the batch |", "|---|---|---|",
        f"| `rollout_batch`, one call | {1e3 * batched:.2f} | 1 |",
        f"| 64 x `DMP.rollout` (same cached linear map) | {1e3 * singles:.2f} | "
        f"{singles / batched:.1f}x |",
        f"| 64 x step-by-step integration (`integrate`) | {1e3 * stepwise:.1f} | "
        f"{stepwise / batched:.1f}x |", "",
        "Target: batch >= 10x faster than 64 single rollouts. A single rollout integrates step by "
        "step; `DMP.rollout` already reuses the batch's precomputed map, so against it the batch "
        "only saves per-call overhead.", ""])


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
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for d, name in enumerate(("y", "z")):
        axes[d].plot(t, pos[:, d], "k", lw=3, alpha=0.4, label="demonstration")
        for method in ("ridge", "locally_weighted"):
            axes[d].plot(t, imitate(t, pos, dims=("y", "z"), method=method).rollout().pos[:, d],
                         lw=1, label=method)
        axes[d].set_xlabel("t [s]")
        axes[d].set_ylabel(f"{name} [m]")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parts = []
    print("imitation vs movement_primitives ...", flush=True)
    parts.append(bench_imitation()[0])
    print("batching ...", flush=True)
    parts.append(bench_batching())
    print("selection speed ...", flush=True)
    parts.append(bench_selection_speed())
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
