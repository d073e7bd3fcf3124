"""``gpdmp-worker experiment paper --out DIR [--quick] [--seeds N] [--level NAME]``.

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
                        help="2 seeds, 3 cm grid, 2 targets, cap 150 (a smoke run, ~1 min)")
    parser.add_argument("--seeds", type=int, default=None,
                        help="number of seeds (0..N-1; default 8, --quick 2)")
    parser.add_argument("--level", default=None,
                        help="calibration level (gpdmp.environments.ball_in_cup.sim.levels; "
                             "default the chosen one)")
    parser.add_argument("--workers", type=int, default=2,
                        help="parallel processes (default 2)")
    parser.add_argument("--calibration", type=Path, default=None,
                        help="calibration JSON to include in the report")
    return parser


def main(argv: list[str]) -> int:
    """``gpdmp-worker experiment paper ARGS`` (the entry point ``paper`` of the group
    ``gpdmp.experiments``); returns the exit code (2: bad arguments)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse's own error (usage on stderr) or --help
        return int(exc.code or 0)
    return run(args)


def run(args: argparse.Namespace) -> int:
    """Run ``experiment paper``; returns the exit code."""
    from gpdmp.environments.ball_in_cup.experiments import figures, report
    from gpdmp.environments.ball_in_cup.experiments.paper import Settings, paper
    from gpdmp.environments.ball_in_cup.sim.levels import get_level

    try:
        get_level(args.level)
        if args.seeds is not None and not 2 <= args.seeds <= 64:
            raise ValueError(f"--seeds must be in [2, 64], got {args.seeds}")
        if not 1 <= args.workers <= 16:
            raise ValueError(f"--workers must be in [1, 16], got {args.workers}")
        calibration = (json.loads(args.calibration.read_text())
                       if args.calibration is not None else None)
        args.out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f"gpdmp-worker: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    t0 = time.perf_counter()
    settings = Settings.make(quick=args.quick, seeds=args.seeds, level=args.level,
                             workers=args.workers)
    raw = paper(settings)
    summary = report.summarize(raw)
    paths = figures.write_all(raw, args.out)
    doc = {"summary": summary, "calibration": calibration, **raw,
           "figures": [p.name for p in paths],
           "total_wall_s": round(time.perf_counter() - t0, 1)}
    (args.out / "report.json").write_text(json.dumps(doc, indent=1) + "\n")
    md = report.markdown(summary, figures=".")
    if calibration is not None:
        md = report.calibration_markdown(calibration) + "\n\n" + md
    (args.out / "results.md").write_text(md + f"\n\nWall time: {doc['total_wall_s']:.0f} s "
                                         f"({len(settings.seeds)} seeds, level "
                                         f"{raw['settings']['level']['name']}).\n")
    print(md)
    print(f"\nwrote {args.out}/report.json, results.md and {len(paths)} figures in "
          f"{doc['total_wall_s']:.0f} s")
    return 0
