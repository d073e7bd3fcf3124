"""Storage and refits that do not grow with K: versions as changes, refits from the stored
sufficient statistics exact against the full refit, a bounded SQLite WAL."""

from __future__ import annotations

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
