"""Growth benchmark: insert + refit p50 and bytes per insert at K = 1,000 / 10,000 / 100,000
primitives, on SQLite and PostgreSQL.

Run: ``python -m benchmarks growth`` (about 10-20 minutes, most of it building the databases).
Per backend and K: a fresh database migrated to head; K primitives of the default skill, their K
model versions (one insert each) and the skill's sufficient statistics written in bulk through
SQLAlchemy Core (what K inserts through the service would leave, in a fraction of the time);
then a real server (``gpdmp-service serve``, one process) and real ``POST /primitives``, timed
by the client: 10 warm-up inserts, then INSERTS timed ones. Bytes per insert: the database's
used bytes after the timed inserts less before, divided by INSERTS. Last, the statistics row is
deleted and one more insert timed: the one-off rebuild from the K primitives (what the first
write after migration 0007 costs). At K = 1,000 and 10,000 also the full path beside it: a twin
skill selecting by LOO (refitted on its stacked primitives with every criterion, as every insert
was before). Results: benchmarks/results/growth.md and growth_insert.png.
"""

from __future__ import annotations

import datetime as dt
import os
import sqlite3
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import numpy as np
from sqlalchemy import Engine, insert, select, text, update
from sqlalchemy.orm import Session

from benchmarks._env import write_results
from benchmarks.bench_service import body, postgres_schema
from gpdmp.constants import DEFAULT_SKILL
from gpdmp.selection import fit_global_model
from gpdmp.service.db import make_engine, write_session
from gpdmp.service.migrate import upgrade
from gpdmp.service.schemas import SkillCreate
from gpdmp.service.skills import (
    SkillSpec,
    bundled_definitions,
    create_skill,
    ensure_default_skills,
)
from gpdmp.service.tables import ModelVersion, Primitive, Skill, SufficientStatsRow
from gpdmp.stats import STATS_CRITERIA, SufficientStats
from gpdmp.worker.local import LocalService

K_LEVELS = (1_000, 10_000, 100_000)
WARMUP = 10
INSERTS = 40
CHUNK = 2_000
TARGET_P50_MS = 50.0
FULL_SKILL = "ball-in-cup-loo"
FULL_PATH_LEVELS = (1_000, 10_000)  # at 100,000 the core's full fit alone takes 2.6 s
FULL_INSERTS = 10
TABLES = ("skills", "primitives", "model_versions", "sufficient_stats", "idempotency_keys",
          "jobs", "validity_evaluations")


def _primitives(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Tasks [K] and weights [K, 2, 55] like benchmarks.bench_service.body's."""
    lengths = rng.uniform(0.30, 0.45, k)
    s = np.linspace(0, 1, 55)
    y = (40 * np.sin(np.pi * s)[None] * (1 + 8 * (lengths[:, None] - 0.37) ** 2)
         + rng.normal(0, 0.5, (k, 55)))
    z = 10 * np.cos(np.pi * s)[None] + rng.normal(0, 0.5, (k, 55))
    return lengths, np.stack([y, z], axis=1)


def _twin(engine: Engine) -> None:
    """The default skill selecting by LOO: the same data refitted on the stacked primitives with
    every criterion, as every insert was before the statistics (the full path)."""
    (default,) = [b for b in bundled_definitions() if b.name == DEFAULT_SKILL]
    data = default.model_dump()
    twin = SkillCreate.model_validate({**data, "name": FULL_SKILL,
                                       "selection": {**data["selection"], "criterion": "loo"}})
    with write_session(engine) as session:
        assert create_skill(session, twin) is not None


def build(engine: Engine, k: int, rng: np.random.Generator, skill: str = DEFAULT_SKILL,
          first_id: int = 0) -> float:
    """Fill ``skill`` with K primitives (ids first_id + 1...), K versions and its statistics;
    seconds."""
    started = time.perf_counter()
    now = dt.datetime.now(dt.UTC)
    with Session(engine) as session:
        spec = SkillSpec.of(session.scalars(select(Skill).where(Skill.name == skill)).one())
    assert spec.domain is not None
    lengths, weights = _primitives(rng, k)
    # Every version carries a real fit's JSON (of the first 1000), so rows have their size.
    head = min(k, 1000)
    model, result = fit_global_model(lengths[:head, None], weights[:head], spec.selection,
                                     STATS_CRITERIA, domain=spec.domain)
    fit = {"orders": result.to_dict(spec.dims)["orders"], "model": model.to_dict(),
           "selection_result": result.to_dict(spec.dims), "selection": spec.selection.to_dict()}
    lo, hi = np.minimum.accumulate(lengths), np.maximum.accumulate(lengths)
    for start in range(0, k, CHUNK):
        stop = min(k, start + CHUNK)
        with engine.begin() as connection:
            connection.execute(insert(Primitive), [
                {"id": first_id + i + 1, "skill_id": spec.id,
                 "task": {"length": float(lengths[i])},
                 "weights": spec.by_dim(weights[i]), "source": "learned", "reward": 0.9,
                 "rollouts": 30, "created_at": now} for i in range(start, stop)])
            connection.execute(insert(ModelVersion), [
                {"id": first_id + i + 1, "skill_id": spec.id, "version": i + 1,
                 "cause": "insert", "primitive_id": first_id + i + 1, "n_primitives": i + 1,
                 **fit,
                 "task_bounds": [[float(lo[i]), float(hi[i])]], "created_at": now}
                for i in range(start, stop)])
    stats = SufficientStats.from_primitives(spec.domain, lengths[:, None], weights,
                                            spec.selection.max_order)
    with engine.begin() as connection:
        connection.execute(update(Skill).where(Skill.id == spec.id)
                           .values(current_version=k))
        connection.execute(insert(SufficientStatsRow).values(
            skill_id=spec.id, version=k, data=stats.to_bytes(), updated_at=now))
        if engine.dialect.name == "postgresql":  # explicit ids: move the sequences past them
            for table in ("primitives", "model_versions"):
                connection.execute(text(
                    f"SELECT setval(pg_get_serial_sequence('{table}', 'id'), {first_id + k})"))
    return time.perf_counter() - started


def used_bytes(engine: Engine) -> int:
    """SQLite: pages in use (file less free list, after a checkpoint). PostgreSQL: every table
    of the schema with its indexes and TOAST, after VACUUM FULL (dead row versions, e.g. the
    statistics row's old ones, are what autovacuum reclaims; they are not counted)."""
    if engine.dialect.name == "sqlite":
        with sqlite3.connect(engine.url.database or "") as connection:
            connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            pages, free, size = (connection.execute(f"PRAGMA {p}").fetchone()[0]
                                 for p in ("page_count", "freelist_count", "page_size"))
        return (pages - free) * size
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as connection:
        # Named: a bare VACUUM FULL would lock every schema's tables of the database.
        connection.execute(text(f"VACUUM FULL {', '.join(TABLES)}"))
        return int(connection.execute(text(
            "SELECT sum(pg_total_relation_size(c.oid)) FROM pg_class c JOIN pg_namespace n "
            "ON n.oid = c.relnamespace WHERE n.nspname = current_schema() AND c.relkind = 'r'"
        )).scalar_one())


def _post(http: httpx.Client, rng: np.random.Generator, skill: str = DEFAULT_SKILL) -> float:
    started = time.perf_counter()
    response = http.post("/primitives", json={**body(rng), "skill": skill})
    elapsed = (time.perf_counter() - started) * 1e3
    response.raise_for_status()
    return elapsed


def backend(name: str, fresh: Callable[[], tuple[str, dict[str, str], Callable[[], None]]]
            ) -> list[dict]:
    """Every K level of one backend side by side: a database and a server per level, built
    first; then the timed inserts in rounds, one per level in turn (rotating which goes
    first), so that the levels share whatever else the machine is doing."""
    levels: list[dict] = []
    try:
        for k in K_LEVELS:
            url, env, cleanup = fresh()
            levels.append({"k": k, "url": url, "env": env, "cleanup": cleanup,
                           "rng": np.random.default_rng(k)})
            upgrade(url)
            engine = make_engine(url)
            try:
                print(f"  {name} K = {k:,}: building ...", flush=True)
                ensure_default_skills(lambda engine=engine: write_session(engine))
                levels[-1]["build_s"] = build(engine, k, levels[-1]["rng"])
                if k in FULL_PATH_LEVELS:
                    _twin(engine)
                    build(engine, k, levels[-1]["rng"], FULL_SKILL, first_id=k)
            finally:
                engine.dispose()
            print(f"  {name} K = {k:,}: built in {levels[-1]['build_s']:.1f} s", flush=True)
        return _measure(name, levels)
    finally:
        for lv in levels:
            lv["cleanup"]()


def _measure(name: str, levels: list[dict]) -> list[dict]:
    servers = [LocalService(lv["env"]) for lv in levels]
    engines = [make_engine(lv["url"]) for lv in levels]
    clients: list[httpx.Client] = []
    try:
        for server in servers:
            server.start()
            clients.append(httpx.Client(base_url=server.url, timeout=300))
        for lv, http in zip(levels, clients, strict=True):
            lv.update(times=[], full_times=[], stats_beside_full=[])
            for _ in range(WARMUP):
                _post(http, lv["rng"])
        before = [used_bytes(engine) for engine in engines]
        print(f"  {name}: {INSERTS} rounds of inserts ...", flush=True)
        for r in range(INSERTS):
            for i in range(len(levels)):
                j = (i + r) % len(levels)
                levels[j]["times"].append(_post(clients[j], levels[j]["rng"]))
        after = [used_bytes(engine) for engine in engines]
        full = [j for j, lv in enumerate(levels) if lv["k"] in FULL_PATH_LEVELS]
        print(f"  {name}: full path beside the statistics ...", flush=True)
        for j in full:
            _post(clients[j], levels[j]["rng"], FULL_SKILL)  # loads the K primitives' stack
        for _ in range(FULL_INSERTS):
            for j in full:
                lv = levels[j]
                lv["stats_beside_full"].append(_post(clients[j], lv["rng"]))
                lv["full_times"].append(_post(clients[j], lv["rng"], FULL_SKILL))
        print(f"  {name}: rebuilds ...", flush=True)
        out = []
        for lv, http, engine, b, a in zip(levels, clients, engines, before, after, strict=True):
            with engine.begin() as connection:
                connection.execute(text("DELETE FROM sufficient_stats"))
            rebuild_ms = _post(http, lv["rng"])
            check = http.get("/model").json()
            expected = lv["k"] + WARMUP + INSERTS + len(lv["stats_beside_full"]) + 1
            assert check["n_primitives"] == expected, (check["n_primitives"], expected)
            if lv["full_times"]:
                loo = http.get("/model", params={"skill": FULL_SKILL}).json()
                assert loo["criterion"] == "loo" and "loo" in loo["table"]
            out.append({"k": lv["k"], "build_s": lv["build_s"], "times": lv["times"],
                        "per_insert": (a - b) / INSERTS, "total": a, "rebuild_ms": rebuild_ms,
                        "full_times": lv["full_times"],
                        "stats_beside_full": lv["stats_beside_full"]})
        return out
    finally:
        for http in clients:
            http.close()
        for server in servers:
            server.close()
        for engine in engines:
            engine.dispose()


def main() -> None:
    results: dict[str, list[dict]] = {}
    load_before = os.getloadavg()[1]
    with tempfile.TemporaryDirectory() as tmp:
        counter = iter(range(len(K_LEVELS)))

        def sqlite_db() -> tuple[str, dict[str, str], Callable[[], None]]:
            path = Path(tmp) / f"growth-{next(counter)}.sqlite3"
            url = f"sqlite:///{path}"

            def cleanup() -> None:
                for suffix in ("", "-wal", "-shm"):
                    Path(f"{path}{suffix}").unlink(missing_ok=True)
            return url, {"GPDMP_DATABASE_URL": url}, cleanup

        results["SQLite"] = backend("SQLite", sqlite_db)

    tags = iter(range(len(K_LEVELS)))

    def postgres_db() -> tuple[str, dict[str, str], Callable[[], None]]:
        schema = postgres_schema(f"_growth_{next(tags)}")
        assert schema is not None
        url, drop = schema
        return url, {"GPDMP_DATABASE_URL": url}, drop

    if postgres_schema_available():
        results["PostgreSQL"] = backend("PostgreSQL", postgres_db)
    load = (load_before, os.getloadavg()[1])
    path = write_results("growth.md", "Growth benchmark", report(results, load))
    print(f"wrote {path}")
    figure(results, str(Path(path).with_name("growth_insert.png")))


def figure(results: dict[str, list[dict]], path: str) -> None:
    """p50 of insert + refit against K (statistics and full path) and bytes per insert."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for (name, rows), color in zip(results.items(), ("tab:blue", "tab:orange"), strict=False):
        ks = [row["k"] for row in rows]
        left.plot(ks, [statistics.median(row["times"]) for row in rows], marker="o",
                  color=color, label=f"{name}: statistics")
        full = [row for row in rows if row["full_times"]]
        left.plot([row["k"] for row in full],
                  [statistics.median(row["full_times"]) for row in full], marker="s",
                  linestyle="--", color=color, label=f"{name}: full path (LOO skill)")
        right.plot(ks, [row["per_insert"] / 1e3 for row in rows], marker="o", color=color,
                   label=name)
    left.axhline(TARGET_P50_MS, color="grey", linewidth=0.8, linestyle=":")
    left.set(xscale="log", yscale="log", xlabel="K primitives in the skill",
             ylabel="insert + refit p50, ms", title="POST /primitives (client-measured)")
    right.set(xscale="log", xlabel="K primitives in the skill", ylabel="kB per insert",
              title="database growth per insert")
    right.set_ylim(bottom=0)
    left.legend(fontsize=8)
    right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def postgres_schema_available() -> bool:
    schema = postgres_schema()
    if schema is None:
        return False
    schema[1]()
    return True


def _ratio(a: list[float], b: list[float]) -> float:
    return statistics.median(a) / statistics.median(b)


def report(results: dict[str, list[dict]], load: tuple[float, float] | None = None) -> str:
    lines = [
        "## Insert + refit and bytes per insert as K grows",
        "",
        f"The default skill (P = 1, D = 2, N = 55, orders 0-4, modified BIC) holding K "
        f"primitives and K model versions, written in bulk; then {WARMUP} warm-up and "
        f"{INSERTS} timed sequential `POST /primitives` to a real server (one uvicorn process), "
        "client-measured: HTTP, validation, the write transaction under the skill's lock, the "
        "refit from the stored sufficient statistics (updated by the new primitive, every "
        "criterion but LOO, the model at the chosen orders), the new version and statistics "
        "rows, commit. Bytes per insert: used bytes after the timed inserts less before, / "
        f"{INSERTS} (SQLite: pages in use; PostgreSQL: tables, indexes and TOAST after VACUUM "
        "FULL, so the statistics row's dead versions, which autovacuum reclaims, are not "
        "counted). Rebuild: one insert after the statistics row was deleted, which rebuilds it "
        "from the K primitives (once, e.g. the first write after migration 0007). Full path: "
        f"the same K primitives in a twin skill that selects by LOO, which refits on the "
        f"stacked primitives with every criterion as every insert did before the statistics; "
        f"{FULL_INSERTS} inserts after one that loads the stack, each beside one insert into "
        "the default skill on the same server (the next column). The levels of a backend run "
        "side by side: one database and one server each, the timed inserts in rounds of one "
        "per level in turn, so that they share whatever else the machine does.",
        "",
        "Figure: `growth_insert.png` (p50 against K, both paths; bytes per insert)."
        + ("" if load is None else f" 5-minute load average {load[0]:.1f} at the start, "
           f"{load[1]:.1f} at the end (the machine is shared)."),
        "",
    ]
    for name, rows in results.items():
        lines += [f"### {name}", "",
                  "| K | p50 ms | p99 ms | max ms | bytes per insert | database MB | "
                  "rebuild ms | build s | p50 <= 50 ms | full path p50 ms | statistics p50 ms "
                  "beside it | full / statistics |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for row in rows:
            times = sorted(row["times"])
            p50 = statistics.median(times)
            p99 = times[min(len(times) - 1, int(round(0.99 * (len(times) - 1))))]
            lines.append(
                f"| {row['k']:,} | {p50:.1f} | {p99:.1f} | {times[-1]:.1f} | "
                f"{row['per_insert']:,.0f} | {row['total'] / 2**20:.0f} | "
                f"{row['rebuild_ms']:,.0f} | {row['build_s']:.0f} | "
                f"{'met' if p50 <= TARGET_P50_MS else 'MISSED'} | " + (
                    f"{statistics.median(row['full_times']):.1f} | "
                    f"{statistics.median(row['stats_beside_full']):.1f} | "
                    f"{_ratio(row['full_times'], row['stats_beside_full']):.1f}x |"
                    if row["full_times"] else "- | - | - |"))
        first, last = rows[0], rows[-1]
        grow = statistics.median(last["times"]) / statistics.median(first["times"])
        lines += ["", f"- p50 at K = {last['k']:,} is {grow:.2f}x that at K = {first['k']:,}; "
                  f"bytes per insert {last['per_insert'] / first['per_insert']:.2f}x.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
