"""Service benchmark: /predict vs /health under load, insert+refit latency at K = 10, 100, 1000,
a mix of every endpoint at 10 / 50 / 200 concurrent clients, and the cost of durable SQLite
commits (synchronous=FULL vs NORMAL).

Run: ``python -m benchmarks service`` (about 8-12 minutes). A real uvicorn server (one process,
``gpdmp-service serve``) on a temporary SQLite file, and on PostgreSQL when it answers; load
from ``wrk`` (installed with apt-get if missing and possible) or else from the asyncio load
generator below, 32 connections; the mixed load from the asyncio generator (wrk sends one
request kind per run). Results: benchmarks/results/service.md.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import os
import re
import shutil
import statistics
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import AnyStr, TypedDict

import httpx
import numpy as np

from benchmarks._env import write_results
from gpdmp.worker.local import LocalService

REPO = Path(__file__).resolve().parents[1]
CONNECTIONS = 32
LOAD_SECONDS = 8
K_LEVELS = (10, 100, 1000)
INSERTS_PER_LEVEL = 40
TARGET_RATIO = 0.5
TARGET_INSERT_P50_MS = 50.0
PATHS = ("/health", "/predict?length=0.4")
LOCKS = {"SQLite": "BEGIN IMMEDIATE", "PostgreSQL": "SELECT ... FOR UPDATE on the skill row"}
DATABASES = {"SQLite": "default SQLite file in WAL mode",
             "PostgreSQL": "PostgreSQL 15 on this machine, per-skill row lock"}


# ---- load generators ----------------------------------------------------------------------------

def _ensure_wrk() -> str | None:
    path = shutil.which("wrk")
    if path or os.geteuid() != 0 or not shutil.which("apt-get"):
        return path
    print("installing wrk with apt-get ...", flush=True)
    subprocess.run(["apt-get", "install", "-y", "-qq", "wrk"], capture_output=True, check=False,
                   env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
    return shutil.which("wrk")


_UNITS = {"us": 1e-3, "ms": 1.0, "s": 1e3}


class Load(TypedDict):
    """One load run: requests/s, latency quantiles (ms), non-2xx answers, wrk's socket errors."""

    rps: float
    p50: float
    p99: float
    bad: float
    socket_errors: str


def _found(match: re.Match[AnyStr] | None) -> re.Match[AnyStr]:
    """A match in output of a known format; its absence is a bug of the benchmark."""
    if match is None:
        raise RuntimeError("unexpected output format")
    return match


def _ms(text: str) -> float:
    number, unit = _found(re.fullmatch(r"([\d.]+)(us|ms|s)", text)).groups()
    return float(number) * _UNITS[unit]


def run_wrk(wrk: str, url: str, seconds: int) -> Load:
    out = subprocess.run(
        [wrk, "-t1", f"-c{CONNECTIONS}", f"-d{seconds}s", "--latency", url],
        capture_output=True, text=True, check=True,
    ).stdout
    non_2xx = re.search(r"Non-2xx or 3xx responses: (\d+)", out)
    errors = re.search(r"Socket errors: .*", out)
    return {
        "rps": float(_found(re.search(r"Requests/sec:\s+([\d.]+)", out)).group(1)),
        "p50": _ms(_found(re.search(r"\s50%\s+(\S+)", out)).group(1)),
        "p99": _ms(_found(re.search(r"\s99%\s+(\S+)", out)).group(1)),
        "bad": float(non_2xx.group(1)) if non_2xx else 0.0,
        "socket_errors": errors.group(0) if errors else "",
    }


async def _load_async(host: str, port: int, path: str, seconds: float) -> Load:
    """Minimal HTTP/1.1 keep-alive load: CONNECTIONS connections, one request in flight each.
    A ``{n}`` in ``path`` becomes a number counted up per request (no two requests alike)."""
    request = f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n"
    latencies: list[float] = []
    bad = 0
    deadline = time.perf_counter() + seconds
    numbers = itertools.count()
    fixed = None if "{n}" in path else request.encode()

    async def connection() -> None:
        nonlocal bad
        reader, writer = await asyncio.open_connection(host, port)
        while time.perf_counter() < deadline:
            start = time.perf_counter()
            writer.write(fixed or request.replace("{n}", f"{next(numbers):07d}").encode())
            head = await reader.readuntil(b"\r\n\r\n")
            length = int(_found(re.search(rb"(?i)content-length:\s*(\d+)", head)).group(1))
            await reader.readexactly(length)
            latencies.append((time.perf_counter() - start) * 1e3)
            bad += not head.startswith(b"HTTP/1.1 2")
        writer.close()

    began = time.perf_counter()
    await asyncio.gather(*(connection() for _ in range(CONNECTIONS)))
    elapsed = time.perf_counter() - began
    q = np.percentile(latencies, [50, 99])
    return {"rps": len(latencies) / elapsed, "p50": float(q[0]), "p99": float(q[1]),
            "bad": float(bad), "socket_errors": ""}


def run_load(wrk: str | None, base: str, path: str, seconds: int) -> Load:
    if wrk and "{n}" not in path:
        return run_wrk(wrk, base + path, seconds)
    host, port = base.removeprefix("http://").split(":")
    return asyncio.run(_load_async(host, int(port), path, seconds))


# ---- mixed load: every endpoint, many clients ----------------------------------------------------

MIX_CLIENTS = (10, 50, 200)
MIX_SECONDS = 8
MIX_TIMEOUT_S = 30.0  # a request unanswered this long counts as an error (the old freeze)
HEALTH_PROBE_S = 0.25


def _request(host: str, port: int, method: str, path: str, body: bytes = b"") -> bytes:
    head = f"{method} {path} HTTP/1.1\r\nHost: {host}:{port}\r\n"
    if body:
        head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
    return head.encode() + b"\r\n" + body


def mix_requests(host: str, port: int, rng: np.random.Generator) -> list[tuple[str, bytes]]:
    """One cycle of the mix: reads of every kind and one insert in ten requests."""
    import json

    gets = ["/model/history?limit=1000", "/health", "/predict?length=0.4",
            "/predict?length=0.35&include=trajectory", "/primitives?limit=50", "/model",
            "/skills", "/predict?length=0.41&method=nearest", "/primitives/1"]
    out = [(path.split("?")[0], _request(host, port, "GET", path)) for path in gets]
    out.append(("POST /primitives",
                _request(host, port, "POST", "/primitives", json.dumps(body(rng)).encode())))
    return out


async def _mixed_load_async(host: str, port: int, n_clients: int, seconds: float,
                            rng: np.random.Generator) -> dict[str, float]:
    """n_clients keep-alive connections cycling through the mix, one request in flight each,
    plus a probe timing /health on a connection of its own."""
    requests = mix_requests(host, port, rng)
    latencies: list[float] = []
    health: list[float] = []
    counts = {"5xx": 0, "other_non_2xx": 0, "errors": 0}
    deadline = time.perf_counter() + seconds

    async def exchange(reader, writer, request: bytes) -> tuple[bytes, float]:
        start = time.perf_counter()
        writer.write(request)
        head = await reader.readuntil(b"\r\n\r\n")
        length = int(_found(re.search(rb"(?i)content-length:\s*(\d+)", head)).group(1))
        await reader.readexactly(length)
        return head, (time.perf_counter() - start) * 1e3

    async def connection(offset: int) -> None:
        reader, writer = await asyncio.open_connection(host, port)
        i = offset
        while time.perf_counter() < deadline:
            _, request = requests[i % len(requests)]
            i += 1
            try:
                head, ms = await asyncio.wait_for(exchange(reader, writer, request),
                                                  MIX_TIMEOUT_S)
            except (TimeoutError, OSError, asyncio.IncompleteReadError):
                counts["errors"] += 1
                writer.close()
                reader, writer = await asyncio.open_connection(host, port)
                continue
            latencies.append(ms)
            status = int(head[9:12])
            if status >= 500:
                counts["5xx"] += 1
            elif status >= 300 and status != 404:  # /primitives/1 may be retracted: 404 is fine
                counts["other_non_2xx"] += 1
        writer.close()

    async def probe() -> None:
        reader, writer = await asyncio.open_connection(host, port)
        request = _request(host, port, "GET", "/health")
        while time.perf_counter() < deadline:
            try:
                _, ms = await asyncio.wait_for(exchange(reader, writer, request), MIX_TIMEOUT_S)
                health.append(ms)
            except (TimeoutError, OSError, asyncio.IncompleteReadError):
                health.append(MIX_TIMEOUT_S * 1e3)
                writer.close()
                reader, writer = await asyncio.open_connection(host, port)
            await asyncio.sleep(HEALTH_PROBE_S)
        writer.close()

    began = time.perf_counter()
    await asyncio.gather(probe(), *(connection(i) for i in range(n_clients)))
    elapsed = time.perf_counter() - began
    q = np.percentile(latencies, [50, 99]) if latencies else [math.nan, math.nan]
    hq = np.percentile(health, [50, 99]) if health else [math.nan, math.nan]
    return {"rps": len(latencies) / elapsed, "p50": float(q[0]), "p99": float(q[1]),
            "max": max(latencies, default=math.nan), "n": len(latencies),
            "health_p50": float(hq[0]), "health_p99": float(hq[1]), **counts}


def mixed_load(base: str, rng: np.random.Generator) -> dict[int, dict[str, float]]:
    host, port = base.removeprefix("http://").split(":")
    return {n: asyncio.run(_mixed_load_async(host, int(port), n, MIX_SECONDS, rng))
            for n in MIX_CLIENTS}


# ---- durability: synchronous=FULL vs NORMAL on SQLite ----------------------------------------

SYNC_INSERTS = 100
SYNC_ROUNDS = 2


def synchronous_cost(tmp: Path, rng: np.random.Generator) -> dict[str, list[float]]:
    """Sequential inserts on a fresh SQLite file per setting, alternating FULL / NORMAL rounds
    (the disk is shared with the other work on this machine and drifts)."""
    times: dict[str, list[float]] = {"FULL": [], "NORMAL": []}
    for round_ in range(SYNC_ROUNDS):
        for mode in times:
            data = tmp / f"sync-{mode}-{round_}"
            with LocalService({"GPDMP_DATA_DIR": str(data), "GPDMP_SQLITE_SYNCHRONOUS": mode}
                              ) as server, httpx.Client(base_url=server.url, timeout=60) as http:
                for _ in range(10):  # warm-up: caches, first versions
                    insert(http, rng)
                times[mode] += [insert(http, rng) for _ in range(SYNC_INSERTS // SYNC_ROUNDS)]
    return times


# ---- server and data ----------------------------------------------------------------------------

def postgres_schema(tag: str = "") -> tuple[str, Callable[[], None]] | None:
    """A fresh schema on GPDMP_BENCH_POSTGRES_URL (or the tests' URL) and its cleanup, or None;
    ``tag`` tells apart several schemas of one run."""
    base = os.environ.get("GPDMP_BENCH_POSTGRES_URL") or os.environ.get("GPDMP_TEST_POSTGRES_URL")
    if not base:
        return None
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    schema = f"gpdmp_bench_{os.getpid()}{tag}"
    admin = create_engine(base, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as connection:
            connection.execute(text(f'CREATE SCHEMA "{schema}"'))
    except Exception as exc:  # unreachable: the SQLite figures still stand
        print(f"PostgreSQL part skipped: {exc}", flush=True)
        return None

    def drop() -> None:
        with admin.connect() as connection:
            connection.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()

    url = make_url(base).update_query_dict({"options": f"-csearch_path={schema}"})
    return url.render_as_string(hide_password=False), drop


def body(rng: np.random.Generator) -> dict:
    """A primitive at a random length whose weights follow a smooth quadratic trend plus noise."""
    length = float(rng.uniform(0.30, 0.45))
    s = np.linspace(0, 1, 55)
    y = 40 * np.sin(np.pi * s) * (1 + 8 * (length - 0.37) ** 2) + rng.normal(0, 0.5, 55)
    z = 10 * np.cos(np.pi * s) + rng.normal(0, 0.5, 55)
    return {"task": {"length": length}, "weights": {"y": y.tolist(), "z": z.tolist()},
            "source": "learned", "reward": 0.9, "rollouts": 30}


def insert(http: httpx.Client, rng: np.random.Generator) -> float:
    start = time.perf_counter()
    response = http.post("/primitives", json=body(rng))
    elapsed = (time.perf_counter() - start) * 1e3
    response.raise_for_status()
    return elapsed


def core_fit_ms(k: int, rng: np.random.Generator, repeats: int = 5) -> float:
    """The numerical core alone (select orders + fit) on K primitives, in this process."""
    from gpdmp.selection import SelectionSettings, fit_global_model

    try:  # the server runs BLAS single-threaded (gpdmp.service.cli); measure the core the same way
        from threadpoolctl import threadpool_limits
    except ImportError:
        threadpool_limits = None
    bodies = [body(rng) for _ in range(k)]
    tasks = np.array([[b["task"]["length"]] for b in bodies])
    weights = np.array([[b["weights"]["y"], b["weights"]["z"]] for b in bodies])
    times = []
    with threadpool_limits(1) if threadpool_limits else contextlib.nullcontext():
        for _ in range(repeats):
            start = time.perf_counter()
            fit_global_model(tasks, weights, SelectionSettings())
            times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def single_connection_ms(http: httpx.Client, path: str, n: int = 200) -> float:
    times = []
    for _ in range(n):
        start = time.perf_counter()
        http.get(path).raise_for_status()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


# ---- the benchmark ------------------------------------------------------------------------------

def measure(env: dict[str, str], wrk: str | None, rng: np.random.Generator) -> dict:
    """Fill one server's database up to each K, time inserts there, then load-test."""
    result: dict = {"inserts": {}, "loads": {}, "unloaded": {}, "fits": {}, "mixed": {}}
    with LocalService(env) as server:
        base = server.url
        with httpx.Client(base_url=base, timeout=60) as http:
            k = 0
            for level in K_LEVELS:
                while k < level:
                    insert(http, rng)
                    k += 1
                print(f"  K = {k}: inserts ...", flush=True)
                result["inserts"][level] = [insert(http, rng) for _ in range(INSERTS_PER_LEVEL)]
                k += INSERTS_PER_LEVEL
                result["fits"][level] = core_fit_ms(level, rng)
                http.get("/predict", params={"length": 0.4}).raise_for_status()  # warm cache
                result["unloaded"][level] = {p: single_connection_ms(http, p) for p in PATHS}
                print(f"  K = {k}: load ...", flush=True)
                runs: dict[str, list[Load]] = {p: [] for p in PATHS}
                # Interleaved, two runs each: the machine is shared and drifts between runs.
                for _ in range(2):
                    for path in PATHS:
                        runs[path].append(run_load(wrk, base, path, LOAD_SECONDS // 2))
                result["loads"][level] = {p: _merge(r) for p, r in runs.items()}
            print(f"  K = {k}: mixed load, {MIX_CLIENTS} clients ...", flush=True)
            result["mixed"] = mixed_load(base, rng)
    return result


def main() -> None:
    wrk = _ensure_wrk()
    generator = "wrk 4.1 (-t1)" if wrk else "the asyncio raw-socket generator of bench_service.py"
    rng = np.random.default_rng(0)
    results = {}
    load_before = os.getloadavg()[1]
    with tempfile.TemporaryDirectory() as tmp:
        print("SQLite (default, embedded):", flush=True)
        results["SQLite"] = measure({"GPDMP_DATA_DIR": str(Path(tmp) / "data")}, wrk, rng)
        print("SQLite: synchronous=FULL vs NORMAL ...", flush=True)
        sync_times = synchronous_cost(Path(tmp), rng)
    schema = postgres_schema()
    if schema:
        url, drop = schema
        try:
            from gpdmp.service.migrate import upgrade

            upgrade(url)  # PostgreSQL: migrations are a separate step
            print("PostgreSQL:", flush=True)
            results["PostgreSQL"] = measure({"GPDMP_DATABASE_URL": url}, wrk, rng)
        finally:
            drop()
    # The machine is shared: say how busy it was, so that figures of two runs are not compared
    # blindly (ratios within a run still are).
    body_md = (f"Load average (5 min) of this 2-core machine: {load_before:.1f} at the start, "
               f"{os.getloadavg()[1]:.1f} at the end (other work ran beside the benchmark).\n\n")
    body_md += "\n\n".join(report(name, generator, **r) for name, r in results.items())
    body_md += "\n\n" + durability_report(sync_times)
    if "PostgreSQL" not in results:
        body_md += ("\n\nPostgreSQL: not measured (set GPDMP_BENCH_POSTGRES_URL to a reachable "
                    "server; `make bench` points it at 127.0.0.1:5432/test).")
    path = write_results("service.md", "Service benchmark", body_md)
    print(f"wrote {path}")


def _merge(runs: list[Load]) -> dict[str, float]:
    return {"rps": statistics.mean(r["rps"] for r in runs),
            "p50": statistics.mean(r["p50"] for r in runs),
            "p99": max(r["p99"] for r in runs),
            "bad": sum(r["bad"] for r in runs)}


def mixed_report(mixed: dict[int, dict[str, float]]) -> list[str]:
    lines = [
        "",
        "### every endpoint at once: 10 / 50 / 200 concurrent clients",
        "",
        f"Each client is one keep-alive connection cycling through `/model/history?limit=1000`, "
        "`/health`, `/predict` (model, `nearest`, `include=trajectory`), `/primitives?limit=50`, "
        "`/primitives/1`, `/model`, `/skills` and one `POST /primitives` in ten requests, one "
        f"request in flight, {MIX_SECONDS} s per level (asyncio raw-socket generator in one "
        f"process on the same 2 cores). A request unanswered after {MIX_TIMEOUT_S:.0f} s counts "
        f"as an error. A probe times `/health` every {HEALTH_PROBE_S} s on its own connection.",
        "",
        "| clients | req/s | p50 ms | p99 ms | max ms | 5xx | errors (timeouts, resets) | "
        "/health p50 ms | /health p99 ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for n, r in mixed.items():
        lines.append(f"| {n} | {r['rps']:.0f} | {r['p50']:.1f} | {r['p99']:.1f} | "
                     f"{r['max']:.0f} | {r['5xx']} | {r['errors']} | {r['health_p50']:.1f} | "
                     f"{r['health_p99']:.1f} |")
    return lines


def durability_report(times: dict[str, list[float]]) -> str:
    stats = {mode: np.percentile(t, [50, 99]) for mode, t in times.items()}
    ratio = stats["FULL"][0] / stats["NORMAL"][0]
    lines = [
        "## SQLite durability: synchronous=FULL (default) vs NORMAL",
        "",
        f"{len(times['FULL'])} sequential `POST /primitives` per setting at small K (insert, "
        f"refit, new model version, commit), {SYNC_ROUNDS} alternating rounds on fresh files, "
        "WAL mode both. FULL fsyncs the WAL on every commit: an acknowledged write survives "
        "power loss. NORMAL is consistent after a crash but may lose the last commits.",
        "",
        "| synchronous | p50 ms | p99 ms |",
        "|---|---|---|",
    ]
    for mode, (p50, p99) in stats.items():
        lines.append(f"| {mode} | {p50:.1f} | {p99:.1f} |")
    lines += ["", f"FULL / NORMAL p50: {ratio:.2f}x."]
    return "\n".join(lines)


def report(database, generator, inserts, loads, unloaded, fits, mixed) -> str:
    lines = [
        f"## {database}",
        "",
        f"One uvicorn process (`gpdmp-service serve`, {DATABASES[database]}) on the same "
        f"2-core machine as the load generator ({generator}, {CONNECTIONS} connections, "
        f"2 x {LOAD_SECONDS // 2} s per endpoint, interleaved). `/predict` serves the cached "
        "current model version (one indexed read of the skill's current version per request) "
        "and returns 2 x 55 weights; `/health` runs `SELECT 1`.",
        "",
        "### /predict vs /health under load",
        "",
        "| K | endpoint | req/s | p50 ms | p99 ms | non-2xx | ratio predict/health "
        f"(target >= {TARGET_RATIO}) |",
        "|---|---|---|---|---|---|---|",
    ]
    for level, by_path in loads.items():
        health, predict = by_path["/health"], by_path["/predict?length=0.4"]
        ratio = predict["rps"] / health["rps"]
        verdict = "met" if ratio >= TARGET_RATIO else "MISSED"
        for name, r in (("/health", health), ("/predict", predict)):
            cell = f"{ratio:.2f} ({verdict})" if name == "/predict" else ""
            lines.append(f"| {level} | {name} | {r['rps']:.0f} | {r['p50']:.1f} | "
                         f"{r['p99']:.1f} | {r['bad']:.0f} | {cell} |")
    lines += [
        "",
        "Single connection, unloaded (median of 200 sequential requests, httpx client):",
        "",
        "| K | /health ms | /predict ms |",
        "|---|---|---|",
    ]
    for level, r in unloaded.items():
        lines.append(f"| {level} | {r['/health']:.2f} | {r['/predict?length=0.4']:.2f} |")
    lines += [
        "",
        "### insert + refit latency",
        "",
        f"{INSERTS_PER_LEVEL} sequential `POST /primitives` starting at K primitives "
        f"(client-measured: HTTP, validation, the write transaction ({LOCKS[database]}), "
        "reselecting and refitting every order with every criterion, storing the new model "
        "version, commit). `core fit` is `fit_global_model` alone on K primitives.",
        "",
        f"| K | p50 ms | p99 ms | max ms | core fit ms | p50 <= {TARGET_INSERT_P50_MS:.0f} ms |",
        "|---|---|---|---|---|---|",
    ]
    for level, times in inserts.items():
        p50, p99 = np.percentile(times, [50, 99])
        verdict = "met" if p50 <= TARGET_INSERT_P50_MS else "MISSED"
        lines.append(f"| {level} | {p50:.1f} | {p99:.1f} | {max(times):.1f} | "
                     f"{fits[level]:.1f} | {verdict if level == 1000 else ''} |")
    first, last = K_LEVELS[0], K_LEVELS[-1]
    grow_insert = np.median(inserts[last]) / np.median(inserts[first])
    rps = {level: loads[level]["/predict?length=0.4"]["rps"] for level in (first, last)}
    grow_predict = rps[last] / rps[first]
    lines += [
        "",
        "### growth with K",
        "",
        f"- insert + refit p50 grows {grow_insert:.1f}x from K = {first} to K = {last}; the "
        f"core's fit alone grows from {fits[first]:.1f} to {fits[last]:.1f} ms (selection over "
        "every admissible order and criterion). The rest is HTTP, JSON and the "
        "model-version row, which stores the K primitive ids; the server keeps the current "
        "version's stacked weights in memory, so an insert does not reload K rows.",
        f"- /predict throughput at K = {last} is {grow_predict:.2f}x that at K = {first}: a "
        "prediction evaluates the stored polynomial (J x N coefficients), whatever K is.",
    ]
    lines += mixed_report(mixed)
    return "\n".join(lines)


if __name__ == "__main__":
    main()
