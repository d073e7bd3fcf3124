"""Run every benchmark area, or the areas named (core, sim, service, jobs, throw, growth, memory,
availability, campaigns).

``python -m benchmarks [core] [sim] [service] [jobs] [throw] [growth] [memory] [availability]
[campaigns]``;
``make bench ARGS=jobs``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

AREAS = {
    "core": "benchmarks.bench_core",
    "sim": "benchmarks.bench_sim",
    "service": "benchmarks.bench_service",
    "jobs": "benchmarks.bench_jobs",
    "throw": "benchmarks.bench_throw",
    "growth": "benchmarks.bench_growth",
    "memory": "benchmarks.bench_memory",
    "availability": "benchmarks.bench_availability",
    "campaigns": "benchmarks.bench_campaigns",
}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description="Run every benchmark area, or the areas "
        "named; each writes its results file under benchmarks/results/ with the machine and "
        "versions (make bench ARGS=... does the same).")
    parser.add_argument("areas", nargs="*", metavar="AREA",
                        help=f"one of: {', '.join(AREAS)} (default: all, in that order)")
    args = parser.parse_args(argv)
    unknown = [n for n in args.areas if n not in AREAS]
    if unknown:
        parser.error(f"unknown benchmark area(s): {', '.join(unknown)}; choose from "
                     f"{', '.join(AREAS)}")
    for name in args.areas or list(AREAS):
        print(f"== benchmark: {name}", flush=True)
        importlib.import_module(AREAS[name]).main()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
