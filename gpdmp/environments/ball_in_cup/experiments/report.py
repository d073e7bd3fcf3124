"""From the per-seed results of ``paper.paper`` to the claims of Sec. IV: numbers and verdicts.

``summarize(raw)`` returns one row per claim (the paper's number, ours as median and range over
seeds, a verdict and why); ``markdown(report)`` renders the README's Results table. Verdicts
follow fixed rules written beside each claim below, never the other way round.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

from gpdmp.environments.ball_in_cup.experiments.common import stats

PAPER_FIGURES = {"fig3": "fig3_incremental_validity.png", "fig4": "fig4_learning.png",
                 "fig5": "fig5_selection_incremental.png",
                 "fig6": "fig6_selection_nonincremental.png",
                 "fig7": "fig7_extrapolation.png"}


def _stage(seed: dict, k: int) -> dict | None:
    for st in seed["incremental"]["stages"]:
        if "state" in st and st["state"]["K"] == k:
            return st
    return None


BASE_LENGTH = 0.37


def _median_range(ranges: list) -> tuple[float, float] | None:
    got = [r for r in ranges if r]
    if not got:
        return None
    return stats([r[0] for r in got])["median"], stats([r[1] for r in got])["median"]


def _cm(x: float | None) -> str:
    return "-" if x is None else f"{x * 100:.0f}"


def _range_text(ranges: list) -> str:
    """'36-38 (36-37 .. 38-39), 1 of 5 none' style: median ends and their ranges in cm."""
    got = [r for r in ranges if r]
    none = len(ranges) - len(got)
    if not got:
        return f"no valid length ({none} of {len(ranges)})"
    lo, hi = stats([r[0] for r in got]), stats([r[1] for r in got])
    text = (f"{_cm(lo['median'])}-{_cm(hi['median'])} cm (lo {_cm(lo['min'])}-{_cm(lo['max'])},"
            f" hi {_cm(hi['min'])}-{_cm(hi['max'])})")
    return text + (f"; none in {none} of {len(ranges)}" if none else "")


def _num_text(values: list[float], cap: int | None = None, capped: int = 0) -> str:
    s = stats(values)
    if not s.get("n"):
        return "-"
    text = f"{s['median']:.0f} ({s['min']:.0f}-{s['max']:.0f})"
    if capped:
        text += f", {capped} at the cap (>= {cap})"
    return text


def _orders_text(orders: list) -> str:
    c = Counter(tuple(o) for o in orders if o is not None)
    return ", ".join(f"Y {o[0]} Z {o[1]}: {n}" for o, n in c.most_common())


def _model(state: dict, name: str) -> Any:
    # Any: the model's JSON object, or None if the run did not judge it (most callers index it)
    return state["models"].get(name)


def _learning(seeds: list[dict], target: str, method: str) -> tuple[list, list, list, int]:
    rows = [s["speedup"]["targets"][target][method] for s in seeds
            if target in s["speedup"]["targets"]]
    explore = [r["exploration_rollouts"] for r in rows]
    stop = [r["stop_test_rollouts"] for r in rows]
    total = [r["total_rollouts"] for r in rows]
    capped = sum(not r["converged"] for r in rows)
    return explore, stop, total, capped


def summarize(raw: dict) -> dict:
    """The claims of Sec. IV with the paper's numbers, ours and verdicts (a plain dict)."""
    seeds = raw["seeds"]
    n = len(seeds)
    cap = raw["settings"]["cap"]
    rows: list[dict] = []

    def row(claim: str, paper: str, ours: str, verdict: str, why: str, **data) -> None:
        rows.append({"claim": claim, "paper": paper, "ours": ours, "verdict": verdict,
                     "why": why, **data})

    # ---- IV-B: incremental learning, Fig. 3 ---------------------------------------------
    k1 = [_stage(s, 1) for s in seeds]
    r1 = [_model(st["state"], "selected")["range"] for st in k1 if st]
    med = _median_range(r1)
    own = sum(1 for r in r1 if r and r[0] <= BASE_LENGTH <= r[1])
    close = med is not None and abs(med[0] - 0.35) <= 0.011 and abs(med[1] - 0.38) <= 0.011
    row("IV-B: the single 0.37 m policy (order 0, K = 1) re-enacts over 35-38 cm",
        "35-38 cm", _range_text(r1),
        "reproduced" if close else "partly" if own > n / 2 else "not",
        f"valid at its own length in {own} of {n} seeds; reproduced = median ends within 1 cm "
        "of 35 and 38 (the calibration's target, so not an independent test)", ranges=r1)
    for k, paper_range in ((2, "34-38 cm"), (3, "not stated (Fig. 3c)")):
        sts = [_stage(s, k) for s in seeds]
        orders = [st["state"]["orders"] for st in sts if st]
        zero = sum(o == [0, 0] for o in orders)
        rng = [_model(st["state"], "selected")["range"] for st in sts if st]
        verdict = "reproduced" if zero == len(orders) and orders else (
            "partly" if zero else "not")
        extra = ""
        if k == 3:
            rep = [st["replicate_arm"]["orders"] for st in sts if st]
            extra = f"; replicate-s arm: {_orders_text(rep)}"
        row(f"IV-B: model selection picks order 0 on both axes with K = {k}",
            f"order 0 (Y and Z); valid {paper_range}",
            f"{_orders_text(orders)}{extra}; selected model valid {_range_text(rng)}",
            verdict, f"order 0 on both axes in {zero} of {len(orders)} seeds"
            + (" (with K = 2 only order 0 is admissible: J <= K - 1)" if k == 2 else
               "; see the K = 3 note: with s from the linear fit its cost is 3 + 2 ln 3 for "
               "any data"), orders=orders, ranges=rng)
    # Higher orders and LWR at K = 3.
    k3 = [st for st in (_stage(s, 3) for s in seeds) if st]
    if k3:
        zero_n = [_model(st["state"], "order_0")["n_valid"] for st in k3]
        better = {p: sum(_model(st["state"], f"order_{p}")["n_valid"] > zero_n[i]
                         for i, st in enumerate(k3) if _model(st["state"], f"order_{p}"))
                  for p in (1, 2)}
        row("IV-B: with K = 3, higher orders do not extend the valid range beyond order 0's "
            "(the paper's selected model)", "orders 1-4 no better than order 0",
            f"seeds where order 1 / order 2 has more valid lengths than order 0: "
            f"{better[1]} / {better[2]} of {len(k3)} (order 0: {_num_text(zero_n)} valid "
            f"lengths; orders 3-4 need J <= K: not fitted)",
            "reproduced" if not any(better.values()) else "partly" if max(better.values())
            <= len(k3) / 2 else "not",
            "counted per seed on the held-out sweep; more than half the seeds = not", better=better)
        lwr = [_model(st["state"], "lwr") for st in k3]
        at = {x: sum(m["valid"][m["lengths"].index(x)] for m in lwr if x in m["lengths"])
              for x in (0.32, 0.37, 0.38)}
        row("IV-B: LWR (K = 3) extrapolates to 32 cm but loses 37-38 cm",
            "valid at 32, not at 37-38",
            f"LWR valid at 32 / 37 / 38 cm in {at[0.32]} / {at[0.37]} / {at[0.38]} of "
            f"{len(k3)} seeds; range {_range_text([m['range'] for m in lwr])}",
            "reproduced" if at[0.32] > len(k3) / 2 and at[0.37] < len(k3) / 2 else "not",
            "majority of seeds decides", valid_at=at)

    # ---- IV-C: rollouts to convergence, Fig. 4 ------------------------------------------
    targets = sorted({t for s in seeds for t in s["speedup"]["targets"]}, key=float)
    per_target: dict[str, dict[str, dict[str, Any]]] = {}
    wins = total_pairs = 0
    for t in targets:
        m = _learning(seeds, t, "model")
        nn = _learning(seeds, t, "nearest")
        per_target[t] = {"model": {"exploration": m[0], "stop_test": m[1], "total": m[2],
                                   "capped": m[3]},
                         "nearest": {"exploration": nn[0], "stop_test": nn[1], "total": nn[2],
                                     "capped": nn[3]}}
        for a, b in zip(m[2], nn[2], strict=True):
            total_pairs += 1
            wins += a < b
    if "0.40" in per_target:
        mod, near = per_target["0.40"]["model"], per_target["0.40"]["nearest"]
        ratio = (stats(near["exploration"])["median"]
                 / max(1.0, stats(mod["exploration"])["median"]))
        row("IV-C: learning 0.40 m from the model ({33, 34, 37}) vs from the 0.37 m policy: "
            "exploration rollouts, 11 initial included",
            "18 vs 97 (5.4x)",
            f"{_num_text(mod['exploration'], cap, mod['capped'])} vs "
            f"{_num_text(near['exploration'], cap, near['capped'])} ({ratio:.1f}x); with "
            f"stop-test rollouts: {_num_text(mod['total'])} vs {_num_text(near['total'])}",
            "reproduced" if ratio >= 3 else "partly" if ratio > 1.2 else "not",
            "verdict on the ratio of medians (>= 3x reproduced, > 1.2x partly); the paper's "
            "absolute 97 is the calibration target",
            ratio=ratio)
    row("IV-C: incremental learning is faster at every target outside the database's range",
        "consistently faster (Fig. 4a)",
        f"model start needed fewer rollouts (exploration + stop test) in {wins} of "
        f"{total_pairs} (seed, target) pairs; per target in the report",
        "reproduced" if total_pairs and wins >= 0.8 * total_pairs else
        "partly" if wins > total_pairs / 2 else "not",
        ">= 80 % of pairs reproduced, > 50 % partly", wins=wins, pairs=total_pairs)

    # ---- IV-D: after adding 0.40 -------------------------------------------------------
    inc = [s["selection"]["incremental"] for s in seeds]
    non = [s["selection"]["nonincremental"] for s in seeds]
    orders = [d["orders"] for d in inc]
    y2z0 = sum(o == [2, 0] for o in orders)
    rep = [d["chosen"]["modified_bic_replicates"] for d in inc]
    row("IV-D: after adding 0.40 m (K = 4) the selected orders are Y 2, Z 0",
        "Y 2, Z 0",
        f"s from the linear fit: {_orders_text(orders)}; s from replicates: {_orders_text(rep)}",
        "reproduced" if y2z0 > n / 2 else "partly" if y2z0 or any(o[0] == 2 for o in orders)
        else "not", f"Y 2 Z 0 in {y2z0} of {n} seeds; Y 2 in "
        f"{sum(o[0] == 2 for o in orders)}, Z 0 in {sum(o[1] == 0 for o in orders)} (s from "
        f"the linear fit); partly = the Y axis alone matches", orders=orders,
        replicate_orders=rep)
    row("IV-D: the model-selected model is valid over 31-40 cm",
        "31-40 cm", _range_text([d["models"]["selected"]["range"] for d in inc]),
        *_span_verdict([d["models"]["selected"]["range"] for d in inc], 0.31, 0.40))
    interp = {p: sum(bool(d["models"].get(f"order_{p}", {}).get("interpolates")) for d in inc)
              for p in range(4)}
    row("IV-D: orders 0 and 1 do not interpolate over the database's range (33-40 cm)",
        "orders 0, 1 fail to interpolate; order 2 matches selection; 3-4 no gain",
        "interpolating in " + ", ".join(f"order {p}: {interp[p]}" for p in interp)
        + f" of {n} seeds (order 4 needs K >= 5); selected: "
        f"{sum(d['models']['selected']['interpolates'] for d in inc)}",
        "reproduced" if interp[0] + interp[1] == 0 else "partly" if min(interp[0], interp[1])
        < n else "not", "interpolates = valid at every grid length between the shortest and "
        "longest stored length", interpolates=interp)
    sel_n = [d["models"]["selected"]["n_valid"] for d in inc]
    lwr_n = [d["models"]["lwr"]["n_valid"] for d in inc]
    lwr_worse = sum(a > b for a, b in zip(sel_n, lwr_n, strict=True))
    row("IV-D: LWR generalizes worse than the selected model (incremental database)",
        "LWR worse (Fig. 5g)",
        f"valid lengths: selected {_num_text(sel_n)}, LWR {_num_text(lwr_n)}; selected more in "
        f"{lwr_worse} of {n} seeds", _majority(lwr_worse, n), "majority of seeds decides")
    non_orders = [d["orders"] for d in non]
    lin = sum(o == [1, 1] for o in non_orders)
    row("IV-D: on the non-incremental database selection picks the linear model",
        "order 1", _orders_text(non_orders) + "; replicate s: "
        + _orders_text([d["chosen"]["modified_bic_replicates"] for d in non]),
        "reproduced" if lin == n else "partly" if lin else "not",
        f"Y 1 Z 1 in {lin} of {n} seeds", orders=non_orders)
    non_n = [d["models"]["selected"]["n_valid"] for d in non]
    narrower = sum(a < b for a, b in zip(non_n, sel_n, strict=True))
    row("IV-D: the non-incremental database generalizes worse (selected model)",
        "narrower validity range",
        f"valid lengths: non-incremental {_num_text(non_n)} vs incremental "
        f"{_num_text(sel_n)}; fewer in {narrower} of {n} seeds", _majority(narrower, n),
        "majority of seeds decides")
    non_interp = {p: sum(bool(d["models"].get(f"order_{p}", {}).get("interpolates"))
                         for d in non) for p in range(4)}
    row("IV-D: on the non-incremental database higher orders lose interpolation",
        "orders 3-4 do not interpolate",
        "interpolating in " + ", ".join(f"order {p}: {non_interp[p]}" for p in non_interp)
        + f" of {n} seeds", "reproduced" if non_interp[3] == 0 else
        "partly" if non_interp[3] < n else "not", "order 3 (the highest with J <= K = 4)",
        interpolates=non_interp)
    non_lwr = [d["models"]["lwr"]["n_valid"] for d in non]
    w = sum(a > b for a, b in zip(non_n, non_lwr, strict=True))
    row("IV-D: on the non-incremental database LWR is worse than the selected model",
        "LWR worse (Fig. 6f)", f"valid lengths: selected {_num_text(non_n)}, LWR "
        f"{_num_text(non_lwr)}; selected more in {w} of {n} seeds", _majority(w, n),
        "majority of seeds decides")

    # ---- Fig. 7: extrapolation to 0.45 m ----------------------------------------------
    ext = [s["extrapolation"]["models"] for s in seeds]
    limits = seeds[0]["extrapolation"]["limits"]
    peaks = {name: {"speed": [max(e[name]["peak_speed"]) for e in ext if name in e],
                    "acceleration": [max(e[name]["peak_acceleration"]) for e in ext
                                     if name in e],
                    "within": sum(e[name]["within_limits"] for e in ext if name in e),
                    "success": [e[name]["success_rate_045"] for e in ext if name in e]}
             for name in ("order_4", "order_3", "selected", "lwr", "optimal_040")}
    o4 = peaks["order_4"]
    worse_045 = sum(e["order_4"]["success_rate_045"] < e["selected"]["success_rate_045"]
                    for e in ext)
    row("Fig. 7: at 0.45 m the 4th-order model gives a bad, unsafe trajectory (too high "
        "acceleration); LWR too high acceleration at the start",
        "4th order unsafe; LWR high initial acceleration",
        "peak acceleration (m/s^2): " + ", ".join(f"{k} {_num_text(v['acceleration'])}"
                                       for k, v in peaks.items())
        + f"; within {limits['speed']} m/s and {limits['acceleration']} m/s^2: "
        + ", ".join(f"{k} {v['within']}/{n}" for k, v in peaks.items())
        + "; held-out success at 45 cm (%): "
        + ", ".join(f"{k} {_num_text([100 * x for x in v['success']])}"
                    for k, v in peaks.items()),
        "reproduced" if o4["within"] < n / 2 else "partly" if worse_045 > n / 2 else "not",
        f"order 4 is fitted to K = 4 primitives (minimum-norm least squares, J = 5 > K); "
        f"reproduced = beyond the limits in most seeds (ours, the paper states none), partly = "
        f"within them but less successful at 45 cm than the selected model ({worse_045} of "
        f"{n} seeds)", peaks=peaks)

    # ---- criteria and the K = 3 fact -----------------------------------------------------
    criteria = {}
    dbs: list[Any]
    for label, dbs in (("incremental K=3", [(_stage(s, 3) or {}).get("state") for s in seeds]),
                       ("incremental K=4", inc), ("nonincremental K=4", non)):
        dbs = [d for d in dbs if d]
        criteria[label] = {c: {"orders": _orders_text([d["chosen"][c] for d in dbs]),
                               "range": _range_text([d["criteria"][c]["range"] for d in dbs])}
                           for c in dbs[0]["chosen"]} if dbs else {}
    k3_linear = [[col.get("1") for col in st["state"]["table"]["modified_bic"]]
                 for st in (_stage(s, 3) for s in seeds) if st]
    # Order 0 beats the linear fit at K = 3 iff RSS_0 / RSS_1 < 1 + ln 3 / 3: B_0 = RSS_0 / s +
    # ln 3 with s = RSS_1 / 3, so RSS_0 / RSS_1 = (B_0 - ln 3) / 3.
    k3_ratio = [[(col["0"] - math.log(3)) / 3 for col in st["state"]["table"]["modified_bic"]]
                for st in (_stage(s, 3) for s in seeds) if st]
    return {"rows": rows, "per_target": per_target, "criteria": criteria,
            "k3_linear_cost": {"expected": [3 + 2 * math.log(3)] * 2,
                               "measured": k3_linear,
                               "rss0_over_rss1": k3_ratio,
                               "order0_wins_below": 1 + math.log(3) / 3},
            "n_seeds": n, "cap": cap}


def _span_verdict(ranges: list, lo: float, hi: float) -> tuple[str, str]:
    got = [r for r in ranges if r]
    full = sum(r[0] <= lo + 1e-9 and r[1] >= hi - 1e-9 for r in got)
    half = sum(min(r[1], hi) - max(r[0], lo) >= (hi - lo) / 2 for r in got)
    if full > len(ranges) / 2:
        return "reproduced", f"covers {lo * 100:.0f}-{hi * 100:.0f} cm in {full} of " \
                             f"{len(ranges)} seeds"
    return ("partly" if half > len(ranges) / 2 else "not",
            f"covers {lo * 100:.0f}-{hi * 100:.0f} cm in {full} of {len(ranges)} seeds, at "
            f"least half of it in {half}")


def _majority(k: int, n: int) -> str:
    return "reproduced" if k > n / 2 else "partly" if k > 0 else "not"


def markdown(report: dict, figures: str = "benchmarks/results/paper") -> str:
    """The README's Results table and the per-target rollout table."""
    lines = ["| claim (Sec. IV) | paper | ours (median, range over seeds) | verdict | why |",
             "|---|---|---|---|---|"]
    for r in report["rows"]:
        lines.append(f"| {r['claim']} | {r['paper']} | {r['ours']} | **{r['verdict']}** | "
                     f"{r['why']} |")
    lines += ["", "Rollouts to convergence per target (median (range) over seeds; exploration "
              "includes PoWER's 11 initial rollouts; stop test = the stopping rule's rollouts; "
              f"cap {report['cap']} exploration rollouts):", "",
              "| target (m) | model: exploration | model: stop test | nearest: exploration | "
              "nearest: stop test |", "|---|---|---|---|---|"]
    for t, d in report["per_target"].items():
        m, nn = d["model"], d["nearest"]
        lines.append(f"| {t} | {_num_text(m['exploration'], report['cap'], m['capped'])} | "
                     f"{_num_text(m['stop_test'])} | "
                     f"{_num_text(nn['exploration'], report['cap'], nn['capped'])} | "
                     f"{_num_text(nn['stop_test'])} |")
    lines += ["", "Orders each criterion picks (count of seeds) and the validity range of that "
              "model:", "", "| database | criterion | orders | validity range |",
              "|---|---|---|---|"]
    for db, crit in report["criteria"].items():
        for c, v in crit.items():
            lines.append(f"| {db} | {c} | {v['orders']} | {v['range']} |")
    lines += ["", "Figures: " + ", ".join(f"[{k}]({figures}/{v})"
                                         for k, v in PAPER_FIGURES.items())]
    return "\n".join(lines)


def calibration_markdown(cal: dict) -> str:
    """The calibration table: every level tried, both baseline figures over the seeds."""
    lines = [f"Calibration (seeds {cal['seeds']}, cap {cal['cap']}; held-out {cal['streams']} "
             f"streams x {cal['draws']} draws per length; paper: 0.37 m policy valid "
             f"{_cm(cal['paper']['range_037'][0])}-{_cm(cal['paper']['range_037'][1])} cm, "
             f"0.40 m from it in {cal['paper']['rollouts_040']} rollouts). Choice rule: "
             f"{' '.join(cal['rule'].split())}", "",
             "| level | cup half-width / depth (m) | tracking noise (mm) | string jitter (mm) | "
             "0.37 m policy valid | its success at 0.37 | 0.40 m from it: exploration | "
             "stop test | converged | score |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in cal["rows"]:
        lv = row["level"]
        p = lv["perturbation"]
        runs = row["runs"]
        rate = stats([r["sweep_037"]["rates"][cal["lengths"].index(0.37)] for r in runs])
        name = f"**{lv['name']}** (chosen)" if lv["name"] == cal["chosen"] else lv["name"]
        lines.append(
            f"| {name} | {lv['half_width']} / {lv['depth']} | {p['tracking_std'] * 1e3:.1f} | "
            f"+-{p['length_jitter'] * 1e3:.0f} | {_range_text([r['range_037'] for r in runs])} "
            f"| {rate['median']:.0%} | "
            f"{_num_text([r['learn_040_from_037']['exploration_rollouts'] for r in runs])} | "
            f"{_num_text([r['learn_040_from_037']['stop_test_rollouts'] for r in runs])} | "
            f"{row['converged_040']}/{len(runs)} | {row['score']:.4f} |")
    return "\n".join(lines)
