"""``gpdmp-worker experiment paper --out DIR [--quick] [--seeds 0-7] [--headline-seeds 0-23]
[--level NAME]``.

Writes ``DIR/report.json`` (every number: settings, level, seeds, versions, wall time, the raw
per-seed results and the claims with verdicts), ``DIR/results.md`` (the tables) and the PNG
figures. ``--calibration FILE`` adds a calibration JSON
(``gpdmp.environments.ball_in_cup.experiments.calibration``) to the report and the tables.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

EXIT_BAD_INPUT = 2


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gpdmp-worker experiment paper",
        description="Sec. IV: incremental learning, speed-up, model selection, extrapolation, "
                    "criteria. Run the paper's experiments through a local service on a "
                    "temporary SQLite database; write report, tables and figures.")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument("--quick", action="store_true",
                        help="2 seeds (+1 headline-only), 3 cm grid, 20 draws per length, "
                             "target 0.40 only, cap 150 (a smoke run, ~2 min)")
    parser.add_argument("--seeds", type=_seed_list, default=None,
                        help="seeds that run every experiment: a list or ranges, e.g. 0-7 or "
                             "8-15,20 (default: the protocol's 0-7; --quick 0-1)")
    parser.add_argument("--headline-seeds", type=_seed_list, default=None,
                        help="more seeds for the headline comparison at 0.40 m (default: the "
                             "protocol's 0-23; --quick 0-2)")
    parser.add_argument("--level", default=None,
                        help="calibration level (gpdmp.environments.ball_in_cup.sim.levels; "
                             "default the chosen one)")
    parser.add_argument("--workers", type=int, default=2,
                        help="parallel processes (default 2)")
    parser.add_argument("--calibration", type=Path, default=None,
                        help="calibration JSON to include in the report")
    return parser


def _seed_list(text: str) -> tuple[int, ...]:
    """``0-7``, ``8-15,20``, ``3`` -> sorted distinct seeds in [0, 2**32)."""
    seeds: set[int] = set()
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            a, b = int(lo), int(hi) if hi else int(lo)
            if not 0 <= a <= b < 2**32 or b - a >= 1024:
                raise ValueError
            seeds.update(range(a, b + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"seeds must be a list of seeds or ranges in [0, 2**32), e.g. 0-7 or 8-15,20 "
            f"(at most 1024 per range), got {text!r}") from None
    return tuple(sorted(seeds))


def main(argv: list[str]) -> int:
    """``gpdmp-worker experiment paper ARGS`` (the entry point ``paper`` of the group
    ``gpdmp.experiments``); returns the exit code (2: bad arguments)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse's own error (usage on stderr) or --help
        return int(exc.code or 0)
    from gpdmp.worker.local import refuse_without_extra

    if refuse_without_extra("experiment paper"):
        return EXIT_BAD_INPUT
    return run(args)


def run(args: argparse.Namespace) -> int:
    """Run ``experiment paper``; returns the exit code."""
    from gpdmp.environments.ball_in_cup.experiments import figures, report
    from gpdmp.environments.ball_in_cup.experiments.paper import Settings, paper
    from gpdmp.environments.ball_in_cup.sim.levels import get_level

    try:
        get_level(args.level)
        if args.seeds is not None and not 2 <= len(args.seeds) <= 64:
            raise ValueError(f"--seeds must name 2 to 64 seeds, got {len(args.seeds)}")
        if args.headline_seeds is not None and len(args.headline_seeds) > 256:
            raise ValueError(f"--headline-seeds must name at most 256 seeds, "
                             f"got {len(args.headline_seeds)}")
        if not 1 <= args.workers <= 16:
            raise ValueError(f"--workers must be in [1, 16], got {args.workers}")
        calibration = (json.loads(args.calibration.read_text())
                       if args.calibration is not None else None)
        args.out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f"gpdmp-worker: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    t0 = time.perf_counter()
    settings = Settings.make(quick=args.quick, seeds=args.seeds,
                             headline_seeds=args.headline_seeds, level=args.level,
                             workers=args.workers)
    raw = paper(settings)
    # The raw results first: a report bug must not cost the hours of simulation behind them.
    (args.out / "raw.json").write_text(json.dumps(raw) + "\n")
    summary = report.summarize(raw)
    paths = figures.write_all(raw, args.out)
    if calibration is not None:
        figures.calibration(calibration, args.out / figures.CALIBRATION_FIGURE)
        paths.append(args.out / figures.CALIBRATION_FIGURE)
    doc = {"summary": summary, "calibration": calibration, **raw,
           "figures": [p.name for p in paths],
           "total_wall_s": round(time.perf_counter() - t0, 1)}
    (args.out / "report.json").write_text(json.dumps(doc, indent=1) + "\n")
    (args.out / "raw.json").unlink()  # report.json holds all of it
    md = report.markdown(summary, figures=".")
    if calibration is not None:
        md = report.calibration_markdown(calibration) + "\n\n" + md
    (args.out / "results.md").write_text(md + f"\n\nWall time: {doc['total_wall_s']:.0f} s "
                                         f"({len(settings.seeds)} seeds, "
                                         f"{len(settings.headline_seeds)} for the headline, level "
                                         f"{raw['settings']['level']['name']}).\n")
    print(md)
    print(f"\nwrote {args.out}/report.json, results.md and {len(paths)} figures in "
          f"{doc['total_wall_s']:.0f} s")
    return 0
