"""Answers of reads kept until the database changes (gpdmp.service.responses): served again only
while nothing has committed, by this process or any other, never to a request without a token
that may read, never an error; a budget in bytes; nothing kept on PostgreSQL."""

from __future__ import annotations

import sqlite3
from contextlib import closing

import numpy as np
import pytest

from gpdmp.service.responses import DataVersion, ResponseStore, cacheable

BOOTSTRAP = "bootstrap-token"


@pytest.fixture
def filled(client, primitive_body):
    rng = np.random.default_rng(3)
    for length in (0.31, 0.35, 0.40):
        assert client.post("/primitives", json=primitive_body(length, rng)).status_code == 201
    return client


def _on_sqlite(client) -> bool:
    return client.app.state.engine.url.get_backend_name() == "sqlite"


def test_a_repeated_read_is_served_again_until_a_write(filled, primitive_body):
    """Both backends answer alike; on SQLite the repeat is the stored answer (a hit), and the
    read after a write, a retraction or an alias move is computed again (read your writes)."""
    store = filled.app.state.responses
    first = filled.get("/predict", params={"length": 0.38})
    hits = store.hits
    again = filled.get("/predict", params={"length": 0.38})
    assert again.status_code == 200 and again.content == first.content
    assert again.headers["content-type"] == "application/json"
    # Headers the outer middlewares add are per answer, not stored.
    assert again.headers["x-request-id"] != first.headers["x-request-id"]
    assert again.headers["x-content-type-options"] == "nosniff"
    assert store.hits == hits + (1 if _on_sqlite(filled) else 0)

    inserted = filled.post("/primitives", json=primitive_body(0.44)).json()
    after_insert = filled.get("/predict", params={"length": 0.38}).json()
    assert after_insert["version"] == first.json()["version"] + 1
    page = filled.get("/primitives", params={"limit": 50}).json()
    assert inserted["primitive"]["id"] in [p["id"] for p in page["items"]]

    filled.delete(f"/primitives/{inserted['primitive']['id']}")
    after_retract = filled.get("/predict", params={"length": 0.38}).json()
    assert after_retract["version"] == after_insert["version"] + 1
    page = filled.get("/primitives", params={"limit": 50}).json()
    assert inserted["primitive"]["id"] not in [p["id"] for p in page["items"]]

    created = filled.put("/skills/ball-in-cup/aliases/prod", json={"version": 2})
    assert created.status_code == 201
    pinned = filled.get("/predict", params={"length": 0.38, "alias": "prod"}).json()
    assert pinned["version"] == 2
    assert filled.put("/skills/ball-in-cup/aliases/prod", json={"version": 3}).status_code == 200
    assert filled.get("/predict", params={"length": 0.38, "alias": "prod"}).json()["version"] == 3
    if not _on_sqlite(filled):
        assert len(store) == 0 and store.hits == 0  # nothing is kept on PostgreSQL


def test_a_commit_by_another_process_is_seen(filled, migrated_url):
    """Another writer of the file (a CLI, another service process) changes the generation."""
    if not _on_sqlite(filled):
        pytest.skip("SQLite's data_version; PostgreSQL keeps nothing (test above)")
    before = filled.get("/skills/ball-in-cup").json()
    assert filled.get("/skills/ball-in-cup").json() == before  # a hit now
    with closing(sqlite3.connect(migrated_url.removeprefix("sqlite:///"))) as other:
        other.execute("UPDATE skills SET description = 'changed elsewhere' "
                      "WHERE name = 'ball-in-cup'")
        other.commit()
    assert filled.get("/skills/ball-in-cup").json()["description"] == "changed elsewhere"


def test_errors_and_other_paths_are_never_kept(filled):
    store = filled.app.state.responses
    assert filled.get("/predict", params={"length": "long"}).status_code == 422
    assert filled.get("/primitives/999999").status_code == 404
    assert filled.get("/jobs").status_code == 200
    assert len(store) == 0
    assert not cacheable("GET", "/skills/ball-in-cup/suggest")
    assert not cacheable("POST", "/primitives") and not cacheable("GET", "/health")


def test_a_cached_answer_needs_a_token_that_may_read(make_client, primitive_body):
    client = make_client(api_token=BOOTSTRAP)
    admin = {"Authorization": f"Bearer {BOOTSTRAP}"}
    assert client.post("/primitives", json=primitive_body(0.35), headers=admin).status_code == 201
    assert client.get("/predict", params={"length": 0.35}, headers=admin).status_code == 200
    assert client.get("/predict", params={"length": 0.35}, headers=admin).status_code == 200
    assert client.get("/predict", params={"length": 0.35}).status_code == 401
    wrong = {"Authorization": "Bearer not-a-token"}
    assert client.get("/predict", params={"length": 0.35}, headers=wrong).status_code == 401


def test_the_budget_bounds_the_entries(make_client, primitive_body):
    client = make_client(response_cache_bytes=20_000)
    store = client.app.state.responses
    assert client.post("/primitives", json=primitive_body(0.35)).status_code == 201
    for length in np.linspace(0.30, 0.45, 40):
        assert client.get("/predict", params={"length": float(length)}).status_code == 200
        assert store.nbytes <= 20_000
    if _on_sqlite(client):
        assert 0 < len(store) < 40  # the least recently used were evicted
    off = make_client(response_cache_bytes=0)
    off.get("/predict", params={"length": 0.35})
    off.get("/predict", params={"length": 0.35})
    assert len(off.app.state.responses) == 0 and off.app.state.responses.hits == 0


def test_an_answer_of_an_older_generation_is_not_kept():
    """A request computed under generation 1 finishes after another saw generation 2: its
    answer must not join generation 2's entries."""
    store = ResponseStore(max_bytes=10_000)
    store.enter(1)
    store.enter(2)
    store.put(1, ("/predict", b"length=0.4"), (200, [], b"old"))
    assert store.get(("/predict", b"length=0.4")) is None
    store.put(2, ("/predict", b"length=0.4"), (200, [], b"new"))
    kept = store.get(("/predict", b"length=0.4"))
    assert kept is not None and kept[2] == b"new"
    store.enter(3)
    assert len(store) == 0 and store.nbytes == 0
    store.put(3, ("/x", b""), (200, [], b"y" * 20_000))  # larger than the budget alone
    assert len(store) == 0


def test_data_version_changes_with_every_commit_of_another_connection(tmp_path):
    path = str(tmp_path / "g.sqlite3")
    with closing(sqlite3.connect(path, isolation_level=None)) as writer:
        writer.execute("PRAGMA journal_mode=WAL")
        writer.execute("CREATE TABLE t (x)")
        generation = DataVersion(path)
        first = generation()
        assert first is not None and generation() == first  # reads change nothing
        writer.execute("SELECT * FROM t").fetchall()
        assert generation() == first
        writer.execute("INSERT INTO t VALUES (1)")
        second = generation()
        assert second is not None and second != first
        writer.execute("BEGIN")
        writer.execute("INSERT INTO t VALUES (2)")
        assert generation() == second  # not committed yet
        writer.execute("ROLLBACK")
        assert generation() == second
        generation.close()  # a reopened connection: a new epoch, never an old value again
        reopened = generation()
        assert reopened is not None and reopened[0] == second[0] + 1
        generation.close()


def test_a_prediction_at_a_new_task_reads_nothing_while_nothing_changed(filled, primitive_body):
    """Distinct tasks are never answered from the store; under one generation they still need
    no database read (the skill's current version is reused, the model's predictor is cached),
    and after a write they use the new version."""
    from sqlalchemy import event

    statements: list[str] = []

    def count(conn, cursor, statement, *args) -> None:
        statements.append(statement)

    engine = filled.app.state.engine
    filled.get("/predict", params={"length": 0.3001})  # reads the skill, fits the predictor
    event.listen(engine, "before_cursor_execute", count)
    try:
        versions = {filled.get("/predict", params={"length": 0.3 + i / 1000}).json()["version"]
                    for i in range(2, 12)}
        assert versions == {3}
        if _on_sqlite(filled):
            assert statements == []
        else:  # no generation on PostgreSQL: each request reads the current version
            assert len(statements) >= 10
        assert filled.post("/primitives", json=primitive_body(0.44)).status_code == 201
        after = filled.get("/predict", params={"length": 0.3123}).json()
        assert after["version"] == 4 and after["task"] == {"length": 0.3123}
    finally:
        event.remove(engine, "before_cursor_execute", count)
