"""Storage and refits that do not grow with K: versions as changes, refits from the stored
sufficient statistics exact against the full refit, a bounded SQLite WAL."""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import sqlalchemy as sa

from gpdmp.service.db import make_engine


def test_refits_from_statistics_match_the_full_refit(client, migrated_url, primitive_body,
                                                     check_refits):
    """Inserts, retractions (one inside the bounds, one on a bound, so the bounds are read
    again), a repeated task (rank-deficient orders), and statistics lost in between (rebuilt
    from the primitives at the next write): every version is the full refit's."""
    rng = np.random.default_rng(19)
    ids = []
    for length in (*rng.uniform(0.30, 0.45, 9), 0.37, 0.37):
        answer = client.post("/primitives", json=primitive_body(float(length), rng))
        assert answer.status_code == 201, answer.text
        ids.append(answer.json()["primitive"]["id"])
    lengths = {i: client.get(f"/primitives/{i}").json()["task"]["length"] for i in ids}
    inner = sorted(ids, key=lambda i: lengths[i])[4]
    edge = max(ids, key=lambda i: lengths[i])
    for pid in (inner, edge):
        assert client.delete(f"/primitives/{pid}").status_code == 200
    bounds = client.get("/model").json()["task_bounds"]["length"]
    assert bounds[1] == max(v for i, v in lengths.items() if i not in (inner, edge))
    engine = make_engine(migrated_url)
    try:
        with engine.begin() as connection:
            assert connection.execute(sa.text("DELETE FROM sufficient_stats")).rowcount == 1
    finally:
        engine.dispose()
    for length in (0.31, 0.44):
        assert client.post("/primitives", json=primitive_body(length, rng)).status_code == 201
    check_refits(migrated_url)


WAL_LIMIT = 4 * 2**20


def _hold_snapshots(path: Path, stop: threading.Event, hold_s: float, offset_s: float) -> None:
    """A reader that always holds a snapshot (BEGIN; SELECT; wait; COMMIT, again), as a read
    session does until its response is sent; two of them, offset, always overlap."""
    time.sleep(offset_s)
    connection = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    try:
        while not stop.is_set():
            connection.execute("BEGIN")
            connection.execute("SELECT count(*) FROM model_versions").fetchone()
            time.sleep(hold_s)
            connection.execute("COMMIT")
    finally:
        connection.close()


def test_wal_stays_below_its_limit_under_a_long_write_load(tmp_path, start_server,
                                                            primitive_body):
    """A real server on an SQLite file, inserts for 12 s while readers always overlap (so
    SQLite's own PASSIVE checkpoints never let the log restart): sampled every 20 ms, the -wal
    file never reaches GPDMP_SQLITE_WAL_LIMIT_BYTES, and the log did fill and empty again.
    Measured: 158 inserts appended 16.9 MB, the log peaked at 2.0 MB; with the service's
    checkpoints off (GPDMP_SQLITE_CHECKPOINT_SECONDS=3600) 274 inserts grew it to 29.5 MB."""
    database = tmp_path / "wal.sqlite3"
    server = start_server({"GPDMP_DATABASE_URL": f"sqlite:///{database}",
                           "GPDMP_SQLITE_WAL_LIMIT_BYTES": str(WAL_LIMIT),
                           "GPDMP_SQLITE_CHECKPOINT_SECONDS": "0.2"})
    wal = Path(f"{database}-wal")
    stop = threading.Event()
    readers = [threading.Thread(target=_hold_snapshots, args=(database, stop, 0.3, offset))
               for offset in (0.0, 0.15)]
    sizes: list[int] = []

    def sample() -> None:
        while not stop.is_set():
            sizes.append(wal.stat().st_size if wal.exists() else 0)
            time.sleep(0.02)

    sampler = threading.Thread(target=sample)
    for thread in (*readers, sampler):
        thread.start()
    rng = np.random.default_rng(3)
    inserted = 0
    try:
        with httpx.Client(base_url=server.url, timeout=30) as http:
            until = time.monotonic() + 12.0
            while time.monotonic() < until:
                body = primitive_body(float(rng.uniform(0.3, 0.45)), rng)
                assert http.post("/primitives", json=body).status_code == 201
                inserted += 1
    finally:
        stop.set()
        for thread in (*readers, sampler):
            thread.join(timeout=10)
    # Bytes appended to the log, as the samples saw it grow: several times the limit.
    grown = sum(max(0, b - a) for a, b in zip(sizes, sizes[1:], strict=False))
    assert grown > 3 * WAL_LIMIT, f"only {inserted} inserts, {grown} bytes: not a long load"
    assert max(sizes) < WAL_LIMIT, (max(sizes), inserted)
    assert max(sizes) > WAL_LIMIT // 4 > min(sizes[len(sizes) // 2:])  # filled, emptied


def test_a_baseline_is_cached_for_the_newest_version_only(client, primitive_body):
    """Each write makes a version; a baseline's predictor holds its version's training data,
    so an older version's goes when the skill's newer one is cached (the model's stay)."""
    rng = np.random.default_rng(5)
    for length in (0.32, 0.36, 0.40):
        client.post("/primitives", json=primitive_body(length, rng))
    for _ in range(2):
        for method in ("model", "lwr", "nearest"):
            answer = client.get("/predict", params={"length": 0.38, "method": method})
            assert answer.status_code == 200, answer.text
        client.post("/primitives", json=primitive_body(float(rng.uniform(0.3, 0.45)), rng))
    old = client.get("/predict", params={"length": 0.38, "method": "lwr", "version": 3})
    assert old.status_code == 200 and old.json()["version"] == 3  # refitted when asked for
    # One skill: (version, method) of every cached predictor. Version 3's lwr and nearest went
    # when version 4's were cached; asking for version 3's lwr again does not evict version 4's.
    cached = {(v, m) for _, v, m in client.app.state.caches.predictors._entries}
    assert cached == {(3, "model"), (4, "model"), (4, "lwr"), (4, "nearest"), (3, "lwr")}
