"""Memory benchmark: the service's RSS before, during and after a mixed load.

Run: ``python -m benchmarks memory`` (about 3 minutes). A real server (``gpdmp-service serve``,
one process) on a temporary SQLite file with 30 primitives; then CLIENTS keep-alive clients for
SECONDS s cycling through reads of every kind, predictions with every method (model, nearest,
lwr, gpr) and one insert in ten requests (each insert makes a new model version); then IDLE s
without requests. RSS of the server process (VmRSS) sampled every second. Results:
benchmarks/results/memory.md.
"""

from __future__ import annotations

import asyncio
import json
import re
import tempfile
import time

import httpx
import numpy as np

from benchmarks._env import write_results
from benchmarks.bench_service import _found, _request, body
from gpdmp.worker.local import LocalService

SECONDS = 60
CLIENTS = 50
IDLE = 40
TARGET = 1.5
GETS = ("/model/history?limit=1000", "/health", "/predict?length=0.4",
        "/predict?length=0.35&include=trajectory", "/primitives?limit=50", "/model", "/skills",
        "/predict?length=0.41&method=nearest", "/predict?length=0.38&method=lwr",
        "/predict?length=0.36&method=gpr", "/primitives/1")


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


async def _load(host: str, port: int, pid: int, samples: list[float]) -> dict[str, int]:
    rng = np.random.default_rng(0)
    deadline = time.perf_counter() + SECONDS
    counts = {"requests": 0, "inserts": 0, "5xx": 0}

    async def client(i: int) -> None:
        reader, writer = await asyncio.open_connection(host, port)
        while time.perf_counter() < deadline:
            insert = i % 10 == 0
            request = (_request(host, port, "POST", "/primitives", json.dumps(body(rng)).encode())
                       if insert else _request(host, port, "GET", GETS[i % len(GETS)]))
            i += 1
            writer.write(request)
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 60)
            length = int(_found(re.search(rb"(?i)content-length:\s*(\d+)", head)).group(1))
            await reader.readexactly(length)
            counts["requests"] += 1
            counts["inserts"] += insert
            counts["5xx"] += int(head[9:12]) >= 500
        writer.close()

    async def sampler() -> None:
        while time.perf_counter() < deadline:
            samples.append(rss_mb(pid))
            await asyncio.sleep(1)

    await asyncio.gather(sampler(), *(client(i) for i in range(CLIENTS)))
    return counts


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{tmp}/memory.sqlite3"
        with LocalService({"GPDMP_DATABASE_URL": url}) as server:
            assert server.proc is not None
            pid = server.proc.pid
            rng = np.random.default_rng(1)
            with httpx.Client(base_url=server.url, timeout=60) as http:
                for _ in range(30):
                    http.post("/primitives", json=body(rng)).raise_for_status()
                http.get("/predict", params={"length": 0.4}).raise_for_status()
            start = rss_mb(pid)
            host, port = server.url.removeprefix("http://").split(":")
            samples: list[float] = []
            print(f"memory: {CLIENTS} clients for {SECONDS} s ...", flush=True)
            counts = asyncio.run(_load(host, int(port), pid, samples))
            end = rss_mb(pid)
            time.sleep(IDLE)
            after = rss_mb(pid)
    lines = [
        "## RSS before, during and after a mixed load", "",
        f"One server process on SQLite with 30 primitives; {CLIENTS} keep-alive clients for "
        f"{SECONDS} s cycling through {', '.join(f'`{g}`' for g in GETS)} and one "
        f"`POST /primitives` in ten requests (each a new model version, so every baseline is "
        f"fitted again); then {IDLE} s idle. RSS (VmRSS) of the server process.", "",
        "| requests | inserts | 5xx | RSS start MB | peak MB | end of load MB | "
        f"after {IDLE} s idle MB | after / start | <= {TARGET}x |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| {counts['requests']:,} | {counts['inserts']:,} | {counts['5xx']} | {start:.0f} | "
        f"{max(samples):.0f} | {end:.0f} | {after:.0f} | {after / start:.2f}x | "
        f"{'met' if after <= TARGET * start else 'MISSED'} |", "",
        "What brings it back (issue 19): of a baseline method only the newest version's "
        "predictor per skill is cached (every version's had filled the predictor cache's "
        "256 MB); at most 2 malloc arenas (glibc's default gives each of up to 8 x cores "
        "threads its own); and once the process is idle for 10 s its heap is trimmed "
        "(`gc.collect`, `malloc_trim`; `memory_trim` in the log with RSS before and after).",
    ]
    path = write_results("memory.md", "Memory benchmark", "\n".join(lines))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
