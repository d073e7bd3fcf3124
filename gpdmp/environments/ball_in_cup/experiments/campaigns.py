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

The statistics, verdicts, report and figure are ``campaigns_report``'s. Writes
``DIR/campaigns.json`` (settings, protocol record, every campaign's steps and curves, the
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
from gpdmp.environments.ball_in_cup.experiments.campaigns_report import (
    figure,
    markdown,
    summarize,
)

if TYPE_CHECKING:
    from gpdmp.model import PolynomialModel
    from gpdmp.worker.learn import Learned

# The protocol the code runs: campaigns-2 (campaigns-1, ``campaigns_protocol.json``, is kept as
# the record of the first run; its results are benchmarks/results/campaigns/campaigns-1/).
PROTOCOL = Path(__file__).with_name("campaigns_2_protocol.json")
EXIT_BAD_INPUT = 2
ANCHOR = 0.37           # the demonstration's task (m)
PAPER_SEQUENCE = (0.37, 0.34, 0.33, 0.40)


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
    curtail: bool = False             # validation trials stop once both decisions are fixed
    safety: bool = False              # the robot's limits gate learning and validation
    quick: bool = False

    @classmethod
    def make(cls, *, quick: bool = False, seeds: Sequence[int] | None = None) -> Settings:
        p = load_protocol()
        (lo, hi), = p["range"].values()
        base = cls(seeds=tuple(p["seeds"]), plans=tuple(p["plans"]), lo=lo, hi=hi,
                   budget=p["budget"], cap=p["cap"], n_candidates=p["candidates_per_axis"],
                   draws=p["validation"]["draws"],
                   thresholds=(p["threshold"]["primary"], p["threshold"]["secondary"]),
                   curtail=bool(p["validation"].get("curtail", False)),
                   safety=bool(p.get("safety", {}).get("gate", False)))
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
        self.limits = None
        if settings.safety:  # the robot's limits as the bundled skill declares them
            from gpdmp.worker.environment import robot_limits

            self.limits = robot_limits(spec)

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

    def nearest(self, task: dict[str, float]) -> np.ndarray:
        """[D, N] weights of the stored primitive nearest ``task`` (ties: the first stored)."""
        k = int(np.argmin([abs(t["length"] - task["length"]) for t in self.tasks]))
        return self.weights[k]

    def unsafe(self, weights: np.ndarray) -> str | None:
        """Why ``weights`` [D, N] are outside the robot's limits (None: within, or no gate)."""
        from gpdmp.worker.learn import UnsafePolicy, check_policy

        try:
            check_policy(self.config, weights, self.limits, "the predicted policy")
        except UnsafePolicy as exc:
            return str(exc)
        return None

    def variance(self, cands: Sequence[dict[str, float]]) -> np.ndarray:
        assert self.model is not None
        return core.model_variance(self.model, self.tasks, np.stack(self.weights), cands)


def _note(seen: dict[str, int], record: dict) -> None:
    """learn's progress callback: the rollouts spent so far."""
    seen.update(rollouts=int(record["rollouts"]), check=int(record["check_rollouts"]))


@dataclasses.dataclass(frozen=True)
class _Unconverged:
    """A learning run that ended without a primitive, with the rollouts it spent."""

    rollouts: int
    check_rollouts: int
    converged: bool = False
    skipped: int = 0
    weights: Any = None

    @property
    def total_rollouts(self) -> int:
        return self.rollouts + self.check_rollouts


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
    from gpdmp.worker.learn import UnsafePolicy, learn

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
            succ, trials, unsafe = [], [], []
            for c, w in zip(cands, preds, strict=True):
                why = skill.unsafe(w)
                if why is not None:  # not run: not valid, no rollout (the worker's gate)
                    succ.append(0)
                    trials.append(0)
                    unsafe.append(c["length"])
                    continue
                outcomes = env.heldout_successes(demo.config, w, c["length"], 1,
                                                 settings.draws, lambda _k: stream)[0]
                ran = (core.curtail_at([bool(x) for x in outcomes], settings.thresholds)
                       if settings.curtail else settings.draws)
                succ.append(int(outcomes[:ran].sum()))
                trials.append(int(ran))
            state.evaluation = core.Evaluation(int(state.model_version or 0), cands, succ, trials)
            spent["validation"] += sum(trials)
            row.update(version=state.model_version, successes=succ, trials=trials,
                       unsafe=unsafe, rollouts={"validation": sum(trials)})
        else:
            assert step.task is not None
            start, init = demo, "demonstration"
            if skill.model is not None:
                start, init = DMP(demo.config, skill.predict([step.task])[0]), "model"
                if skill.unsafe(start.weights) is not None:  # as the service's loop queues it
                    start, init = DMP(demo.config, skill.nearest(step.task)), "nearest"
            seen: dict[str, int] = {}
            out: Learned | _Unconverged
            try:
                out = learn(env, start, step.task, seed=1000 * seed + n_learn,
                            max_rollouts=settings.cap, limits=skill.limits,
                            progress=functools.partial(_note, seen))
            except UnsafePolicy:  # the learned mean left the limits: a worker's job fails
                out = _Unconverged(seen.get("rollouts", 0), seen.get("check", 0))
            n_learn += 1
            spent["exploration"] += out.rollouts
            spent["stop_test"] += out.check_rollouts
            version = None
            if out.converged:
                skill.add(step.task, out.weights)
                state.model_version = version = len(skill.tasks)
                state.variance = skill.variance(cands)
            state.learned.append(core.LearnedTask(dict(step.task), out.total_rollouts, version))
            row.update(converged=out.converged, orders=skill.orders, init=init,
                       skipped=out.skipped,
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
           "level": runs[0]["level"] if runs else None, "machine": machine(),
           "versions": {"mujoco": mujoco.__version__, "numpy": np.__version__},
           "workers": workers, "runs": runs,
           "summary": summarize(runs, settings.plans, settings.thresholds),
           "total_wall_s": round(time.perf_counter() - t0, 1),
           "total_cpu_s": round(sum(r["cpu_s"] for r in runs), 1)}
    (out / "campaigns.json").write_text(json.dumps(doc, indent=1) + "\n")
    partial.unlink()  # campaigns.json holds all of it
    figure(doc, out / "coverage.png")
    (out / "results.md").write_text(markdown(doc))
    return doc


def machine() -> dict[str, Any]:
    """Where it ran: platform, processor, CPU count, Python."""
    import os
    import platform

    return {"platform": platform.platform(), "processor": platform.processor() or None,
            "cpus": os.cpu_count(), "python": platform.python_version()}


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
