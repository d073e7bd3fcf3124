"""Run every benchmark area, or the areas named (core, sim, service, jobs, throw, growth, memory,
availability, campaigns).

``python -m benchmarks [core] [sim] [service] [jobs] [throw] [growth] [memory] [availability]
[campaigns]``;
``make bench ARGS=jobs``.
"""

from __future__ import annotations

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
    names = argv or list(AREAS)
    unknown = [n for n in names if n not in AREAS]
    if unknown:
        print(f"unknown benchmark area(s): {', '.join(unknown)}; choose from {', '.join(AREAS)}",
              file=sys.stderr)
        return 2
    for name in names:
        print(f"== benchmark: {name}", flush=True)
        importlib.import_module(AREAS[name]).main()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
