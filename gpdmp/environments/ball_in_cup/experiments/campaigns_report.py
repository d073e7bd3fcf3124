"""The statistics, verdicts, report and figure of ``gpdmp-worker experiment campaigns``
(``campaigns``), by the rules of its protocol (``campaigns_2_protocol.json``; campaigns-1's
``campaigns_protocol.json`` has the same ones): medians with paired bootstrap intervals,
per-seed ratios against the paper's sequence, the verdict words."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

BOOTSTRAP_SEED, BOOTSTRAP_RESAMPLES = 20261217, 10000


# ---- statistics and verdicts ----------------------------------------------------------------

def median_ci(values: Sequence[float]) -> dict[str, Any]:
    """Median and its bootstrap 95 % percentile interval (protocol: 10000 resamples,
    default_rng(20261217); no interpolation, so +inf entries stay +inf)."""
    v = np.asarray(values, dtype=float)
    if len(v) == 0:
        return {"n": 0, "median": None, "ci95": None}
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, len(v), size=(BOOTSTRAP_RESAMPLES, len(v)))
    boot = np.sort(v[idx], axis=1)
    meds = np.where(len(v) % 2, boot[:, len(v) // 2],
                    0.5 * (boot[:, (len(v) - 1) // 2] + boot[:, len(v) // 2]))
    lo, hi = np.quantile(meds, [0.025, 0.975], method="inverted_cdf")
    return {"n": len(v), "median": float(np.median(v)), "ci95": [float(lo), float(hi)]}


def trial_ratios(a: Sequence[dict], b: Sequence[dict], threshold: str) -> list[float | None]:
    """Per seed: trials_to_cover(a) / trials_to_cover(b) (protocol ``statistics.ratio``):
    a censored ``a`` is +inf, a censored ``b`` counts its total rollouts; neither: None."""
    out: list[float | None] = []
    for ca, cb in zip(a, b, strict=True):
        ta, tb = ca["trials_to_cover"][threshold], cb["trials_to_cover"][threshold]
        if ta is None and tb is None:
            out.append(None)
        elif ta is None:
            out.append(float("inf"))
        else:
            out.append(ta / (tb if tb is not None else cb["rollouts"]["total"]))
    return out


def goal_verdict(ratios: Sequence[float | None], goal: float = 0.70) -> dict[str, Any]:
    """The protocol's words for 'a needs >= 30 % fewer trials than b' from per-seed ratios."""
    have = [r for r in ratios if r is not None]
    stats = median_ci(have)
    if len(have) < 4:
        return {**stats, "verdict": "not testable"}
    hi = stats["ci95"][1]
    small, clear = stats["median"] <= goal, hi < 1
    word = "met" if small and clear else "partly" if small or clear else "not met"
    return {**stats, "verdict": word}


def coverage_verdict(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """Per-seed coverage_per_trial ratios a / b (both 0: no ratio) and the protocol's words."""
    ratios = [x / y if y > 0 else float("inf") for x, y in zip(a, b, strict=True)
              if x > 0 or y > 0]
    stats = median_ci(ratios)
    if len(ratios) < 4:
        return {**stats, "ratios": ratios, "verdict": "no clear difference"}
    lo, hi = stats["ci95"]
    word = ("more coverage per trial" if lo > 1 else "less coverage per trial" if hi < 1
            else "no clear difference")
    return {**stats, "ratios": ratios, "verdict": word}


def summarize(runs: Sequence[dict], plans: Sequence[str],
              thresholds: Sequence[float]) -> dict[str, Any]:
    """Medians per plan, per-seed pairs against fixed and the verdicts (primary, secondary)."""
    by = {p: sorted((r for r in runs if r["plan"] == p), key=lambda r: r["seed"])
          for p in plans}
    out: dict[str, Any] = {"plans": {}, "against_fixed": {}}
    for p, rs in by.items():
        out["plans"][p] = {
            str(th): {"covered": sum(r["trials_to_cover"][str(th)] is not None for r in rs),
                      "trials_to_cover": median_ci([r["trials_to_cover"][str(th)] for r in rs
                                                    if r["trials_to_cover"][str(th)] is not None]),
                      "coverage_per_trial": median_ci([r["coverage_per_trial"][str(th)]
                                                       for r in rs])}
            for th in thresholds}
        out["plans"][p]["rollouts"] = {k: median_ci([r["rollouts"][k] for r in rs])
                                       for k in ("exploration", "stop_test", "validation",
                                                 "total")}
    if "fixed" in by:
        for p in plans:
            if p == "fixed":
                continue
            out["against_fixed"][p] = {}
            for th in map(str, thresholds):
                ratios = trial_ratios(by[p], by["fixed"], th)
                out["against_fixed"][p][th] = {
                    "trial_ratios": ratios, "trials": goal_verdict(ratios),
                    "coverage": coverage_verdict([r["coverage_per_trial"][th] for r in by[p]],
                                                 [r["coverage_per_trial"][th]
                                                  for r in by["fixed"]])}
    return out


# ---- report and figure ----------------------------------------------------------------------

def _num(x: float | None, fmt: str = ".0f") -> str:
    if x is None:
        return "-"
    return "inf" if x == float("inf") else format(x, fmt)


def _ci(stats: dict, fmt: str = ".0f") -> str:
    if stats["median"] is None:
        return "- (none)"
    lo, hi = stats["ci95"]
    return f"{_num(stats['median'], fmt)} [{_num(lo, fmt)}, {_num(hi, fmt)}]"


def markdown(doc: dict) -> str:
    s, summary, runs = doc["settings"], doc["summary"], doc["runs"]
    th1, th2 = (str(t) for t in s["thresholds"])
    lines = [f"# Campaigns: trials to cover {s['lo']:.2f}-{s['hi']:.2f} m per plan",
             "",
             f"Protocol `{doc['protocol']['name']}` ({doc['protocol']['path']}, commit "
             f"{doc['protocol']['commit'] or 'unknown'}); level {doc['level']}; seeds "
             f"{', '.join(map(str, s['seeds']))}; budget {s['budget']} rollouts per campaign "
             f"(every kind); {s['n_candidates']} candidates x {s['draws']} held-out draws per "
             f"validation" + ("" if not s.get("curtail") else
                              " (curtailed once the decision at both thresholds is fixed)")
             + ("" if not s.get("safety") else "; the robot's limits gate learning and "
                "validation") + f"; PoWER cap {s['cap']}."
             + (" **Quick smoke run, not the protocol's settings.**" if s["quick"] else ""),
             "",
             "Medians over seeds with bootstrap 95 % intervals (paired, 10000 resamples).",
             "",
             f"| plan | covered at {th1} | trials to cover at {th1} | coverage per trial at "
             f"{th1} | covered at {th2} (secondary) | trials to cover at {th2} | coverage per "
             f"trial at {th2} | rollouts: exploration / stop test / validation |",
             "|---|---|---|---|---|---|---|---|"]
    for p, d in summary["plans"].items():
        r = d["rollouts"]
        lines.append(
            f"| {p} | {d[th1]['covered']}/{len(s['seeds'])} | {_ci(d[th1]['trials_to_cover'])} "
            f"| {_ci(d[th1]['coverage_per_trial'], '.2f')} | {d[th2]['covered']}/"
            f"{len(s['seeds'])} | {_ci(d[th2]['trials_to_cover'])} | "
            f"{_ci(d[th2]['coverage_per_trial'], '.2f')} | {_num(r['exploration']['median'])} / "
            f"{_num(r['stop_test']['median'])} / {_num(r['validation']['median'])} |")
    lines += ["", "## Verdicts against the paper's sequence (fixed)", "",
              "| plan | threshold | median ratio of trials (plan / fixed) [95 % CI], seeds | "
              "verdict (goal: <= 0.70) | median ratio of coverage per trial [95 % CI] | "
              "coverage verdict |", "|---|---|---|---|---|---|"]
    for p, by_th in summary["against_fixed"].items():
        for th, d in by_th.items():
            label = th + (" (secondary)" if th == th2 else " (primary)")
            t, c = d["trials"], d["coverage"]
            lines.append(f"| {p} | {label} | {_ci(t, '.2f')}, {t['n']} | **{t['verdict']}** | "
                         f"{_ci(c, '.2f')} | {c['verdict']} |")
    lines += ["", "## Per-seed pairs", "",
              "Trials to cover (- = not covered within the budget; total rollouts spent in "
              "brackets) and coverage per trial, at " + th1 + " / " + th2 + ".", "",
              "| seed | " + " | ".join(s["plans"]) + " |",
              "|---|" + "---|" * len(s["plans"])]
    for seed in s["seeds"]:
        cells = []
        for p in s["plans"]:
            r = next(x for x in runs if x["plan"] == p and x["seed"] == seed)
            tc, cpt = r["trials_to_cover"], r["coverage_per_trial"]
            cells.append(f"{_num(tc[th1])} / {_num(tc[th2])} ({r['rollouts']['total']}); "
                         f"{cpt[th1]:.2f} / {cpt[th2]:.2f}")
        lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    m, v = doc.get("machine") or {}, doc.get("versions") or {}
    lines += ["", "![coverage against trials](coverage.png)", "",
              f"Machine: {m.get('platform', '?')}, {m.get('cpus', '?')} CPUs, Python "
              f"{m.get('python', '?')}" + (" (recorded after the run, same machine)"
                                            if m.get("recorded_after_run") else "")
              + f"; MuJoCo {v.get('mujoco', '?')}, NumPy {v.get('numpy', '?')}.", "",
              f"Wall time {doc['total_wall_s']:.0f} s with {doc['workers']} process(es); "
              f"CPU time of the campaigns {doc['total_cpu_s']:.0f} s (the machine was shared)."]
    return "\n".join(lines) + "\n"


def figure(doc: dict, path: Path) -> Path:
    """Coverage fraction against rollouts spent, per plan (median over seeds, thin: seeds), one
    panel per threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gpdmp.worker.plots import save

    s = doc["settings"]
    t = np.linspace(0, s["budget"], 241)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for col, (ax, th) in enumerate(zip(axes, s["thresholds"], strict=True)):
        for p, color in zip(s["plans"], ("tab:gray", "tab:blue", "tab:orange", "tab:red"),
                            strict=False):
            curves = []
            for r in (x for x in doc["runs"] if x["plan"] == p):
                pts = np.array(r["curve"], dtype=float).reshape(-1, 3)
                f = np.zeros_like(t)
                for row in pts:
                    f[t >= row[0]] = row[col + 1]
                curves.append(f)
                ax.step(t, f, where="post", color=color, alpha=0.15, lw=0.8)
            if curves:
                ax.step(t, np.median(curves, axis=0), where="post", color=color, lw=2,
                        label=p)
        ax.set_title(f"held-out success >= {th:g}" + (" (secondary)" if col else ""))
        ax.set_xlabel("rollouts spent (exploration + stop tests + validation)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"covered fraction of the {s['n_candidates']} candidates")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"coverage of {s['lo']:.2f}-{s['hi']:.2f} m per plan "
                 f"({len(s['seeds'])} seeds; thick: median)")
    return save(fig, path)
