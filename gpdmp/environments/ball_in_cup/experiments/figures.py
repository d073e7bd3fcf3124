"""PNG figures of the paper experiments in the spirit of the paper's Figs. 3-7 (matplotlib, Agg).

Validity figures (3, 5, 6): one row per model, one column per string length; the colour is the
median held-out success rate over seeds, a red bar marks lengths valid in the majority of seeds
(the paper's red lines), x marks the stored primitives' lengths.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpdmp.environments.ball_in_cup.experiments.report import PAPER_FIGURES, _stage  # noqa: E402


def _validity(rows: list[tuple[str, list[dict], list[float]]], path: Path, title: str) -> None:
    """rows: (label, per-seed sweep dicts, stored lengths)."""
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(rows) + 1.4))
    lengths = np.array(rows[0][1][0]["lengths"])
    step = float(np.min(np.diff(lengths))) if len(lengths) > 1 else 0.01
    for i, (_label, sweeps, stored) in enumerate(rows):
        y = len(rows) - 1 - i
        rates = np.median([s["rates"] for s in sweeps], axis=0)
        valid = np.mean([s["valid"] for s in sweeps], axis=0) > 0.5
        for x, r, v in zip(lengths, rates, valid, strict=True):
            ax.add_patch(plt.Rectangle((x - step / 2, y - 0.4), step, 0.8,
                                       color=plt.cm.Greys(0.15 + 0.7 * r)))
            if v:
                ax.plot([x - step / 2, x + step / 2], [y, y], color="red", lw=3)
        ax.plot(stored, [y] * len(stored), "x", color="blue", ms=7, mew=2)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows][::-1])
    ax.set_xlim(lengths[0] - step, lengths[-1] + step)
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_xticks(lengths, [f"{x * 100:.0f}" for x in lengths])
    ax.set_xlabel("string length (cm); grey = median held-out success rate, red = valid "
                  "(majority of seeds), x = stored")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _model_rows(states: list[dict], prefix: str = "") -> list[tuple]:
    names = ["selected"] + [f"order_{p}" for p in range(5)] + ["lwr"]
    rows = []
    for name in names:
        sweeps = [st["models"][name] for st in states if name in st["models"]]
        if len(sweeps) == len(states):
            rows.append((prefix + name.replace("_", " "), sweeps, states[0]["db_lengths"]))
    return rows


def fig3(raw: dict, path: Path) -> None:
    rows = []
    for k in (1, 2, 3):
        states = [st["state"] for st in (_stage(s, k) for s in raw["seeds"]) if st]
        if not states:
            continue
        if k < 3:
            rows.append((f"K={k} selected", [st["models"]["selected"] for st in states],
                         states[0]["db_lengths"]))
        else:
            rows += _model_rows(states, "K=3 ")
    _validity(rows, path, "Fig. 3: incremental database 37 -> 34 -> 33 cm")


def fig5(raw: dict, path: Path) -> None:
    states = [s["selection"]["incremental"] for s in raw["seeds"]]
    _validity(_model_rows(states), path, "Fig. 5: incremental database + 40 cm (K = 4)")


def fig6(raw: dict, path: Path) -> None:
    states = [s["selection"]["nonincremental"] for s in raw["seeds"]]
    _validity(_model_rows(states), path, "Fig. 6: non-incremental database (K = 4)")


def fig4(raw: dict, path: Path) -> None:
    """(a) total rollouts per target, model vs nearest; (b) learning curves at 0.40 m."""
    seeds = raw["seeds"]
    targets = sorted({t for s in seeds for t in s["speedup"]["targets"]}, key=float)
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.2))
    for j, (method, colour) in enumerate((("model", "red"), ("nearest", "blue"))):
        for i, t in enumerate(targets):
            vals = [s["speedup"]["targets"][t][method]["exploration_rollouts"] for s in seeds]
            tot = [s["speedup"]["targets"][t][method]["total_rollouts"] for s in seeds]
            x = i + (j - 0.5) * 0.3
            a.scatter([x] * len(vals), vals, color=colour, s=14,
                      label=f"{method}: exploration" if i == 0 else None)
            a.scatter([x] * len(tot), tot, color=colour, s=14, marker="_",
                      label=f"{method}: + stop test" if i == 0 else None)
            a.plot([x - 0.1, x + 0.1], [np.median(vals)] * 2, color=colour, lw=2)
    a.set_xticks(range(len(targets)), [f"{float(t) * 100:.0f}" for t in targets])
    a.set_xlabel("target string length (cm)")
    a.set_ylabel("rollouts to convergence")
    a.set_yscale("log")
    a.axhline(raw["settings"]["cap"], color="grey", ls=":", lw=1)
    a.legend(fontsize=8)
    a.set_title("(a) model prediction (red) vs nearest primitive (blue)")
    t040 = "0.40" if "0.40" in targets else targets[0]
    for method, colour in (("model", "red"), ("nearest", "blue")):
        for s in seeds:
            curve = np.array(s["speedup"]["targets"][t040][method]["curve"])
            b.plot(curve[:, 0], curve[:, 1], color=colour, alpha=0.35, lw=0.8)
        b.plot([], [], color=colour, label=method)
    b.set_xlabel("exploration rollout")
    b.set_ylabel("return (eq. 28)")
    b.set_title(f"(b) learning curves at {float(t040) * 100:.0f} cm, every seed")
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig7(raw: dict, path: Path) -> None:
    """Trajectories at 0.45 m (first seed) of order 4, selected, LWR and the 0.40 m policy."""
    ext = raw["seeds"][0]["extrapolation"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    styles = {"optimal_040": ("OT (0.40 m policy)", "black", "-"),
              "order_4": ("4th order", "orange", "--"), "order_3": ("3rd order", "green", "-."),
              "selected": ("MS", "red", "-"),
              "lwr": ("LWR", "blue", ":")}
    for name, (label, colour, ls) in styles.items():
        m = ext["models"].get(name)
        if m is None:
            continue
        pos = np.array(m["pos"])
        for d, ax in enumerate(axes):
            ax.plot(m["t"], pos[:, d], color=colour, ls=ls,
                    label=f"{label}: peak acc. {m['peak_acceleration'][d]:.0f} m/s^2, "
                          f"held-out success {m['success_rate_045']:.0%}")
    for d, ax in enumerate(axes):
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"cup {'yz'[d]} (m)")
        ax.legend(fontsize=7)
    fig.suptitle(f"Fig. 7: extrapolated trajectories at 45 cm (seed {raw['seeds'][0]['seed']})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(raw: dict, out: Path) -> list[Path]:
    """Every figure into ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for key, fn in (("fig3", fig3), ("fig4", fig4), ("fig5", fig5), ("fig6", fig6),
                    ("fig7", fig7)):
        path = out / PAPER_FIGURES[key]
        fn(raw, path)
        paths.append(path)
    return paths


CALIBRATION_FIGURE = "calibration_validity.png"


def calibration(cal: dict, path: Path) -> None:
    """Success rate against string length of the learned 0.37 m policy per level (median and
    range over the calibration seeds, calibration draws): what sets the width of the valid
    range, beside the paper's 35-38 cm."""
    fig, ax = plt.subplots(figsize=(8, 4))
    lengths = np.array(cal["lengths"]) * 100
    for row in cal["rows"]:
        rates = np.array([r["sweep_037"]["rates"] for r in row["runs"]])
        name = row["level"]["name"]
        label = (f"{name} ({row['level']['perturbation']['tracking_std'] * 1e3:.1f} mm noise, "
                 f"depth {row['level']['depth'] * 100:.0f} cm)"
                 + (", chosen" if name == cal["chosen"] else ""))
        line, = ax.plot(lengths, np.median(rates, axis=0), marker="o", label=label,
                        lw=2.5 if name == cal["chosen"] else 1.2)
        ax.fill_between(lengths, rates.min(axis=0), rates.max(axis=0), alpha=0.12,
                        color=line.get_color())
    lo, hi = (x * 100 for x in cal["paper"]["range_037"])
    ax.axvspan(lo - 0.5, hi + 0.5, color="grey", alpha=0.15, label="paper: valid 35-38 cm")
    ax.axhline(0.9, color="k", ls=":", lw=1, label="valid = 90 % success")
    ax.set_xlabel("string length (cm)")
    ax.set_ylabel("success rate of the 0.37 m policy")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"Calibration: the learned 0.37 m policy per level "
                 f"({len(cal['seeds'])} seeds, {cal['streams']} x {cal['draws']} draws/length)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
