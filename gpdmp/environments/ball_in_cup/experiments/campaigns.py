"""``gpdmp-worker experiment campaigns --out DIR [--quick] [--seeds 0-7]``: do the campaign plans
of ``gpdmp.campaign`` differ in the robot trials they need to cover 0.30-0.45 m? (issue 17)

In one process, per seed and plan (fixed = the paper's sequence extended to the range, grid,
random, active), a campaign runs the planner's loop (``gpdmp.campaign.next_steps``, one job at a
time) on the MuJoCo ball-in-cup at the default level: a learn step runs PoWER as the worker's
learn jobs do (``gpdmp.worker.learn.learn``; from the imitated demonstration first, then from
the global model's prediction) and stores the primitive if it converged (a new model version,
refitted with the skill's selection settings as the service does); a validate step rolls the
version's predictions out at every candidate on held-out draws no learner uses. No HTTP: the
service's side of the loop is another module's. Every rollout a robot would run is counted
(exploration, stop tests, validation). All numbers come from the preregistered protocol
``campaigns_protocol.json`` (committed before any campaign ran).

Writes ``DIR/campaigns.json`` (settings, protocol record, every campaign's steps and curves, the
summary), ``DIR/results.md`` (medians, bootstrap intervals, per-seed pairs, the verdicts) and
``DIR/coverage.png`` (coverage against trials per plan). A progress line per step goes to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gpdmp import campaign as core

if TYPE_CHECKING:
    from gpdmp.model import PolynomialModel

PROTOCOL = Path(__file__).with_name("campaigns_protocol.json")
EXIT_BAD_INPUT = 2
ANCHOR = 0.37           # the demonstration's task (m)
PAPER_SEQUENCE = (0.37, 0.34, 0.33, 0.40)
BOOTSTRAP_SEED, BOOTSTRAP_RESAMPLES = 20261217, 10000


@functools.cache
def load_protocol() -> dict[str, Any]:
    return json.loads(PROTOCOL.read_text())


def protocol_record() -> dict[str, Any]:
    """The protocol's path, name, sha256 and the commit that added it (None outside git)."""
    commit = None
    try:
        out = subprocess.run(["git", "log", "--diff-filter=A", "--format=%H", "--",
                              PROTOCOL.name], capture_output=True, text=True,
                             cwd=PROTOCOL.parent, check=True)
        commit = out.stdout.split()[-1] if out.stdout.split() else None
    except (OSError, subprocess.CalledProcessError):
        pass
    return {"path": f"gpdmp/environments/ball_in_cup/experiments/{PROTOCOL.name}",
            "name": load_protocol()["name"],
            "sha256": hashlib.sha256(PROTOCOL.read_bytes()).hexdigest(), "commit": commit}


@dataclasses.dataclass(frozen=True)
class Settings:
    """One run; the full run's values are the protocol's. ``quick`` is a smoke run."""

    seeds: tuple[int, ...]
    plans: tuple[str, ...]
    lo: float
    hi: float
    budget: int
    cap: int
    n_candidates: int
    draws: int
    thresholds: tuple[float, float]   # primary, secondary
    quick: bool = False

    @classmethod
    def make(cls, *, quick: bool = False, seeds: Sequence[int] | None = None) -> Settings:
        p = load_protocol()
        (lo, hi), = p["range"].values()
        base = cls(seeds=tuple(p["seeds"]), plans=tuple(p["plans"]), lo=lo, hi=hi,
                   budget=p["budget"], cap=p["cap"], n_candidates=p["candidates_per_axis"],
                   draws=p["validation"]["draws"],
                   thresholds=(p["threshold"]["primary"], p["threshold"]["secondary"]))
        if quick:
            base = dataclasses.replace(base, seeds=(0, 1), budget=400, cap=100, quick=True)
        if seeds is not None:
            base = dataclasses.replace(base, seeds=tuple(seeds))
        return base

    @property
    def task_range(self) -> dict[str, tuple[float, float]]:
        return {"length": (self.lo, self.hi)}

    @property
    def validation_cost(self) -> int:
        return self.n_candidates * self.draws


def fixed_tasks(settings: Settings) -> list[dict[str, float]]:
    """The paper's sequence extended to the range: then, among the candidates, the one farthest
    from every task so far (ties: the shorter), until every candidate is near one."""
    tasks = [{"length": x} for x in PAPER_SEQUENCE]
    cands = [c["length"] for c in core.candidates(settings.task_range, settings.n_candidates)]
    while True:
        seen = np.array([t["length"] for t in tasks])
        dist = np.array([np.min(np.abs(seen - x)) for x in cands])
        k = int(np.argmax(np.round(dist, 9)))  # ties: the first, the shorter
        if dist[k] < 1e-9:
            return tasks
        tasks.append({"length": cands[k]})


def plan_tasks(plan: str, settings: Settings) -> list[dict[str, float]]:
    if plan == "fixed":
        return fixed_tasks(settings)
    if plan == "grid":
        return core.grid_tasks(settings.task_range, settings.budget, cost=50.0,
                               validation_cost=settings.validation_cost)
    return []


class _Skill:
    """The skill's model as the service keeps it: stored primitives, refit on each insert."""

    def __init__(self, config, settings: Settings) -> None:
        from gpdmp import assets
        from gpdmp.selection import SelectionSettings

        spec = json.loads(assets.path("skills", "ball-in-cup.json").read_text())
        self.selection = SelectionSettings.from_dict(spec["selection"])
        self.domain = np.array([[settings.lo, settings.hi]])
        self.config = config
        self.tasks: list[dict[str, float]] = []
        self.weights: list[np.ndarray] = []
        self.model: PolynomialModel | None = None
        self.orders: tuple[int, ...] | None = None

    def add(self, task: dict[str, float], weights: np.ndarray) -> None:
        from gpdmp.selection import fit_global_model

        self.tasks.append(dict(task))
        self.weights.append(np.asarray(weights, float))
        x = np.array([[t["length"]] for t in self.tasks])
        self.model, sel = fit_global_model(x, np.stack(self.weights), self.selection,
                                           domain=self.domain)
        self.orders = tuple(sel.orders)

    def predict(self, tasks: Sequence[dict[str, float]]) -> np.ndarray:
        """[M, D, N] predicted weights."""
        assert self.model is not None
        return self.model.predict(np.array([[t["length"]] for t in tasks]))

    def variance(self, cands: Sequence[dict[str, float]]) -> np.ndarray:
        assert self.model is not None
        return core.model_variance(self.model, self.tasks, np.stack(self.weights), cands)


def _fraction(cov: dict | None, cands: Sequence[dict[str, float]]) -> float:
    """Candidates inside the coverage run / M."""
    if cov is None:
        return 0.0
    lo, hi = cov["length"]
    return sum(lo - 1e-9 <= c["length"] <= hi + 1e-9 for c in cands) / len(cands)


def run_campaign(plan: str, seed: int, settings: Settings, env, demo,
                 progress: Callable[[str], None] = print) -> dict[str, Any]:
    """One campaign; its steps (kind, task, score, reason, rollouts by kind, coverage after it),
    the rollouts by kind and the coverage curve [(total rollouts, fraction at each threshold)]."""
    from gpdmp.dmp import DMP
    from gpdmp.environments.ball_in_cup.environment import STREAMS
    from gpdmp.worker.learn import learn

    t0 = time.perf_counter()
    primary, secondary = settings.thresholds
    cands = core.candidates(settings.task_range, settings.n_candidates)
    state = core.CampaignState(settings.task_range, tasks=plan_tasks(plan, settings),
                               anchors=[{"length": ANCHOR}], budget=settings.budget,
                               n_per_axis=settings.n_candidates, threshold=primary)
    skill = _Skill(demo.config, settings)
    rng = np.random.default_rng(seed)
    spent = {"exploration": 0, "stop_test": 0, "validation": 0}
    steps: list[dict[str, Any]] = []
    curve: list[list[float]] = []
    covered_at: dict[str, int | None] = {str(primary): None, str(secondary): None}
    n_learn = 0
    stream = STREAMS.heldout(100 + seed)
    while True:
        todo = core.next_steps(plan, state, 1, rng)
        if not todo:
            break
        step = todo[0]
        row: dict[str, Any] = {"kind": step.kind, "task": step.task, "score": step.score,
                               "reason": step.reason}
        if step.kind == "validate":
            preds = skill.predict(cands)
            succ = [int(env.heldout_successes(demo.config, w, c["length"], 1, settings.draws,
                                              lambda _k: stream).sum())
                    for c, w in zip(cands, preds, strict=True)]
            trials = [settings.draws] * len(cands)
            state.evaluation = core.Evaluation(int(state.model_version or 0), cands, succ, trials)
            spent["validation"] += settings.validation_cost
            row.update(version=state.model_version, successes=succ,
                       rollouts={"validation": settings.validation_cost})
        else:
            assert step.task is not None
            start = demo if skill.model is None else DMP(demo.config, skill.predict([step.task])[0])
            out = learn(env, start, step.task, seed=1000 * seed + n_learn,
                        max_rollouts=settings.cap)
            n_learn += 1
            spent["exploration"] += out.rollouts
            spent["stop_test"] += out.check_rollouts
            state.learned.append(core.LearnedTask(dict(step.task), out.total_rollouts))
            if out.converged:
                skill.add(step.task, out.weights)
                state.model_version = len(skill.tasks)
                state.variance = skill.variance(cands)
            row.update(converged=out.converged, orders=skill.orders,
                       rollouts={"exploration": out.rollouts, "stop_test": out.check_rollouts})
        total = sum(spent.values())
        state.spent = total
        row["total_rollouts"] = total
        if step.kind == "validate":
            ev = state.evaluation
            assert ev is not None
            cov = {str(th): core.coverage(ev.tasks, ev.successes, ev.trials, th)
                   for th in settings.thresholds}
            row["coverage"] = cov
            curve.append([total] + [_fraction(cov[str(th)], cands) for th in settings.thresholds])
            for th in settings.thresholds:
                if covered_at[str(th)] is None and core.covers(cov[str(th)], settings.task_range):
                    covered_at[str(th)] = total
        steps.append(row)
        last = curve[-1][1:] if curve else [0.0, 0.0]
        where = "" if step.task is None else f" at {step.task['length']:.3f} m"
        progress(f"campaigns: seed {seed} {plan}: step {len(steps)} {step.kind}{where}; "
                 f"rollouts {total}/{settings.budget} (exploration {spent['exploration']}, "
                 f"stop test {spent['stop_test']}, validation {spent['validation']}); coverage "
                 f"{last[0]:.2f} at {primary:g}, {last[1]:.2f} at {secondary:g}")
    # finished() is None when the plan had no task left before the budget ran out
    status = core.finished(state) or "plan ended"
    return {"plan": plan, "seed": seed, "status": status,
            "rollouts": {**spent, "total": sum(spent.values())}, "steps": steps,
            "curve": curve, "trials_to_cover": covered_at,
            "coverage_per_trial": {str(th): coverage_per_trial(curve, i + 1, settings.budget)
                                   for i, th in enumerate(settings.thresholds)},
            "learned": len(skill.tasks), "learn_runs": n_learn,
            "wall_s": round(time.perf_counter() - t0, 2)}


def coverage_per_trial(curve: Sequence[Sequence[float]], column: int, budget: int) -> float:
    """(1/B) integral over [0, B] of the step function: the coverage fraction of the latest
    validation ended by trial t (0 before the first; the last held to B)."""
    area, t_prev, f_prev = 0.0, 0.0, 0.0
    for point in curve:
        t = min(float(point[0]), float(budget))
        area += f_prev * (t - t_prev)
        t_prev, f_prev = t, float(point[column])
        if t >= budget:
            break
    area += f_prev * (budget - t_prev)
    return area / budget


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


def summarize(runs: Sequence[dict], settings: Settings) -> dict[str, Any]:
    """Medians per plan, per-seed pairs against fixed and the verdicts (primary, secondary)."""
    by = {p: sorted((r for r in runs if r["plan"] == p), key=lambda r: r["seed"])
          for p in settings.plans}
    out: dict[str, Any] = {"plans": {}, "against_fixed": {}}
    for p, rs in by.items():
        out["plans"][p] = {
            str(th): {"covered": sum(r["trials_to_cover"][str(th)] is not None for r in rs),
                      "trials_to_cover": median_ci([r["trials_to_cover"][str(th)] for r in rs
                                                    if r["trials_to_cover"][str(th)] is not None]),
                      "coverage_per_trial": median_ci([r["coverage_per_trial"][str(th)]
                                                       for r in rs])}
            for th in settings.thresholds}
        out["plans"][p]["rollouts"] = {k: median_ci([r["rollouts"][k] for r in rs])
                                       for k in ("exploration", "stop_test", "validation",
                                                 "total")}
    if "fixed" in by:
        for p in settings.plans:
            if p == "fixed":
                continue
            out["against_fixed"][p] = {}
            for th in map(str, settings.thresholds):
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
             f"validation; PoWER cap {s['cap']}." + (" **Quick smoke run, not the protocol's "
                                                     "settings.**" if s["quick"] else ""),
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
    lines += ["", "![coverage against trials](coverage.png)", "",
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


# ---- the command ----------------------------------------------------------------------------

def _one(job: tuple[str, int, Settings]) -> dict[str, Any]:
    """One campaign in its own simulator (a worker process's unit of work)."""
    from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
    from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment

    plan, seed, settings = job
    env = BallInCupEnvironment(nthread=1)
    try:
        cpu = time.process_time()
        result = run_campaign(plan, seed, settings, env, imitate_demonstration(),
                              functools.partial(print, flush=True))
        result["cpu_s"] = round(time.process_time() - cpu, 2)
        result["level"] = env.level.name
        return result
    finally:
        env.close()


def run(settings: Settings, out: Path, progress: Callable[[str], None] = print,
        workers: int = 1) -> dict:
    """Every (seed, plan) campaign, then campaigns.json, results.md and coverage.png in ``out``.
    ``workers`` > 1 runs campaigns in that many processes (the results do not depend on it:
    every campaign has its own simulator and streams); each finished campaign is appended to
    ``out/campaigns.partial.jsonl`` as it ends."""
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(plan, seed, settings) for seed in settings.seeds for plan in settings.plans]
    partial = out / "campaigns.partial.jsonl"
    partial.write_text("")
    runs: list[dict[str, Any]] = []

    def done(result: dict[str, Any]) -> None:
        runs.append(result)
        with partial.open("a") as f:
            f.write(json.dumps(result) + "\n")
        progress(f"campaigns: {len(runs)}/{len(jobs)} campaigns done ({result['plan']} seed "
                 f"{result['seed']}: {result['rollouts']['total']} rollouts, "
                 f"{result['cpu_s']:.0f} s CPU, {result['wall_s']:.0f} s wall)")

    if workers <= 1:
        from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
        from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment

        env = BallInCupEnvironment(nthread=1)
        try:
            demo = imitate_demonstration()
            for plan, seed, _ in jobs:
                cpu = time.process_time()
                result = run_campaign(plan, seed, settings, env, demo, progress)
                result["cpu_s"] = round(time.process_time() - cpu, 2)
                result["level"] = env.level.name
                done(result)
        finally:
            env.close()
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            for result in ex.map(_one, jobs):
                done(result)
    runs.sort(key=lambda r: (r["seed"], settings.plans.index(r["plan"])))
    import mujoco

    doc = {"settings": dataclasses.asdict(settings), "protocol": protocol_record(),
           "level": runs[0]["level"] if runs else None,
           "versions": {"mujoco": mujoco.__version__, "numpy": np.__version__},
           "workers": workers, "runs": runs, "summary": summarize(runs, settings),
           "total_wall_s": round(time.perf_counter() - t0, 1),
           "total_cpu_s": round(sum(r["cpu_s"] for r in runs), 1)}
    (out / "campaigns.json").write_text(json.dumps(doc, indent=1) + "\n")
    partial.unlink()  # campaigns.json holds all of it
    figure(doc, out / "coverage.png")
    (out / "results.md").write_text(markdown(doc))
    return doc


def _parser() -> argparse.ArgumentParser:
    from gpdmp.environments.ball_in_cup.experiments.cli import _seed_list

    parser = argparse.ArgumentParser(
        prog="gpdmp-worker experiment campaigns",
        description="Run campaigns of every plan (fixed, grid, random, active) on the same "
                    "seeds and budget in the simulator; write results, report and figure.")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument("--quick", action="store_true",
                        help="seeds 0-1, budget 400, cap 100 (a smoke run, a few minutes)")
    parser.add_argument("--seeds", type=_seed_list, default=None,
                        help="seeds, e.g. 0-7 (default: the protocol's)")
    parser.add_argument("--workers", type=int, default=1,
                        help="campaigns run in this many processes (default 1)")
    return parser


def main(argv: list[str]) -> int:
    """``gpdmp-worker experiment campaigns ARGS`` (entry point ``campaigns`` of the group
    ``gpdmp.experiments``); returns the exit code (2: bad arguments)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    from gpdmp.worker.local import refuse_without_extra

    if refuse_without_extra("experiment campaigns"):
        return EXIT_BAD_INPUT
    try:
        if not 1 <= args.workers <= 16:
            raise ValueError(f"--workers must be in [1, 16], got {args.workers}")
        args.out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f"gpdmp-worker: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    settings = Settings.make(quick=args.quick, seeds=args.seeds)
    doc = run(settings, args.out, workers=args.workers)
    print(markdown(doc))
    print(f"wrote {args.out}/campaigns.json, results.md and coverage.png in "
          f"{doc['total_wall_s']:.0f} s")
    return 0
