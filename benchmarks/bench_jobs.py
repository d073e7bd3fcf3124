"""Jobs benchmark: learning jobs per minute with 1 and 2 worker processes, the service's cost per
job against the job's compute, and claim throughput of 8 concurrent claimers with a check for
double claims, on SQLite and PostgreSQL.

Run: ``python -m benchmarks jobs`` (3-5 minutes, by the load). Results: benchmarks/results/jobs.md.

1. Jobs per minute: a real ``gpdmp-service serve`` on a fresh SQLite file (gpdmp.worker.local's
   local_service) and 1, then 2, real ``gpdmp-worker run`` processes; the same JOBS jobs each
   time (learn l = LENGTH m from the demonstration, seeds 0..JOBS-1, at most MAX_ROLLOUTS
   rollouts), all queued at once; from the first job's creation to the last one's end, by the
   service's clock.
2. Service cost per job, from those runs: each worker times its own requests
   (benchmarks._timed_worker wraps the client's one request method): claim + heartbeats +
   complete, against the job's compute (claim answered -> complete sent, less the synchronous
   start heartbeat).
3. Claims: CLAIM_JOBS jobs queued, then 1 claimer for SOLO_CLAIMS claims, then CLAIMERS threads
   claiming and failing (not retryable) until the queue is empty, against a server of two
   uvicorn processes; the lease is an hour, so no job can legitimately be claimed twice. Every
   claim is then checked against the database's jobs table.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import numpy as np

from benchmarks._env import write_results
from benchmarks.bench_service import REPO, postgres_schema
from gpdmp.constants import ENDED_STATUSES
from gpdmp.worker.local import LocalService, start_worker

JOBS = 8
# At the default level (C17) the imitated demonstration already succeeds at 0.37 m (the job
# would end after PoWER's 11 initial rollouts, no learning); at 0.42 m it needs PoWER.
LENGTH = 0.42
MAX_ROLLOUTS = 100
WORKER_COUNTS = (1, 2)
REPEATS = 3  # interleaved 1, 2, 1, 2, ...: the shared machine's load drifts between runs
CLAIMERS = 8
SOLO_CLAIMS = 200
CLAIM_JOBS = SOLO_CLAIMS + 1_000  # >= 1,000 claims by the 8 claimers
SUBMITTERS = 4
JOB_TIMEOUT = 300.0  # s for one configuration's jobs


# ---- 1 and 2: real workers ----------------------------------------------------------------------

def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process and its threads so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@contextlib.contextmanager
def timed_workers(url: str, count: int, tmp: Path) -> Iterator[tuple[Path, Callable]]:
    """``count`` worker processes on ``url`` that log their request times; yields the log and
    a function giving the workers' CPU seconds since they became ready."""
    timings = tmp / "timings.jsonl"
    # benchmarks/ is not installed: the wrapper module is found from the repository.
    program = (sys.executable, "-m", "benchmarks._timed_worker", str(timings))
    procs = []
    try:
        for i in range(count):
            procs.append(start_worker(url, f"bench-{i}", tmp / f"worker-{i}.log", "--poll", "0.2",
                                      env={"PYTHONPATH": str(REPO)}, program=program))
        # Ready once each has polled the empty queue: imports and MuJoCo set-up are not timed.
        deadline = time.monotonic() + 60
        while len({r["pid"] for r in _records(timings)}) < count:
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                raise RuntimeError(f"workers did not start; see {tmp}/worker-*.log")
            time.sleep(0.1)
        ready = sum(_cpu_seconds(p.pid) for p in procs)
        yield timings, lambda: sum(_cpu_seconds(p.pid) for p in procs) - ready
    finally:
        for proc in procs:
            proc.terminate()  # SIGTERM: the worker hands a running job back and exits
        for proc in procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()


def _records(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.endswith("}")]


def _time(stamp: str) -> float:
    return dt.datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def run_jobs(workers: int) -> dict:
    """Queue the JOBS jobs on a fresh service with ``workers`` workers; times and costs."""
    from gpdmp.worker.client import ServiceClient
    from gpdmp.worker.local import local_service

    load = os.getloadavg()[0]  # other users of this machine: the runs' noise
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        with local_service(tmp / "data") as url, \
                timed_workers(url, workers, tmp) as (timings, cpu), ServiceClient(url) as client:
            ids = [client.submit_job({"length": LENGTH}, init="demonstration", seed=seed,
                                     max_rollouts=MAX_ROLLOUTS)["id"] for seed in range(JOBS)]
            deadline = time.monotonic() + JOB_TIMEOUT
            while True:
                # One light request per second: polling each job would take CPU from the workers.
                time.sleep(1.0)
                jobs = [j for j in client.jobs(limit=JOBS)["items"] if j["id"] in ids]
                if all(j["status"] in ENDED_STATUSES for j in jobs):
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(f"jobs not ended in {JOB_TIMEOUT} s: {jobs}")
            records, cpu_seconds = _records(timings), cpu()
    wall = max(_time(j["finished_at"]) for j in jobs) - min(_time(j["created_at"]) for j in jobs)
    return {"workers": workers, "wall": wall, "load": load, "per_minute": len(jobs) / wall * 60,
            "statuses": [j["status"] for j in jobs],
            "rollouts": [(j["progress"] or {}).get("rollouts", 0) for j in jobs],
            "cpu_per_job": cpu_seconds / len(jobs), "cores": cpu_seconds / wall,
            "costs": job_costs(records, ids), "polls": [r["ms"] for r in records
                                                         if r["status"] == 204]}


def job_costs(records: list[dict], ids: list[int]) -> list[dict]:
    """Per job (its last attempt): the service requests' ms and the compute between them."""
    costs = []
    for job_id in ids:
        claims = [r for r in records if r["path"] == "/jobs/claim" and r["job"] == job_id]
        if not claims:
            continue
        claim = claims[-1]
        mine = [r for r in records if r["path"].startswith(f"/jobs/{job_id}/")
                and r["pid"] == claim["pid"] and r["start"] >= claim["start"]]
        beats = [r for r in mine if r["path"].endswith("/heartbeat")]
        ends = [r for r in mine if r["path"].endswith(("/complete", "/fail"))]
        if not ends:
            continue
        end = ends[0]
        # The start heartbeat runs on the learning thread (gpdmp.worker.run); the others beside it.
        inline = sum(r["ms"] for r in beats if not r["thread"].startswith("heartbeat-"))
        compute = (end["start"] - claim["start"]) * 1e3 - claim["ms"] - inline
        service = claim["ms"] + sum(r["ms"] for r in beats) + end["ms"]
        costs.append({"claim": claim["ms"], "beats": len(beats),
                      "beat_each": [r["ms"] for r in beats],
                      "beats_ms": sum(r["ms"] for r in beats), "end": end["ms"],
                      "end_path": end["path"].rsplit("/", 1)[1], "service": service,
                      "compute": compute})
    return costs


# ---- 3: concurrent claimers ---------------------------------------------------------------------

def _submit_many(base: str, count: int) -> None:
    body = {"task": {"length": LENGTH}, "init": "demonstration", "max_rollouts": 1}

    def submit(n: int) -> None:
        with httpx.Client(base_url=base, timeout=60) as http:
            for _ in range(n):
                http.post("/jobs", json=body).raise_for_status()

    threads = [threading.Thread(target=submit, args=(count // SUBMITTERS
                                                     + (i < count % SUBMITTERS),))
               for i in range(SUBMITTERS)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()


def _claim_loop(base: str, name: str, limit: int | None, claimed: list, latencies: list,
                start: threading.Barrier) -> None:
    """Claim and fail (not retryable) until the queue is empty or ``limit`` claims."""
    with httpx.Client(base_url=base, timeout=60) as http:
        start.wait()
        while limit is None or len(claimed) < limit:
            t0 = time.perf_counter()
            response = http.post("/jobs/claim", json={"worker": name})
            latency = (time.perf_counter() - t0) * 1e3
            if response.status_code == 204:
                return
            response.raise_for_status()
            lease = response.json()
            claimed.append((lease["job"]["id"], name))  # list.append is atomic under the GIL
            latencies.append(latency)
            http.post(f"/jobs/{lease['job']['id']}/fail",
                      json={"lease_token": lease["lease_token"], "error": "benchmark",
                            "retryable": False}).raise_for_status()


def claim_round(base: str, claimers: int, limit: int | None) -> dict:
    claimed: list[tuple[int, str]] = []
    latencies: list[float] = []
    barrier = threading.Barrier(claimers + 1)
    threads = [threading.Thread(target=_claim_loop, args=(base, f"claimer-{claimers}-{i}",
                                                          limit, claimed, latencies, barrier))
               for i in range(claimers)]
    for thread in threads:
        thread.start()
    barrier.wait()
    began = time.perf_counter()
    for thread in threads:
        thread.join()
    wall = time.perf_counter() - began
    p50, p99 = np.percentile(latencies, [50, 99])
    return {"claimers": claimers, "claims": len(claimed), "wall": wall,
            "per_second": len(claimed) / wall, "p50": float(p50), "p99": float(p99),
            "claimed": claimed}


def check_claims(url: str, claimed: list[tuple[int, str]]) -> dict:
    """Every job claimed exactly once, by the claimer the database names, and never requeued."""
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            rows = connection.execute(text("SELECT id, status, attempts, worker FROM jobs"))
            db = {row.id: row for row in rows}
    finally:
        engine.dispose()
    ids = [job_id for job_id, _ in claimed]
    by_client = dict(claimed)
    double = len(ids) - len(set(ids)) + sum(row.attempts > 1 for row in db.values())
    mismatched = sum(db[i].worker != name for i, name in by_client.items() if i in db)
    return {"jobs": len(db), "double": double, "unclaimed": len(set(db) - set(ids)),
            "mismatched": mismatched, "not_failed": sum(r.status != "failed" for r in db.values())}


def claims(database: str, env: dict[str, str], url: str) -> dict:
    # Two server processes, as two replicas would be; an hour's lease: nothing expires.
    with LocalService({**env, "GPDMP_WORKERS": "2", "GPDMP_JOB_LEASE_SECONDS": "3600"}) as server:
        print(f"  {database}: queueing {CLAIM_JOBS} jobs ...", flush=True)
        _submit_many(server.url, CLAIM_JOBS)
        solo = claim_round(server.url, 1, SOLO_CLAIMS)
        print(f"  {database}: {CLAIMERS} claimers ...", flush=True)
        many = claim_round(server.url, CLAIMERS, None)
    check = check_claims(url, solo["claimed"] + many["claimed"])
    return {"database": database, "solo": solo, "many": many, "check": check}


# ---- the benchmark ------------------------------------------------------------------------------

def main() -> None:
    runs = []
    for repeat in range(REPEATS):
        for workers in WORKER_COUNTS:
            print(f"jobs with {workers} worker(s), run {repeat + 1} ...", flush=True)
            runs.append(run_jobs(workers))
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        results.append(claims("SQLite", {"GPDMP_DATA_DIR": str(data)},
                              f"sqlite:///{data / 'gpdmp.sqlite3'}"))
    schema = postgres_schema()
    if schema:
        url, drop = schema
        try:
            from gpdmp.service.migrate import upgrade

            upgrade(url)  # PostgreSQL: migrations are a separate step
            results.append(claims("PostgreSQL", {"GPDMP_DATABASE_URL": url}, url))
        finally:
            drop()
    path = write_results("jobs.md", "Jobs benchmark", report(runs, results))
    print(f"wrote {path}")


def report(runs: list[dict], results: list[dict]) -> str:
    lines = [
        "## Jobs per minute",
        "",
        f"{JOBS} identical jobs (learn l = {LENGTH} m from the demonstration, seeds "
        f"0..{JOBS - 1}, at most {MAX_ROLLOUTS} rollouts) queued at once on a real "
        "`gpdmp-service serve` over a fresh SQLite file, run by real `gpdmp-worker run` "
        "processes (heartbeats every 5 s, the default for a 60 s lease); from the first job's "
        "creation to the last one's end, by the service's clock. 1 and 2 workers alternate, "
        f"{REPEATS} runs each. Workers, server and benchmark share this machine's cores; each "
        "worker runs its rollouts on min(4, cores) MuJoCo threads. Compute: the median job's, "
        "as below; CPU: the worker processes' user + system time per job; cores: all the "
        "workers' CPU time over the wall time; load: the "
        "machine's 1-minute load average as the run began (other users included).",
        "",
        "| run | workers | jobs done | rollouts per job (median) | wall s | jobs/min | "
        "compute s per job | worker CPU s per job | cores the workers used | load |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, run in enumerate(runs):
        compute = statistics.median(c["compute"] for c in run["costs"]) / 1e3
        lines.append(f"| {i // len(WORKER_COUNTS) + 1} | {run['workers']} | "
                     f"{run['statuses'].count('done')}/{len(run['statuses'])} | "
                     f"{statistics.median(run['rollouts']):.0f} | {run['wall']:.1f} | "
                     f"{run['per_minute']:.1f} | {compute:.2f} | {run['cpu_per_job']:.2f} | "
                     f"{run['cores']:.2f} | {run['load']:.1f} |")
    rate = {w: statistics.mean(r["per_minute"] for r in runs if r["workers"] == w)
            for w in WORKER_COUNTS}
    cpu = statistics.median(r["cpu_per_job"] for r in runs)
    pairs = [runs[i + 1]["per_minute"] / runs[i]["per_minute"]
             for i in range(0, len(runs), len(WORKER_COUNTS))]
    lines += [
        "",
        f"2 workers vs 1, run by run: {', '.join(f'{r:.2f}' for r in pairs)}; median "
        f"**{statistics.median(pairs):.2f}x**. Mean rates: {rate[1]:.1f} jobs/min with 1 "
        f"worker, {rate[2]:.1f} with 2 ({rate[2] / rate[1]:.2f}x). Where a run's compute per "
        "job is well above its CPU per job, other processes held the cores: compare runs of "
        f"similar load. A job costs {cpu:.2f} s of worker CPU (median over runs, whatever the "
        f"worker count), so a worker with a core to itself does up to {60 / cpu:.0f} jobs/min, "
        "and workers add throughput as long as they get cores of their own: the cores column "
        "shows how much CPU this shared machine left them.",
    ]
    costs = [c for run in runs for c in run["costs"]]
    polls = [ms for run in runs for ms in run["polls"]]

    def med(key: str) -> float:
        return statistics.median(c[key] for c in costs)

    share = [c["service"] / c["compute"] for c in costs]
    lines += [
        "",
        "## Service cost per job against its compute",
        "",
        f"Measured on the worker side over the {len(costs)} jobs above: each request's round "
        "trip (loopback HTTP, the service's write transaction, JSON), summed per job. "
        "Compute: from the claim's answer to the complete being sent, less the start "
        "heartbeat on the learning thread (imitation, PoWER rollouts and the validity test). "
        "The complete stores the primitive and refits the model in one transaction.",
        "",
        "| median | ms |",
        "|---|---|",
        f"| claim | {med('claim'):.1f} |",
        f"| one heartbeat (every 5 s, the first at the start; "
        f"{statistics.median(c['beats'] for c in costs):.0f} per job here) | "
        f"{statistics.median(ms for c in costs for ms in c['beat_each']):.1f} |",
        f"| complete (store + refit) | {med('end'):.1f} |",
        f"| **service total per job** | **{med('service'):.1f}** |",
        f"| compute per job | {med('compute'):.0f} |",
        f"| service / compute | {statistics.median(share) * 100:.2f} % "
        f"(max {max(share) * 100:.2f} %) |",
        "",
        "A longer job adds one heartbeat per 5 s of compute, so the share falls with its "
        "length toward heartbeat / 5 s.",
        "",
        f"Idle polling besides: {len(polls)} empty claims (204), median "
        f"{statistics.median(polls) if polls else float('nan'):.1f} ms each.",
        "",
        "## Claim throughput and double claims",
        "",
        f"{CLAIM_JOBS} jobs queued on a `gpdmp-service serve` of two uvicorn processes "
        "(GPDMP_WORKERS=2, as two replicas would share the database); each claimer is a thread "
        "with its own keep-alive connection that claims (`POST /jobs/claim`) and fails the job "
        "at once (not retryable), so a claim cycle is two write transactions. First 1 claimer "
        f"for {SOLO_CLAIMS} claims, then {CLAIMERS} claimers until the queue is empty. "
        "Checked against the jobs table afterwards: every job claimed exactly once "
        "(`attempts` = 1, ended `failed`), by the claimer the client recorded. SQLite "
        "serialises the two processes' writers on its file lock (a waiting writer sleeps in "
        "SQLite's busy handler: the long p99); PostgreSQL's claimers skip each other's locked "
        "rows.",
        "",
        "| database | claimers | claims | wall s | claims/s | claim p50 ms | claim p99 ms | "
        f"{CLAIMERS} vs 1 | double claims | jobs never claimed | claimer mismatches |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    locks = {"SQLite": "BEGIN IMMEDIATE", "PostgreSQL": "FOR UPDATE SKIP LOCKED"}
    for result in results:
        solo, many, check = result["solo"], result["many"], result["check"]
        for r in (solo, many):
            tail = (f"{many['per_second'] / solo['per_second']:.2f} | {check['double']} | "
                    f"{check['unclaimed']} | {check['mismatched']} |"
                    if r is many else " | | | |")
            lines.append(f"| {result['database']} ({locks[result['database']]}) | "
                         f"{r['claimers']} | {r['claims']} | {r['wall']:.1f} | "
                         f"{r['per_second']:.0f} | {r['p50']:.1f} | {r['p99']:.1f} | {tail}")
        if check["not_failed"]:
            lines.append(f"\n{result['database']}: {check['not_failed']} jobs did not end "
                         "failed (unexpected).")
    if not any(r["database"] == "PostgreSQL" for r in results):
        lines.append("\nPostgreSQL: not measured (set GPDMP_BENCH_POSTGRES_URL to a reachable "
                     "server; `make bench` points it at 127.0.0.1:5432/test).")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
