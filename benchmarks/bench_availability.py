"""Availability benchmark (issue 19, protocol availability-2 in
benchmarks/results/availability_protocol.md): a mixed 200-client load, a slow-body attack
beside a /health probe, and /predict and /primitives?limit=50 against a bare FastAPI app.

Run: ``python -m benchmarks availability`` (about 4 minutes; ``GPDMP_BENCH_MIX_SECONDS=15`` on
a loaded machine). A real server (``gpdmp-service serve``, one process) on a temporary SQLite
file with 30 primitives. Results: benchmarks/results/availability.md.

``GPDMP_BENCH_AGAINST=<git revision>`` adds the mixed load side by side with that revision's
service (its ``gpdmp`` package from ``git archive``, first on the server's PYTHONPATH, in this
environment): SIDE_ROUNDS alternating rounds each, in one run, since this shared machine's
absolute rates vary about 2x from run to run.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx
import numpy as np

from benchmarks._env import write_results
from benchmarks.bench_memory import rss_mb
from benchmarks.bench_service import Load, _found, _request, body, run_load
from gpdmp.worker.local import LocalService, free_port

CLIENTS = 200
MIX_SECONDS = int(os.environ.get("GPDMP_BENCH_MIX_SECONDS", "30"))
BOUND_S, OWN_WORK_S = 2.0, 1.0  # GPDMP_OVERLOAD_WAIT_S's default; the protocol's allowance
IDLE_S = 40
HEALTH_EVERY_S = 0.25
ATTACKERS, ATTACK_SECONDS, BYTE_EVERY_S = 300, 30, 3.0
PROBE_TIMEOUT_S = 2.0
ROUND_SECONDS, ROUNDS = 5, 2
TARGET_RATIO = 0.8
AGAINST = os.environ.get("GPDMP_BENCH_AGAINST")
SIDE_ROUNDS, SIDE_SECONDS = 2, 20


def _ratio_runs(cached: str, uncached: str) -> list[tuple[str, str, str]]:
    """(path, response cache, server) of the side-by-side runs: the protocol's two ("on"),
    then each path computed on every request."""
    return [("/predict?length=0.4", "on", cached),
            ("/predict?length=0.4{n}", "on, never a repeat", cached),
            ("/primitives?limit=50", "on", cached),
            ("/primitives?limit=50", "off", uncached)]
BASELINES = ("nearest", "lwr", "gpr")
GETS = ("/model/history?limit=1000", "/predict?length=0.4",
        "/predict?length=0.35&include=trajectory", "/primitives?limit=50", "/model", "/skills",
        "/predict?length=0.41&method=nearest", "/predict?length=0.38&method=lwr",
        "/predict?length=0.36&method=gpr", "/primitives/1")


async def _exchange(reader, writer, request: bytes) -> tuple[int, float]:
    start = time.perf_counter()
    writer.write(request)
    head = await reader.readuntil(b"\r\n\r\n")
    length = int(_found(re.search(rb"(?i)content-length:\s*(\d+)", head)).group(1))
    await reader.readexactly(length)
    return int(head[9:12]), time.perf_counter() - start


async def _health_probe(host: str, port: int, until: float, out: list[float | None]) -> None:
    """/health every HEALTH_EVERY_S on its own connection: seconds, or None (failed)."""
    request = _request(host, port, "GET", "/health")
    reader, writer = await asyncio.open_connection(host, port)
    while time.perf_counter() < until:
        try:
            status, seconds = await asyncio.wait_for(_exchange(reader, writer, request),
                                                     PROBE_TIMEOUT_S)
            out.append(seconds if status == 200 else None)
        except (TimeoutError, OSError, asyncio.IncompleteReadError):
            out.append(None)
            writer.close()
            reader, writer = await asyncio.open_connection(host, port)
        await asyncio.sleep(HEALTH_EVERY_S)
    writer.close()


async def _mixed(host: str, port: int, pid: int, seconds: float = MIX_SECONDS) -> dict:
    rng = np.random.default_rng(0)
    until = time.perf_counter() + seconds
    counts = {"requests": 0, "inserts": 0, "5xx": 0, "baseline_503": 0, "over": 0,
              "errors": 0}
    latencies: list[float] = []
    health: list[float | None] = []
    rss: list[float] = []
    by_request: Counter[str] = Counter()  # the non-baseline 5xx, by request and status

    async def client(i: int) -> None:
        reader, writer = await asyncio.open_connection(host, port)
        reads = i  # clients start at different reads
        while time.perf_counter() < until:
            insert = i % 10 == 0
            path = GETS[reads % len(GETS)]  # every read in turn (protocol availability-2)
            reads += not insert
            request = (_request(host, port, "POST", "/primitives",
                                json.dumps(body(rng)).encode())
                       if insert else _request(host, port, "GET", path))
            i += 1
            try:
                status, seconds = await asyncio.wait_for(_exchange(reader, writer, request), 60)
            except (TimeoutError, OSError, asyncio.IncompleteReadError):
                counts["errors"] += 1
                writer.close()
                reader, writer = await asyncio.open_connection(host, port)
                continue
            latencies.append(seconds)
            counts["requests"] += 1
            counts["inserts"] += insert
            counts["over"] += seconds > BOUND_S + OWN_WORK_S
            if status >= 500:
                baseline = not insert and any(f"method={m}" in path for m in BASELINES)
                counts["baseline_503" if baseline and status == 503 else "5xx"] += 1
                if not (baseline and status == 503):
                    what = "POST /primitives" if insert else f"GET {path}"
                    by_request[f"{what}: {status}"] += 1
        writer.close()

    async def sampler() -> None:
        while time.perf_counter() < until:
            rss.append(rss_mb(pid))
            await asyncio.sleep(1)

    began = time.perf_counter()
    await asyncio.gather(sampler(), _health_probe(host, port, until, health),
                         *(client(i) for i in range(CLIENTS)))
    elapsed = time.perf_counter() - began
    ok = [h for h in health if h is not None]
    return {**counts, "rps": counts["requests"] / elapsed,
            "p50": float(np.percentile(latencies, 50)), "p99": float(np.percentile(latencies, 99)),
            "max": max(latencies), "health_p99": float(np.percentile(ok, 99)) if ok else None,
            "health_failed": len(health) - len(ok), "rss_peak": max(rss),
            "5xx_by_request": dict(by_request.most_common())}


async def _attack(host: str, port: int) -> dict:
    until = time.perf_counter() + ATTACK_SECONDS
    head = _request(host, port, "POST", "/primitives").replace(
        b"\r\n\r\n", b"\r\nContent-Type: application/json\r\nContent-Length: 100000\r\n\r\n")
    counts = {"connections": 0, "408": 0, "other": 0}
    health: list[float | None] = []

    async def attacker() -> None:
        while time.perf_counter() < until:
            try:
                reader, writer = await asyncio.open_connection(host, port)
                counts["connections"] += 1
                writer.write(head)
                answer = asyncio.ensure_future(reader.read(64))
                while time.perf_counter() < until and not answer.done():
                    writer.write(b" ")
                    await asyncio.wait([answer], timeout=BYTE_EVERY_S)
                if answer.done():
                    data = answer.result()
                    counts["408" if data.startswith(b"HTTP/1.1 408") else "other"] += 1
                else:
                    answer.cancel()
                writer.close()
            except OSError:
                await asyncio.sleep(0.1)

    await asyncio.gather(_health_probe(host, port, until, health),
                         *(attacker() for _ in range(ATTACKERS)))
    ok = [h for h in health if h is not None]
    return {**counts, "probes": len(health), "failed": len(health) - len(ok),
            "health_p99": float(np.percentile(ok, 99)) if ok else None}


def _bare_server(payloads: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    code = ("import uvicorn; from gpdmp.service.limits import HeadTimeoutH11Protocol; "
            f"uvicorn.run('benchmarks._bare_app:app', host='127.0.0.1', port={port}, "
            "http=HeadTimeoutH11Protocol, log_level='warning', access_log=False)")
    proc = subprocess.Popen([sys.executable, "-c", code],
                            env={**os.environ, "GPDMP_BARE_PAYLOADS": str(payloads)},
                            cwd=Path(__file__).resolve().parents[1])
    base = f"http://127.0.0.1:{port}"
    for _ in range(100):
        try:
            httpx.get(base + "/predict", timeout=1).raise_for_status()
            return proc, base
        except httpx.HTTPError:
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError("the bare app did not start")


def _side_by_side(service: str, bare: str, path: str) -> tuple[float, float]:
    """Median req/s of the service and of the bare app, alternating rounds."""
    ours: list[Load] = []
    theirs: list[Load] = []
    for _ in range(ROUNDS):
        ours.append(run_load(None, service, path, ROUND_SECONDS))
        theirs.append(run_load(None, bare, path, ROUND_SECONDS))
    bad = [r["bad"] for r in ours if r["bad"]]
    if bad:  # an error answer is no throughput
        raise RuntimeError(f"{path}: {sum(bad):.0f} answers of the service were not 2xx")
    return (float(np.median([r["rps"] for r in ours])),
            float(np.median([r["rps"] for r in theirs])))


def _filled(env: dict[str, str], tmp: str) -> LocalService:
    """A started server on a fresh SQLite file in ``tmp`` holding 30 primitives."""
    server = LocalService({"GPDMP_DATABASE_URL": f"sqlite:///{tmp}/avail.sqlite3", **env})
    server.start()
    try:
        rng = np.random.default_rng(1)
        with httpx.Client(base_url=server.url, timeout=60) as http:
            for _ in range(30):
                http.post("/primitives", json=body(rng)).raise_for_status()
    except BaseException:
        server.close()
        raise
    return server


def _side_by_side_mix(revision: str) -> list[str]:
    """The mixed load on this tree's service and on ``revision``'s, alternating rounds."""
    with tempfile.TemporaryDirectory() as code:
        archive = subprocess.run(["git", "archive", revision, "gpdmp"], check=True,
                                 capture_output=True, cwd=Path(__file__).resolve().parents[1])
        subprocess.run(["tar", "-x", "-C", code], input=archive.stdout, check=True)
        rows = []
        for round_ in range(SIDE_ROUNDS):
            for name, env in ((revision, {"PYTHONPATH": code}), ("this tree", {})):
                print(f"availability: mix side by side, round {round_ + 1}, {name} ...",
                      flush=True)
                with tempfile.TemporaryDirectory() as tmp, _filled(env, tmp) as server:
                    assert server.proc is not None
                    host, port = server.url.removeprefix("http://").split(":")
                    m = asyncio.run(_mixed(host, int(port), server.proc.pid, SIDE_SECONDS))
                hp99 = m["health_p99"]
                rows.append(f"| {round_ + 1} | {name} | {m['rps']:.0f} | {m['5xx']} | "
                            f"{m['baseline_503']} | {m['p50'] * 1e3:.0f} | "
                            f"{'-' if hp99 is None else f'{hp99 * 1e3:.0f}'} |")
    return ["", f"## The mixed load side by side with {revision}", "",
            f"{CLIENTS} clients for {SIDE_SECONDS} s per round, each round on a fresh database "
            "of 30 primitives, the two services alternating (`GPDMP_BENCH_AGAINST`).", "",
            "| round | service | req/s | 5xx (not baselines) | baseline 503 | p50 ms | "
            "/health p99 ms |", "|---|---|---|---|---|---|---|", *rows]


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        with _filled({}, tmp) as server:
            assert server.proc is not None
            pid = server.proc.pid
            host, port = server.url.removeprefix("http://").split(":")
            with httpx.Client(base_url=server.url, timeout=60) as http:
                payloads = {"/predict": http.get("/predict?length=0.4").json(),
                            "/primitives": http.get("/primitives?limit=50").json()}
            path = Path(tmp) / "payloads.json"
            path.write_text(json.dumps(payloads))
            print("availability: /predict and /primitives against a bare app ...", flush=True)
            bare, bare_url = _bare_server(path)
            # The same database served again with the response cache off: every request
            # computed, as for a client whose queries never repeat.
            uncached = LocalService({"GPDMP_DATABASE_URL": f"sqlite:///{tmp}/avail.sqlite3",
                                     "GPDMP_RESPONSE_CACHE_BYTES": "0"})
            try:
                uncached.start()
                ratios = {(p, how): _side_by_side(url, bare_url, p)
                          for p, how, url in _ratio_runs(server.url, uncached.url)}
            finally:
                uncached.stop()
                bare.kill()
                bare.wait()
            print(f"availability: slow-body attack, {ATTACKERS} sockets ...", flush=True)
            attack = asyncio.run(_attack(host, int(port)))
            time.sleep(2)
            before = rss_mb(pid)
            print(f"availability: {CLIENTS} clients for {MIX_SECONDS} s ...", flush=True)
            mixed = asyncio.run(_mixed(host, int(port), pid))
            time.sleep(IDLE_S)
            after = rss_mb(pid)

    def verdict(ok: bool) -> str:
        return "met" if ok else "MISSED"

    hp99, ap99 = mixed["health_p99"], attack["health_p99"]
    lines = [
        "Protocol availability-2 (benchmarks/results/availability_protocol.md); one server "
        "process, SQLite, default settings, 30 primitives stored first; run once with `nice` on "
        "the shared machine.", "",
        f"## Mixed load: {CLIENTS} clients for {MIX_SECONDS} s", "",
        f"Every read, predictions with every method, one insert in ten requests; over the "
        f"bound = answered later than {BOUND_S:g} s + {OWN_WORK_S:g} s.", "",
        "| requests | req/s | inserts | 5xx (not baselines) | baseline 503 (being fitted) | "
        "connection errors | p50 ms | p99 ms | max s | over the bound | /health p99 ms | "
        "/health failed | RSS before MB | peak MB | after 40 s MB |",
        "|" + "---|" * 15,
        f"| {mixed['requests']:,} | {mixed['rps']:.0f} | {mixed['inserts']:,} | {mixed['5xx']} | "
        f"{mixed['baseline_503']} | {mixed['errors']} | {mixed['p50'] * 1e3:.0f} | "
        f"{mixed['p99'] * 1e3:.0f} | {mixed['max']:.2f} | {mixed['over']} | "
        f"{'-' if hp99 is None else f'{hp99 * 1e3:.0f}'} | {mixed['health_failed']} | "
        f"{before:.0f} | {mixed['rss_peak']:.0f} | {after:.0f} |", "",
        f"- 0 5xx beside the baselines: {verdict(mixed['5xx'] == 0)}; 0 over the bound: "
        f"{verdict(mixed['over'] == 0 and mixed['errors'] == 0)}; /health p99 < 250 ms: "
        f"{verdict(hp99 is not None and hp99 < 0.25 and mixed['health_failed'] == 0)}; "
        f"RSS after <= 1.5x before: {verdict(after <= 1.5 * before)} ({after / before:.2f}x).",
        "- the 5xx beside the baselines, by request: "
        + (", ".join(f"{k} x {n}" for k, n in mixed["5xx_by_request"].items()) or "none") + ".",
        "",
        f"## Slow-body attack: {ATTACKERS} sockets, a body byte every {BYTE_EVERY_S:g} s, "
        f"{ATTACK_SECONDS} s", "",
        "| attacking connections | answered 408 | answered otherwise | /health probes | "
        "failed probes | /health p99 ms |", "|---|---|---|---|---|---|",
        f"| {attack['connections']} | {attack['408']} | {attack['other']} | {attack['probes']} | "
        f"{attack['failed']} | "
        f"{'-' if ap99 is None else f'{ap99 * 1e3:.0f}'} |", "",
        f"- 0 failed probes: {verdict(attack['failed'] == 0)}.", "",
        "## Against a bare FastAPI app returning the same JSON", "",
        f"32 keep-alive connections, {ROUNDS} alternating rounds of {ROUND_SECONDS} s each "
        "(median req/s), the same uvicorn protocol class; the bare app's `async def` "
        "endpoint returns the parsed answer through FastAPI's default serialization. The "
        "protocol repeats one request, which the service answers from its response cache "
        "(gpdmp.service.responses) after the first. Beside the protocol's rows, not judged by "
        "it: `/predict` at a task no request asked before (`{n}`: a number counted up per "
        "request, so every one is computed, as for a robot asking new task parameters), and "
        "`/primitives` from a second server on the same database with "
        "`GPDMP_RESPONSE_CACHE_BYTES=0` (every request computed).", "",
        "| path | response cache | service req/s | bare req/s | ratio | >= 0.8x |",
        "|---|---|---|---|---|---|",
    ]
    for (p, how), (ours, theirs) in ratios.items():
        judged = verdict(ours / theirs >= TARGET_RATIO) if how == "on" else "(not judged)"
        lines.append(f"| `{p}` | {how} | {ours:.0f} | {theirs:.0f} | "
                     f"{ours / theirs:.2f}x | {judged} |")
    if AGAINST:
        lines += _side_by_side_mix(AGAINST)
    out = write_results("availability.md", "Availability benchmark", "\n".join(lines))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
