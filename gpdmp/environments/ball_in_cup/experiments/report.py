"""From the per-seed results of ``paper.paper`` to the claims of Sec. IV: numbers and verdicts.

``summarize(raw)`` returns one row per claim (the paper's number, ours as median and range over
seeds, a verdict and why); ``markdown(report)`` renders the README's Results table. Verdicts
follow the rules of the preregistered protocol (``protocol.json``: count, paired, ratio, not
testable, the premise), committed before the runs they judge.
"""

from __future__ import annotations

import math
import statistics
from collections import Counter
from typing import Any

from gpdmp.environments.ball_in_cup.experiments import protocol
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


def _count_row(row, claim_id: str, claim: str, paper: str, ours: str, k: int, n: int,
               **data) -> None:
    """A row judged by the protocol's ``count`` rule: the claim holds in k of n seeds."""
    holds = protocol.claim(claim_id)["holds"]
    row(claim_id, claim, paper, ours, protocol.count_verdict(k, n),
        f"holds in {k} of {n} seeds ({holds}); count rule: >= 75 % reproduced, >= 25 % partly",
        holds_in=k, n=n, **data)


def _paired_row(row, claim_id: str, claim: str, paper: str, ours: str,
                better: list[bool | None], **data) -> None:
    """A row judged by the protocol's ``paired`` rule."""
    verdict, counts = protocol.paired_verdict(better)
    row(claim_id, claim, paper, ours, verdict,
        f"better in {counts['wins']}, worse in {counts['losses']}, tied in {counts['ties']} of "
        f"{counts['n']} (sign test p = {counts['sign_test_p']:.3g}); paired rule: >= 75 % better "
        f"and p < 0.05 reproduced, more better than worse partly", **counts, **data)


def _floor_cap(values: list[int], converged: list[bool], floor: int) -> str:
    return (f"{sum(v <= floor for v in values)} at the {floor}-rollout floor, "
            f"{sum(not c for c in converged)} at the cap")


def summarize(raw: dict) -> dict:
    """The claims of Sec. IV with the paper's numbers, ours and the protocol's verdicts."""
    seeds = raw["seeds"]
    n = len(seeds)
    cap = raw["settings"]["cap"]
    spec = protocol.load()["experiment"]
    floor = protocol.load()["calibration"]["premise"]["floor"]
    rows: list[dict] = []

    def row(claim_id: str, claim: str, paper: str, ours: str, verdict: str, why: str,
            **data) -> None:
        assert verdict in protocol.WORDS or verdict in ("met", "not met"), verdict
        rows.append({"id": claim_id, "claim": claim, "paper": paper, "ours": ours,
                     "verdict": verdict, "why": why, **data})

    # ---- the premise (Sec. IV-A) ---------------------------------------------------------
    heads = raw.get("headline_seeds", [])
    learn037 = [s["learning"]["0.37"] for s in seeds + heads]
    x037 = [r["exploration_rollouts"] for r in learn037]
    im = raw["imitation_037"]
    at_floor = sum(x <= floor for x in x037)
    prem = protocol.load()["calibration"]["premise"]
    met = (im["successes"] <= prem["imitation_success_max"] * im["draws"]
           and statistics.median(x037) >= prem["rollouts_037_median_min"]
           and at_floor <= len(x037) // 8)
    row("premise", "IV-A: the imitated demonstration misses at 0.37 m, so RL is needed",
        "imitation misses; RL needed",
        f"imitation succeeds in {im['successes']} of {im['draws']} held-out draws; learning "
        f"0.37 m: {_num_text(x037)} exploration rollouts over {len(x037)} seeds, "
        f"{_floor_cap(x037, [r['converged'] for r in learn037], floor)}",
        "met" if met else "not met", spec["premise"]["rule"], imitation=im,
        rollouts_037=x037)

    # ---- IV-B: incremental learning, Fig. 3 ---------------------------------------------
    k1 = [_stage(s, 1) for s in seeds]
    r1 = [_model(st["state"], "selected")["range"] for st in k1 if st]
    own = sum(1 for r in r1 if r and r[0] <= BASE_LENGTH <= r[1])
    row("IV-B.K1", "IV-B: the single 0.37 m policy (order 0, K = 1) re-enacts over 35-38 cm",
        "35-38 cm", _range_text(r1) + f"; valid at its own length in {own} of {n} seeds",
        "not testable here", protocol.claim("IV-B.K1")["why"], ranges=r1)
    sts2 = [_stage(s, 2) for s in seeds]
    row("IV-B.K2", "IV-B: model selection picks order 0 on both axes with K = 2",
        "order 0 (Y and Z); valid 34-38 cm",
        f"{_orders_text([st['state']['orders'] for st in sts2 if st])}; selected model valid "
        f"{_range_text([_model(st['state'], 'selected')['range'] for st in sts2 if st])}",
        "not testable here", protocol.claim("IV-B.K2")["why"])
    sts3 = [_stage(s, 3) for s in seeds]
    k3 = [st for st in sts3 if st]
    orders3 = [st["state"]["orders"] for st in k3]
    rep3 = [st["replicate_arm"]["orders"] for st in k3]
    _count_row(row, "IV-B.K3", "IV-B: model selection picks order 0 on both axes with K = 3",
               "order 0 (Y and Z)",
               f"{_orders_text(orders3)}; replicate-s arm: {_orders_text(rep3)}; selected "
               f"model valid {_range_text([_model(st['state'], 'selected')['range'] for st in k3])}"
               f"; {n - len(k3)} seeds did not reach K = 3",
               sum(o == [0, 0] for o in orders3), n, orders=orders3)
    if k3:
        zero_n = [_model(st["state"], "order_0")["n_valid"] for st in k3]
        none_better = sum(
            all(_model(st["state"], f"order_{p}") is None
                or _model(st["state"], f"order_{p}")["n_valid"] <= zero_n[i] for p in (1, 2))
            for i, st in enumerate(k3))
        _count_row(row, "IV-B.K3-higher", "IV-B: with K = 3, orders 1-2 do not extend the valid "
                   "range beyond order 0's", "orders 1-4 no better than order 0",
                   f"order 0: {_num_text(zero_n)} valid lengths; order 1: "
                   f"{_num_text([_model(st['state'], 'order_1')['n_valid'] for st in k3])}; "
                   f"order 2: {_num_text([_model(st['state'], 'order_2')['n_valid'] for st in k3])}"
                   " (orders 3-4 need J <= K: not fitted)", none_better, n)
        lwr = [_model(st["state"], "lwr") for st in k3]

        def valid_at(m: dict, x: float) -> bool:
            return x in m["lengths"] and bool(m["valid"][m["lengths"].index(x)])
        at = {x: sum(valid_at(m, x) for m in lwr) for x in (0.32, 0.37, 0.38)}
        holds = sum(valid_at(m, 0.32) and not valid_at(m, 0.37) and not valid_at(m, 0.38)
                    for m in lwr)
        _count_row(row, "IV-B.K3-lwr", "IV-B: LWR (K = 3) extrapolates to 32 cm but loses "
                   "37-38 cm", "valid at 32, not at 37-38",
                   f"LWR valid at 32 / 37 / 38 cm in {at[0.32]} / {at[0.37]} / {at[0.38]} of "
                   f"{len(k3)} seeds; range {_range_text([m['range'] for m in lwr])}",
                   holds, n, valid_at=at)

    # ---- IV-C: rollouts to convergence, Fig. 4 ------------------------------------------
    targets = sorted({t for s in seeds for t in s["speedup"]["targets"]}, key=float)
    per_target: dict[str, dict[str, dict[str, Any]]] = {}
    pairs: list[bool | None] = []
    for t in targets:
        m = _learning(seeds, t, "model")
        nn = _learning(seeds, t, "nearest")
        per_target[t] = {"model": {"exploration": m[0], "stop_test": m[1], "total": m[2],
                                   "capped": m[3]},
                         "nearest": {"exploration": nn[0], "stop_test": nn[1], "total": nn[2],
                                     "capped": nn[3]}}
        pairs += [protocol.compare(a, b, lower_is_better=True)
                  for a, b in zip(m[2], nn[2], strict=True)]
    # The headline: 0.40 m on every headline seed (full seeds' speedup runs + headline-only).
    h_rows = [s["speedup"]["targets"]["0.40"] for s in seeds if "0.40" in s["speedup"]["targets"]]
    h_rows += [h["headline"] for h in heads]
    if h_rows:
        mod = [r["model"]["exploration_rollouts"] for r in h_rows]
        near = [r["nearest"]["exploration_rollouts"] for r in h_rows]
        res = protocol.ratio_of_medians(mod, near)
        mconv = [r["model"]["converged"] for r in h_rows]
        nconv = [r["nearest"]["converged"] for r in h_rows]
        mtot = [r["model"]["total_rollouts"] for r in h_rows]
        ntot = [r["nearest"]["total_rollouts"] for r in h_rows]
        row("IV-C.040", "IV-C: learning 0.40 m from the model ({33, 34, 37}) vs from the "
            "0.37 m policy: exploration rollouts, 11 initial included",
            "18 vs 97 (5.4x)",
            f"{_num_text(mod, cap, sum(not c for c in mconv))} vs "
            f"{_num_text(near, cap, sum(not c for c in nconv))}: {res['ratio']:.2f}x (bootstrap "
            f"95 % CI {res['ci95'][0]:.2f}-{res['ci95'][1]:.2f}), model faster in {res['wins']}, "
            f"slower in {res['losses']}, tied in {res['ties']} of {res['n']} seeds (sign test "
            f"p = {res['sign_test_p']:.2g}); model: {_floor_cap(mod, mconv, floor)}; nearest: "
            f"{_floor_cap(near, nconv, floor)}; with stop-test rollouts {_num_text(mtot)} vs "
            f"{_num_text(ntot)}",
            res["verdict"], protocol.load()["rules"]["ratio"],
            **{k: v for k, v in res.items() if k != "verdict"})
    _paired_row(row, "IV-C.targets", "IV-C: incremental learning is faster at every target "
                "outside the database's range", "consistently faster (Fig. 4a)",
                f"targets {', '.join(targets)} m on {n} seeds: per target in the table below",
                pairs)

    # ---- IV-D: after adding 0.40 -------------------------------------------------------
    inc = [s["selection"]["incremental"] for s in seeds]
    non = [s["selection"]["nonincremental"] for s in seeds]
    orders = [d["orders"] for d in inc]
    rep = [d["chosen"]["modified_bic_replicates"] for d in inc]
    _count_row(row, "IV-D.orders", "IV-D: after adding 0.40 m (K = 4) the selected orders are "
               "Y 2, Z 0", "Y 2, Z 0", f"s from the linear fit: {_orders_text(orders)}; s from "
               f"replicates: {_orders_text(rep)}", sum(o == [2, 0] for o in orders), n,
               orders=orders, replicate_orders=rep)
    ranges = [d["models"]["selected"]["range"] for d in inc]
    span = [d["models"]["selected"] for d in inc]
    covers = sum(all(v for x, v in zip(m["lengths"], m["valid"], strict=True)
                     if 0.31 - 1e-9 <= x <= 0.40 + 1e-9) for m in span)
    _count_row(row, "IV-D.range", "IV-D: the model-selected model is valid over 31-40 cm",
               "31-40 cm", _range_text(ranges), covers, n)
    interp = {p: sum(bool(d["models"].get(f"order_{p}", {}).get("interpolates")) for d in inc)
              for p in range(4)}
    neither = sum(not d["models"]["order_0"]["interpolates"]
                  and not d["models"]["order_1"]["interpolates"] for d in inc)
    _count_row(row, "IV-D.interpolation", "IV-D: orders 0 and 1 do not interpolate over the "
               "database's range (33-40 cm)", "orders 0, 1 fail to interpolate",
               "interpolating in " + ", ".join(f"order {p}: {interp[p]}" for p in interp)
               + f" of {n} seeds; selected: "
               f"{sum(d['models']['selected']['interpolates'] for d in inc)}", neither, n)
    sel_n = [d["models"]["selected"]["n_valid"] for d in inc]
    lwr_n = [d["models"]["lwr"]["n_valid"] for d in inc]
    _paired_row(row, "IV-D.lwr", "IV-D: LWR generalizes worse than the selected model "
                "(incremental database)", "LWR worse (Fig. 5g)",
                f"valid lengths: selected {_num_text(sel_n)}, LWR {_num_text(lwr_n)}",
                [protocol.compare(a, b) for a, b in zip(sel_n, lwr_n, strict=True)])
    non_orders = [d["orders"] for d in non]
    _count_row(row, "IV-D.non-linear", "IV-D: on the non-incremental database selection picks "
               "the linear model", "order 1", _orders_text(non_orders) + "; replicate s: "
               + _orders_text([d["chosen"]["modified_bic_replicates"] for d in non]),
               sum(o == [1, 1] for o in non_orders), n, orders=non_orders)
    non_n = [d["models"]["selected"]["n_valid"] for d in non]
    _paired_row(row, "IV-D.non-narrower", "IV-D: the non-incremental database generalizes worse "
                "(selected model)", "narrower validity range",
                f"valid lengths: incremental {_num_text(sel_n)} vs non-incremental "
                f"{_num_text(non_n)}",
                [protocol.compare(a, b) for a, b in zip(sel_n, non_n, strict=True)])
    non_interp = {p: sum(bool(d["models"].get(f"order_{p}", {}).get("interpolates"))
                         for d in non) for p in range(4)}
    _count_row(row, "IV-D.non-interpolation", "IV-D: on the non-incremental database higher "
               "orders lose interpolation", "orders 3-4 do not interpolate",
               "interpolating in " + ", ".join(f"order {p}: {non_interp[p]}"
                                               for p in non_interp) + f" of {n} seeds",
               n - non_interp[3], n, interpolates=non_interp)
    non_lwr = [d["models"]["lwr"]["n_valid"] for d in non]
    _paired_row(row, "IV-D.non-lwr", "IV-D: on the non-incremental database LWR is worse than "
                "the selected model", "LWR worse (Fig. 6f)",
                f"valid lengths: selected {_num_text(non_n)}, LWR {_num_text(non_lwr)}",
                [protocol.compare(a, b) for a, b in zip(non_n, non_lwr, strict=True)])

    # ---- Fig. 7: extrapolation to 0.45 m ----------------------------------------------
    ext = [s["extrapolation"]["models"] for s in seeds]
    limits = seeds[0]["extrapolation"]["limits"]
    peaks = {name: {"speed": [max(e[name]["peak_speed"]) for e in ext if name in e],
                    "acceleration": [max(e[name]["peak_acceleration"]) for e in ext
                                     if name in e],
                    "within": sum(e[name]["within_limits"] for e in ext if name in e),
                    "success": [e[name]["success_rate_045"] for e in ext if name in e]}
             for name in ("order_4", "order_3", "selected", "lwr", "optimal_040")}
    _count_row(row, "Fig7.order4", "Fig. 7: at 0.45 m the 4th-order model gives an unsafe "
               "trajectory (beyond the speed or acceleration limit)", "4th order unsafe",
               "peak acceleration (m/s^2): " + ", ".join(f"{k} {_num_text(v['acceleration'])}"
                                                for k, v in peaks.items())
               + f"; within {limits['speed']} m/s and {limits['acceleration']} m/s^2: "
               + ", ".join(f"{k} {v['within']}/{n}" for k, v in peaks.items()),
               n - peaks["order_4"]["within"], n, peaks=peaks)
    valid_rate = spec["valid_rate"]
    ok45 = sum(x >= valid_rate for x in peaks["selected"]["success"])
    _count_row(row, "Fig7.extrapolates", "Fig. 7: the selected model extrapolates to 45 cm",
               "selected model's trajectory succeeds at 45 cm",
               "held-out success at 45 cm (%): " + ", ".join(
                   f"{k} {_num_text([100 * x for x in v['success']])}"
                   for k, v in peaks.items()), ok45, n)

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
    """The calibration table: every level tried, the premise and both baseline figures."""
    prem = cal["premise"]
    lines = [f"Calibration (protocol {cal['protocol']['name']}, commit "
             f"{(cal['protocol']['commit'] or '?')[:7]}; seeds {cal['seeds'][0]}-"
             f"{cal['seeds'][-1]}, cap {cal['cap']}; calibration draws only: imitation on "
             f"{cal['imitation_draws']}, validity on {cal['streams']} x {cal['draws']} per "
             f"length; paper: imitation misses, 0.37 m policy valid "
             f"{_cm(cal['paper']['range_037'][0])}-{_cm(cal['paper']['range_037'][1])} cm, "
             f"0.40 m from it in {cal['paper']['rollouts_040']} rollouts). Premise: imitation "
             f"success <= {prem['imitation_success_max']:.0%}, learning 0.37 m median >= "
             f"{prem['rollouts_037_median_min']} with <= {prem['at_floor_max']} seed at the "
             f"{prem['floor']}-rollout floor. Choice rule: {' '.join(cal['rule'].split())}", "",
             "| level | cup half-width / depth (m) | tracking noise (mm) | imitation success "
             "at 0.37 | learning 0.37: exploration (stop test) | at floor | premise | 0.37 m "
             "policy valid | 0.40 m from it: exploration (stop test) | converged | score |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in cal["rows"]:
        lv = row["level"]
        p = lv["perturbation"]
        runs = row["runs"]
        im = row["imitation"]
        name = f"**{lv['name']}** (chosen)" if lv["name"] == cal["chosen"] else lv["name"]
        x037 = [r["learn_037"]["exploration_rollouts"] for r in runs]
        lines.append(
            f"| {name} | {lv['half_width']} / {lv['depth']} | {p['tracking_std'] * 1e3:.1f} | "
            f"{im['successes']}/{im['draws']} | {_num_text(x037)} "
            f"({_num_text([r['learn_037']['stop_test_rollouts'] for r in runs])}) | "
            f"{row['premise']['at_floor']}/{len(runs)} | "
            f"{'met' if row['premise']['met'] else 'not met'} | "
            f"{_range_text([r['range_037'] for r in runs])} | "
            f"{_num_text([r['learn_040_from_037']['exploration_rollouts'] for r in runs])} "
            f"({_num_text([r['learn_040_from_037']['stop_test_rollouts'] for r in runs])}) | "
            f"{row['converged_040']}/{len(runs)} | {row['score']:.4f} |")
    return "\n".join(lines)
