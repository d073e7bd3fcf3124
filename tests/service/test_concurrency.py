"""Concurrent inserts through several server processes: no lost primitive or version, no 5xx."""

from __future__ import annotations

import threading
from collections.abc import Callable

import httpx
import numpy as np

from gpdmp.service.migrate import upgrade

N_SERVERS = 3
N_CLIENTS = 6
PER_CLIENT = 6


def _servers(database_url: str, start_server, n: int) -> list:
    if not database_url.startswith("sqlite"):
        upgrade(database_url)  # PostgreSQL: migrating is a separate step before serving
    return [start_server({"GPDMP_DATABASE_URL": database_url}) for _ in range(n)]


def _at_once(n_clients: int, requests: Callable[[httpx.Client, int], list[httpx.Response]]
             ) -> list[tuple[int, dict]]:
    """Run ``requests(http, index)`` in n_clients threads released together; every answer."""
    barrier = threading.Barrier(n_clients)
    results: list[tuple[int, dict]] = []
    lock = threading.Lock()

    def client(index: int) -> None:
        with httpx.Client(timeout=60) as http:
            barrier.wait()
            for response in requests(http, index):
                with lock:
                    results.append((response.status_code, response.json()))

    threads = [threading.Thread(target=client, args=(i,)) for i in range(n_clients)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    return results


def test_concurrent_inserts_from_several_processes(database_url, start_server, primitive_body,
                                                  check_refits):
    servers = _servers(database_url, start_server, N_SERVERS)

    def inserts(http: httpx.Client, index: int):
        rng = np.random.default_rng(100 + index)
        for i in range(PER_CLIENT):
            url = servers[(index + i) % N_SERVERS].url
            body = primitive_body(float(rng.uniform(0.30, 0.45)), rng,
                                  client_ref=f"client-{index}-{i}")
            yield http.post(url + "/primitives", json=body)

    results = _at_once(N_CLIENTS, inserts)

    total = N_CLIENTS * PER_CLIENT
    assert [status for status, _ in results] == [201] * total, [r for r in results if r[0] != 201]
    ids = sorted(answer["primitive"]["id"] for _, answer in results)
    versions = sorted(answer["model_version"]["version"] for _, answer in results)
    assert versions == list(range(1, total + 1))  # every insert got its own version

    with httpx.Client(base_url=servers[0].url, timeout=60) as http:
        stored = http.get("/primitives", params={"limit": 500}).json()["items"]
        assert sorted(p["id"] for p in stored) == ids
        history = http.get("/model/history", params={"limit": 1000}).json()["items"]
        assert [v["version"] for v in history] == list(range(1, total + 1))
        previous: set[int] = set()
        for version in range(1, total + 1):
            fitted = set(http.get("/model", params={"version": version}).json()["primitive_ids"])
            assert fitted > previous and len(fitted) == len(previous) + 1, version
            previous = fitted
        assert previous == set(ids)
        # Every server process serves the newest version, whichever process wrote it.
        for server in servers:
            answer = http.get(server.url + "/predict", params={"length": 0.4}).json()
            assert answer["version"] == total
    # No lost update of the statistics: each version refitted from them is the full refit on
    # exactly its primitives, and the stored statistics hold all of them.
    check_refits(database_url)


def test_concurrent_retractions_of_one_primitive_make_one_version(database_url, start_server,
                                                                 primitive_body, check_refits):
    servers = _servers(database_url, start_server, 2)
    with httpx.Client(timeout=60) as http:
        ids = [http.post(servers[0].url + "/primitives", json=primitive_body(x)).json()
               ["primitive"]["id"] for x in (0.33, 0.37, 0.40)]
    results = _at_once(6, lambda http, index: [
        http.delete(f"{servers[index % 2].url}/primitives/{ids[1]}")])
    assert [status for status, _ in results] == [200] * 6
    assert {answer["model_version"]["version"] for _, answer in results} == {4}
    with httpx.Client(base_url=servers[1].url, timeout=60) as http:
        history = http.get("/model/history").json()["items"]
        assert [(v["version"], v["cause"]) for v in history] == [
            (1, "insert"), (2, "insert"), (3, "insert"), (4, "retract")]
        assert http.get("/model").json()["primitive_ids"] == [ids[0], ids[2]]
    check_refits(database_url)  # retracted from the statistics once


def test_concurrent_repeats_of_one_idempotency_key_store_one_primitive(database_url, start_server,
                                                                      primitive_body):
    servers = _servers(database_url, start_server, 2)
    body = primitive_body(0.37, client_ref="job-17")
    results = _at_once(6, lambda http, index: [http.post(
        f"{servers[index % 2].url}/primitives", json=body, headers={"Idempotency-Key": "job-17"})])
    assert [status for status, _ in results] == [201] * 6, results
    assert all(answer == results[0][1] for _, answer in results)  # one answer, replayed
    with httpx.Client(base_url=servers[1].url, timeout=60) as http:
        stored = http.get("/primitives", params={"include_retracted": True}).json()["items"]
        assert [p["id"] for p in stored] == [results[0][1]["primitive"]["id"]]
        assert [v["version"] for v in http.get("/model/history").json()["items"]] == [1]


def test_concurrent_creations_of_one_skill_make_one(database_url, start_server):
    servers = _servers(database_url, start_server, 2)
    skill = {"name": "reach", "parameters": [{"name": "distance", "limits": [0.0, 1.0]}],
             "dmp": {"dims": ["x"], "n_kernels": 5, "duration": 1.0, "start": [0.0],
                     "goal": [1.0]}}
    results = _at_once(6, lambda http, index: [
        http.post(f"{servers[index % 2].url}/skills", json=skill)])
    assert sorted(status for status, _ in results) == [201] + [409] * 5, results
    with httpx.Client(base_url=servers[0].url, timeout=60) as http:
        assert [s["name"] for s in http.get("/skills").json()] == ["ball-in-cup", "reach", "throw"]
