"""Campaigns benchmark: the wall time of one small campaign with 1 and with 2 worker processes,
side by side (issue 17: "a lab with more machines starts more workers").

Run: ``python -m benchmarks campaigns`` (5-10 minutes, by the load). Results:
benchmarks/results/campaigns.md.

Each run: a real ``gpdmp-service serve`` on a fresh SQLite file (gpdmp.worker.local's
local_service), N real ``gpdmp-worker run`` processes (real MuJoCo), one campaign
``{"range": RANGE, "plan": PLAN, "workers": N, "seed": SEED, ...}`` started at once; from its
creation to its end by the service's clock (``created_at`` to ``finished_at``). The campaign is
given N workers too, so with 2 it queues two learn tasks at once (in distinct neighbourhoods,
gpdmp.campaign) and may take other steps than with 1: the rollouts it spent are reported beside
its wall time. 1 and 2 workers alternate, REPEATS runs each: the shared machine's load drifts.
"""

from __future__ import annotations

import datetime as dt
import os
import statistics
import tempfile
import time
from pathlib import Path

from benchmarks._env import write_results
from gpdmp.worker.local import local_service, start_worker, stop_process

RANGE = {"length": [0.36, 0.39]}
PLAN = "active"
SEED = 3
BUDGET = 3000
MAX_ROLLOUTS = 150
TRIALS = 10
WORKER_COUNTS = (1, 2)
REPEATS = 2
TIMEOUT = 900.0  # s for one campaign


def _time(stamp: str) -> float:
    return dt.datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def run_campaign(workers: int) -> dict:
    """One campaign on a fresh service with ``workers`` workers: its wall time and spend."""
    from gpdmp.worker.client import ServiceClient

    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        with local_service(tmp / "data") as url, ServiceClient(url) as client:
            procs = [start_worker(url, f"bench-{i}", tmp / f"worker-{i}.log", "--poll", "0.2")
                     for i in range(workers)]
            try:
                time.sleep(3.0)  # imports and MuJoCo set-up: not the campaign's
                campaign = client.start_campaign({
                    "range": RANGE, "plan": PLAN, "workers": workers, "seed": SEED,
                    "budget": BUDGET, "max_rollouts": MAX_ROLLOUTS, "trials": TRIALS})
                deadline = time.monotonic() + TIMEOUT
                while campaign["status"] == "running":
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"campaign not ended in {TIMEOUT} s: {campaign}")
                    time.sleep(1.0)  # one light request a second
                    campaign = client.campaign(campaign["id"])
            finally:
                for proc in procs:
                    stop_process(proc)
    steps = campaign["steps"]
    return {"workers": workers, "load": load, "status": campaign["status"],
            "wall": _time(campaign["finished_at"]) - _time(campaign["created_at"]),
            "learn": sum(s["kind"] == "learn" for s in steps),
            "validate": sum(s["kind"] == "validate" for s in steps),
            "rollouts": campaign["rollouts"], "coverage": campaign["coverage"]}


def report(runs: list[dict]) -> str:
    lines = [
        "## Wall time of one campaign, 1 and 2 workers",
        "",
        f"One campaign (plan {PLAN}, range {RANGE['length'][0]}-{RANGE['length'][1]} m, seed "
        f"{SEED}, budget {BUDGET} rollouts, at most {MAX_ROLLOUTS} exploration rollouts per "
        f"learn job, at most {TRIALS} held-out trials per validated task (curtailed once its "
        "decision at 0.9 is fixed; none where the prediction is outside the robot's limits), "
        "16 tasks per validation) on "
        "a real `gpdmp-service serve` over a fresh SQLite file with real `gpdmp-worker run` "
        "processes (MuJoCo), the campaign's `workers` equal to the worker processes; wall time "
        "from its creation to its end by the service's clock. Workers, server and benchmark "
        "share this machine's cores; load: the 1-minute load average as the run began.",
        "",
        "| run | workers | status | wall s | learn steps | validations | exploration | "
        "stop-test | validation | total rollouts | coverage | load |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(runs):
        ro = r["rollouts"]
        cov = r["coverage"]["length"] if r["coverage"] else None
        lines.append(f"| {i // len(WORKER_COUNTS) + 1} | {r['workers']} | {r['status']} | "
                     f"{r['wall']:.1f} | {r['learn']} | {r['validate']} | {ro['exploration']} "
                     f"| {ro['stop_test']} | {ro['validation']} | {ro['total']} | "
                     f"{'-' if cov is None else f'{cov[0]:.3f}-{cov[1]:.3f}'} | "
                     f"{r['load']:.1f} |")
    one = [r["wall"] for r in runs if r["workers"] == 1]
    two = [r["wall"] for r in runs if r["workers"] == 2]
    ratios = [a / b for a, b in zip(one, two, strict=True)]
    lines += ["", "Wall time with 1 worker over wall time with 2, run by run: "
              + ", ".join(f"{x:.2f}" for x in ratios)
              + f"; median **{statistics.median(ratios):.2f}x** (above 1: 2 workers faster). "
              "Learning and validation take turns in rounds (gpdmp.campaign, the loop): two "
              "workers learn two tasks at once (the batch rule keeps them apart), then one "
              "validation judges the round; compare the rollouts beside the times."]
    return "\n".join(lines)


def main() -> None:
    runs = []
    for repeat in range(REPEATS):
        for workers in WORKER_COUNTS:
            print(f"campaign run {repeat + 1}/{REPEATS}, {workers} worker(s)...", flush=True)
            result = run_campaign(workers)
            print(f"  {result['status']} in {result['wall']:.1f} s, "
                  f"{result['rollouts']['total']} rollouts", flush=True)
            runs.append(result)
    path = write_results("campaigns.md", "Campaigns benchmark", report(runs))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
