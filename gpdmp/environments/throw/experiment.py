"""``gpdmp-worker experiment throw --out DIR [--seeds N] [--quick]``: the global model against
LWR and nearest over the throw's task plane.

Per seed (PoWER seed = exploration stream; stop test ``STREAMS.stop_test(seed)``), a local
service on a temporary SQLite file holds the built-in ``throw`` skill, and five tasks are learned
in turn, the incremental database of the paper in two task parameters: the basket at
(1.2, 0.15) m from the demonstration (which falls 12 cm short there), then a coarse 2 x 2 grid
inside the nominal task plane, (1.1, 0.05), (1.3, 0.25), (1.3, 0.05), (1.1, 0.25), each from
the model's prediction (an unconverged run is not stored). Then every method predicts a
primitive at each cell of a 5 x 4 grid spanning the nominal plane (distance 1.0-1.4 m, height
0.0-0.3 m, 0.1 m steps: no cell is a learned task; the outer ring lies beyond the learned ones)
from the same primitives, through ``GET /predict``, and each prediction's success rate is
measured on held-out perturbation streams no learner drew from (3 streams x 10 draws per cell).
The verdict is ``gpdmp.environments.throw.verdict``'s rule, fixed before the first run.

The learned tasks were the plane's corners, (1.0, 0.0) ... (1.4, 0.3), until a smoke run
(``--quick``: 1 seed, cap 200) found the model's first predictions there (the mean of the
stored primitives while K < 4, with ``j_below_k``) 0.3 m off on the diagonal and 3 of the 4
corners unconverged; so they moved inward, before the first full run.

Writes ``DIR/report.json`` (every number), ``DIR/results.md`` (the tables) and heat maps of the
success rates (``DIR/heatmap.png``: mean over seeds; ``DIR/heatmap_seed<k>.png``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

SKILL = "throw"
FIRST = (1.2, 0.15)
CORNERS = ((1.1, 0.05), (1.3, 0.25), (1.3, 0.05), (1.1, 0.25))
DISTANCES = (1.0, 1.1, 1.2, 1.3, 1.4)
HEIGHTS = (0.0, 0.1, 0.2, 0.3)
METHODS = ("model", "lwr", "nearest")
EXIT_BAD_INPUT = 2


@dataclasses.dataclass(frozen=True)
class Settings:
    """One run of ``gpdmp-worker experiment throw``."""

    seeds: tuple[int, ...] = (0, 1, 2, 3)
    streams: int = 3
    draws: int = 10
    cap: int = 400
    quick: bool = False


def _task(point: tuple[float, float]) -> dict[str, float]:
    return {"distance": point[0], "height": point[1]}


def run_seed(seed: int, settings: Settings) -> dict[str, Any]:
    """Learn the five tasks, then the held-out success rates of every method on the grid."""
    from gpdmp.dmp import DMP
    from gpdmp.environments.throw.demonstration import imitate_demonstration
    from gpdmp.environments.throw.environment import ThrowEnvironment
    from gpdmp.worker.client import ServiceClient
    from gpdmp.worker.learn import learn
    from gpdmp.worker.local import local_service

    t0 = time.perf_counter()
    env = ThrowEnvironment(nthread=1)
    try:
        with tempfile.TemporaryDirectory(prefix="gpdmp-throw-") as tmp, \
                local_service(Path(tmp)) as url, ServiceClient(url) as client:
            config = client.dmp_config(SKILL)
            learning = []
            for point in (FIRST, *CORNERS):
                task = _task(point)
                if point == FIRST:
                    start, init = imitate_demonstration(), "demonstration"
                else:
                    start, init = client.predicted_dmp(SKILL, task, "model", config)[0], "model"
                t_learn = time.perf_counter()
                out = learn(env, start, task, seed=seed, max_rollouts=settings.cap)
                if out.converged:
                    client.post_primitive(SKILL, task, DMP(config, out.weights),
                                          reward=out.reward, rollouts=out.total_rollouts)
                learning.append({
                    "task": task, "init": init, "converged": out.converged,
                    "stored": out.converged, "exploration_rollouts": out.rollouts,
                    "stop_test_rollouts": out.check_rollouts, "nominal_return": out.reward,
                    "wall_s": round(time.perf_counter() - t_learn, 2)})
                print(f"seed {seed}: learned {task} from the {init}: converged "
                      f"{out.converged}, {out.rollouts} + {out.check_rollouts} rollouts",
                      flush=True)
            model = client.model(SKILL)
            rates: dict[str, list[list[float]]] = {}
            for method in METHODS:
                grid = np.zeros((len(HEIGHTS), len(DISTANCES)))
                for i, height in enumerate(HEIGHTS):
                    for j, distance in enumerate(DISTANCES):
                        task = {"distance": distance, "height": height}
                        dmp = client.predicted_dmp(SKILL, task, method, config)[0]
                        ok = env.heldout_successes(config, dmp.weights, task, settings.streams,
                                                   settings.draws)
                        grid[i, j] = ok.mean()
                rates[method] = grid.tolist()
                print(f"seed {seed}: {method}: mean held-out success rate {grid.mean():.3f} "
                      f"over the grid ({time.perf_counter() - t0:.0f} s)", flush=True)
            return {"seed": seed, "learning": learning,
                    "model": {k: model[k] for k in ("version", "n_primitives", "orders",
                                                    "choices", "noise_scale", "selection")},
                    "rates": rates, "wall_s": round(time.perf_counter() - t0, 1)}
    finally:
        env.close()


def summarize(seeds: list[dict]) -> dict[str, Any]:
    """Per method and seed: mean rate and valid cells; the verdicts of the fixed rule."""
    from gpdmp.environments.throw.verdict import MARGIN, VALID_RATE, verdict

    scores = {m: [float(np.mean(s["rates"][m])) for s in seeds] for m in METHODS}
    valid = {m: [int((np.asarray(s["rates"][m]) >= VALID_RATE).sum()) for s in seeds]
             for m in METHODS}
    return {"scores": scores, "valid_cells": valid, "n_cells": len(DISTANCES) * len(HEIGHTS),
            "valid_rate": VALID_RATE, "margin": MARGIN,
            "verdicts": {b: verdict(scores["model"], scores[b]) for b in METHODS[1:]}}


def markdown(raw: dict, summary: dict) -> str:
    """The results tables."""
    s = raw["settings"]
    seeds = raw["seeds"]
    n = summary["n_cells"]
    lines = [
        "# Throw: the global model against LWR and nearest over the task plane",
        "",
        f"- date: {raw['date']}, commit {raw['commit']}",
        f"- machine: {raw['machine']}",
        "- versions: " + ", ".join(f"{k} {v}" for k, v in raw["versions"].items()),
        f"- {len(seeds)} seeds; 5 learned tasks per seed (cap {s['cap']} exploration rollouts); "
        f"grid {len(DISTANCES)} x {len(HEIGHTS)} (distance {DISTANCES[0]}-{DISTANCES[-1]} m, "
        f"height {HEIGHTS[0]}-{HEIGHTS[-1]} m); {s['streams']} held-out streams x "
        f"{s['draws']} draws = {s['streams'] * s['draws']} rollouts per cell and method",
        f"- wall time {raw['wall_s']:.0f} s on 1 process (plus the local service's)",
        "",
        "Learned from the demonstration at (1.2, 0.15) m, then at (1.1, 0.05), (1.3, 0.25), "
        "(1.3, 0.05), (1.1, 0.25) m, each from the model's prediction; no grid cell is a "
        "learned task, and the grid's outer ring lies beyond them (extrapolation). A method's "
        "score is its held-out success rate averaged over the grid's cells; a cell is valid at "
        f"a rate >= {summary['valid_rate']}.",
        "",
        "## Score per seed (mean held-out success rate over the grid; valid cells of "
        f"{n} in brackets)",
        "",
        "| seed | " + " | ".join(METHODS) + " | model's orders (x, z) | stored |",
        "|---|" + "---|" * (len(METHODS) + 2),
    ]
    for k, seed in enumerate(seeds):
        orders = seed["model"]["orders"]
        stored = sum(r["stored"] for r in seed["learning"])
        lines.append(f"| {seed['seed']} | " + " | ".join(
            f"{summary['scores'][m][k]:.3f} ({summary['valid_cells'][m][k]})" for m in METHODS)
            + f" | {orders.get('x')}, {orders.get('z')} | {stored}/5 |")
    lines.append("| mean | " + " | ".join(
        f"{np.mean(summary['scores'][m]):.3f} ({np.mean(summary['valid_cells'][m]):.1f})"
        for m in METHODS) + " | | |")
    lines += ["", "## Verdict (rule fixed before the run: gpdmp/environments/throw/verdict.py)",
              "",
              f"The model is *better* than a baseline if its score exceeds the baseline's by at "
              f"least {summary['margin']} on every seed, *worse* if the baseline's exceeds it by "
              "as much on every seed, else *no clear difference*.", ""]
    for b, word in summary["verdicts"].items():
        diffs = [m - x for m, x in zip(summary["scores"]["model"], summary["scores"][b],
                                       strict=True)]
        lines.append(f"- model vs {b}: **{word}** (score difference per seed: "
                     + ", ".join(f"{d:+.3f}" for d in diffs) + ")")
    lines += ["", "## Learning runs", "",
              "| seed | task (distance, height) | from | converged | exploration | stop test |",
              "|---|---|---|---|---|---|"]
    for seed in seeds:
        for r in seed["learning"]:
            t = r["task"]
            lines.append(f"| {seed['seed']} | ({t['distance']}, {t['height']}) | {r['init']} | "
                         f"{r['converged']} | {r['exploration_rollouts']} | "
                         f"{r['stop_test_rollouts']} |")
    lines += ["", "![held-out success rates, mean over seeds](heatmap.png)", ""]
    return "\n".join(lines)


def _versions() -> dict[str, str | None]:
    import platform
    from importlib.metadata import version

    out: dict[str, str | None] = {"python": platform.python_version()}
    for pkg in ("gpdmp", "numpy", "scipy", "scikit-learn", "mujoco", "fastapi"):
        try:
            out[pkg] = version(pkg)
        except Exception:  # noqa: BLE001 (a missing distribution is reported, not fatal)
            out[pkg] = None
    return out


def _machine() -> str:
    import os
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if "model name" in line)
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def _commit() -> str | None:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gpdmp-worker experiment throw",
        description="The throw skill: learn five tasks of the task plane incrementally through "
                    "a local service, then the held-out success rate of the global model, LWR "
                    "and nearest on a 5 x 4 grid; report, tables and heat maps.")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument("--seeds", type=int, default=None,
                        help="number of seeds (0..N-1; default 4, --quick 1)")
    parser.add_argument("--quick", action="store_true",
                        help="1 seed, 1 stream x 5 draws per cell, cap 200 (a smoke run)")
    return parser


def main(argv: list[str]) -> int:
    """``gpdmp-worker experiment throw ARGS`` (the entry point ``throw`` of the group
    ``gpdmp.experiments``); returns the exit code (2: bad arguments)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse's own error (usage on stderr) or --help
        return int(exc.code or 0)
    from gpdmp.worker.local import refuse_without_extra

    if refuse_without_extra("experiment throw"):
        return EXIT_BAD_INPUT
    try:
        if args.seeds is not None and not 1 <= args.seeds <= 32:
            raise ValueError(f"--seeds must be in [1, 32], got {args.seeds}")
        args.out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f"gpdmp-worker: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    settings = (Settings(seeds=(0,), streams=1, draws=5, cap=200, quick=True) if args.quick
                else Settings())
    if args.seeds is not None:
        settings = dataclasses.replace(settings, seeds=tuple(range(args.seeds)))
    return run(settings, args.out)


def run(settings: Settings, out: Path) -> int:
    """Run the experiment and write its files into ``out``; returns the exit code."""
    import datetime as dt

    from gpdmp.environments.throw import plots

    t0 = time.perf_counter()
    seeds = [run_seed(seed, settings) for seed in settings.seeds]
    raw = {"settings": dataclasses.asdict(settings), "grid": {"distance": list(DISTANCES),
                                                              "height": list(HEIGHTS)},
           "learned_tasks": [list(FIRST), *map(list, CORNERS)], "methods": list(METHODS),
           "seeds": seeds, "versions": _versions(), "commit": _commit(), "machine": _machine(),
           "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
           "wall_s": round(time.perf_counter() - t0, 1)}
    summary = summarize(seeds)
    learned = [FIRST, *CORNERS]
    figures = [plots.heat_maps(
        DISTANCES, HEIGHTS, {m: np.mean([s["rates"][m] for s in seeds], axis=0) for m in METHODS},
        learned, out / "heatmap.png", f"held-out success rate, mean over {len(seeds)} seeds",
        summary["valid_rate"])]
    for seed in seeds:
        figures.append(plots.heat_maps(
            DISTANCES, HEIGHTS, {m: np.asarray(seed["rates"][m]) for m in METHODS}, learned,
            out / f"heatmap_seed{seed['seed']}.png",
            f"held-out success rate, seed {seed['seed']}", summary["valid_rate"]))
    doc = {"summary": summary, **raw, "figures": [p.name for p in figures]}
    (out / "report.json").write_text(json.dumps(doc, indent=1) + "\n")
    md = markdown(raw, summary)
    (out / "results.md").write_text(md + "\n")
    print(md)
    print(f"\nwrote {out}/report.json, results.md and {len(figures)} figures in "
          f"{raw['wall_s']:.0f} s")
    return 0
