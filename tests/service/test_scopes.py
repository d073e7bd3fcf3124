"""Scoped API tokens (gpdmp.service.auth, gpdmp.service.tokens): every operation of the OpenAPI
document walked with every scope and none; the token store on both backends; the CLI; the
security headers."""

from __future__ import annotations

import pytest
import sqlalchemy as sa

from gpdmp.service import tokens
from gpdmp.service.app import create_app
from gpdmp.service.auth import GRANTS, PUBLIC, SCOPE_KEY, SCOPES, TOKEN_FORMAT, Identity
from gpdmp.service.cli import main as cli_main
from gpdmp.service.config import Settings
from gpdmp.service.db import make_engine, read_session, write_session
from gpdmp.service.headers import API_POLICY, PAGE_POLICY
from gpdmp.service.migrate import current_revision, downgrade, upgrade

BOOTSTRAP = "bootstrap-s3cret"
# Values for the path parameters of every operation (unknown ids answer 404, which is fine:
# what is checked is only whether the middleware let the request through).
PATH_VALUES = {"primitive_id": "1", "job_id": "1", "evaluation_id": "1", "name": "ball-in-cup",
               "alias": "production", "campaign_id": "1"}


def _operations(document: dict) -> list[tuple[str, str, dict]]:
    return [(method.upper(), path, operation)
            for path, methods in document["paths"].items()
            for method, operation in methods.items()]


def _url(path: str) -> str:
    for name, value in PATH_VALUES.items():
        path = path.replace(f"{{{name}}}", value)
    assert "{" not in path, f"{path}: add its path parameter to PATH_VALUES"
    return path


def _undeclared(document: dict) -> list[str]:
    return [f"{method} {path}" for method, path, operation in _operations(document)
            if operation.get(SCOPE_KEY) not in (*SCOPES, PUBLIC)]


def _message(missing: list[str]) -> str:
    return (f"operations without a declared scope: {missing}. Add one to each route's "
            "decorator: openapi_extra=needs(READ) (or WORKER, WRITE, ADMIN; PUBLIC for no "
            "token), imported from gpdmp.service.auth; merge with other extras as "
            "openapi_extra={**needs(READ), ...}")


def test_every_operation_declares_a_scope(tmp_path):
    """With and without a token: an operation without a scope would be admin-only (the
    middleware fails closed) and is refused here, so a new route is never left open."""
    url = f"sqlite:///{tmp_path / 'unused.sqlite3'}"
    for settings in (Settings(database_url=url), Settings(database_url=url, api_token="t")):
        document = create_app(settings).openapi()
        missing = _undeclared(document)
        assert not missing, _message(missing)
    secured = create_app(Settings(database_url=url, api_token="t")).openapi()
    assert secured["components"]["securitySchemes"]["bearer"]["scheme"] == "bearer"
    for method, path, operation in _operations(secured):
        public = operation[SCOPE_KEY] == PUBLIC
        assert operation["security"] == ([] if public else [{"bearer": []}]), (method, path)
        if not public:
            assert {"401", "403"} <= set(operation["responses"]), (method, path)


def test_the_walk_test_names_what_to_add(tmp_path):
    """The failure message of the walk says exactly which decorator argument is missing."""
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'unused.sqlite3'}"))

    @app.get("/undeclared", operation_id="undeclared")
    def undeclared() -> dict:
        return {}

    missing = _undeclared(app.openapi())
    assert missing == ["GET /undeclared"]
    assert "openapi_extra=needs(READ)" in _message(missing)


@pytest.fixture
def scoped(make_client):
    """(client with GPDMP_API_TOKEN, {scope: token}) with one database token per scope; lookups
    not cached, so a revocation holds at once."""
    client = make_client(api_token=BOOTSTRAP, token_cache_seconds=0)
    with write_session(client.app.state.engine) as session:
        made = {scope: tokens.create(session, f"t-{scope}", scope) for scope in SCOPES}
    return client, made


def test_every_operation_with_every_scope_and_none(scoped):
    client, made = scoped
    document = client.get("/openapi.json").json()
    missing = _undeclared(document)
    assert not missing, _message(missing)
    checked = 0
    # admin last: its requests run (e.g. DELETE /skills/ball-in-cup), the others are refused.
    for method, path, operation in _operations(document):
        needed = operation[SCOPE_KEY]
        for scope in (None, *SCOPES):
            headers = {} if scope is None else {"Authorization": f"Bearer {made[scope]}"}
            response = client.request(method, _url(path), headers=headers,
                                      params={"length": 0.4})
            where = (method, path, scope, response.status_code, response.text[:200])
            if needed == PUBLIC:
                assert response.status_code not in (401, 403), where
            elif scope is None:
                assert response.status_code == 401, where
                assert response.headers["www-authenticate"] == "Bearer", where
            elif needed in GRANTS[scope]:
                assert response.status_code not in (401, 403), where
            else:
                assert response.status_code == 403, where
                detail = response.json()["detail"]
                assert f"needs scope '{needed}'" in detail and f"t-{scope}" in detail, where
            checked += 1
    assert checked == 5 * len(_operations(document)) >= 5 * 24


def test_unknown_revoked_and_bootstrap_tokens(scoped, primitive_body):
    client, made = scoped
    worker = {"Authorization": f"Bearer {made['worker']}"}
    assert client.get("/auth/me", headers=worker).json() == {
        "name": "t-worker", "scope": "worker", "grants": ["read", "worker"]}
    me = client.get("/auth/me", headers={"Authorization": f"Bearer {BOOTSTRAP}"}).json()
    assert me == {"name": "GPDMP_API_TOKEN", "scope": "admin", "grants": list(SCOPES)}
    # A worker's token cannot insert directly; checked before the body is read.
    refused = client.post("/primitives", json=primitive_body(0.37), headers=worker)
    assert refused.status_code == 403 and "needs scope 'write'" in refused.json()["detail"]
    for content in (b"{not json", b"[" + b"1.0," * 400_000 + b"1.0]"):
        response = client.post("/primitives", content=content, headers={
            **worker, "content-type": "application/json"})
        assert response.status_code == 403, response.text
    for wrong in ("Bearer nope", f"Bearer {made['worker']}x", f"Basic {made['worker']}",
                  "Bearer ", made["worker"]):
        assert client.get("/skills", headers={"Authorization": wrong}).status_code == 401, wrong
    with write_session(client.app.state.engine) as session:
        tokens.revoke(session, "t-worker")
    response = client.get("/skills", headers=worker)
    assert response.status_code == 401 and "revoked" in response.json()["detail"]
    assert client.get("/nowhere", headers=worker).status_code == 401
    reader = {"Authorization": f"Bearer {made['read']}"}
    assert client.get("/nowhere", headers=reader).status_code == 404  # no operation: any token


def test_lookups_are_cached_for_token_cache_seconds(make_client):
    client = make_client(api_token=BOOTSTRAP, token_cache_seconds=3600)
    with write_session(client.app.state.engine) as session:
        token = tokens.create(session, "cached", "read")
    headers = {"Authorization": f"Bearer {token}"}
    assert client.get("/skills", headers=headers).status_code == 200
    with write_session(client.app.state.engine) as session:
        tokens.revoke(session, "cached")
    # Within the cache time this server still knows it as valid (the documented delay).
    assert client.get("/skills", headers=headers).status_code == 200


def test_open_service_and_tokens_without_bootstrap(migrated_url, test_client_class):
    with test_client_class(create_app(Settings(database_url=migrated_url))) as client:
        assert client.get("/auth/me").json() == {"name": None, "scope": "admin",
                                                 "grants": list(SCOPES)}
        assert "securitySchemes" not in client.get("/openapi.json").json().get("components", {})
        with write_session(client.app.state.engine) as session:
            tokens.create(session, "robot-1", "worker")
    # Tokens exist but nothing would check them: refuse to start open.
    with pytest.raises(tokens.OpenWithTokens, match="GPDMP_API_TOKEN is not set"):
        with test_client_class(create_app(Settings(database_url=migrated_url))):
            pass


def test_token_store(migrated_url):
    engine = make_engine(migrated_url)
    try:
        with write_session(engine) as session:
            token = tokens.create(session, "robot-3", "worker")
            assert TOKEN_FORMAT.fullmatch(token.encode())  # the middleware's cheap check
            with pytest.raises(tokens.TokenError, match="exists"):
                tokens.create(session, "robot-3", "read")
            with pytest.raises(tokens.TokenError, match="bad scope"):
                tokens.create(session, "robot-4", "root")
            with pytest.raises(tokens.TokenError, match="bad token name"):
                tokens.create(session, "Robot 4", "read")
            with pytest.raises(tokens.TokenError, match="no token named"):
                tokens.revoke(session, "robot-9")
        with engine.connect() as connection:  # only the hash is stored
            stored = connection.execute(sa.text("SELECT name, scope, token_hash FROM api_tokens")
                                        ).one()
        assert stored == ("robot-3", "worker", tokens.digest(token)) and token not in stored
        assert tokens.lookup(engine, tokens.digest(token)) == Identity("robot-3", "worker")
        with write_session(engine) as session:
            first = tokens.revoke(session, "robot-3").revoked_at
            assert tokens.revoke(session, "robot-3").revoked_at == first  # again: unchanged
            with pytest.raises(tokens.TokenError, match="revoked"):
                tokens.create(session, "robot-3", "worker")  # names are never reused
        assert tokens.lookup(engine, tokens.digest(token)) is None
        with read_session(engine) as session:
            assert [t.name for t in tokens.list_tokens(session)] == ["robot-3"]
            assert tokens.active_count(session) == 0
        # The database itself refuses a scope outside the four.
        with pytest.raises(sa.exc.IntegrityError), engine.begin() as connection:
            connection.execute(sa.text(
                "INSERT INTO api_tokens (name, scope, token_hash, created_at) "
                "VALUES ('x', 'root', 'h', CURRENT_TIMESTAMP)"))
    finally:
        engine.dispose()


def test_token_migration_up_and_down(database_url):
    engine = make_engine(database_url)
    try:
        upgrade(database_url, "0009")
        assert current_revision(engine) == "0009"
        assert "api_tokens" in sa.inspect(engine).get_table_names()
        downgrade(database_url, "-1")  # 0009's own downgrade, whatever precedes it
        assert current_revision(engine) == "0008"
        assert "api_tokens" not in sa.inspect(engine).get_table_names()
        upgrade(database_url)
        assert "api_tokens" in sa.inspect(engine).get_table_names()
    finally:
        engine.dispose()


def test_token_cli(migrated_url, monkeypatch, capsys):
    monkeypatch.setenv("GPDMP_DATABASE_URL", migrated_url)
    monkeypatch.delenv("GPDMP_API_TOKEN", raising=False)
    assert cli_main(["token", "create", "--scope", "worker", "--name", "robot-3"]) == 0
    out, err = capsys.readouterr()
    token = out.strip()
    assert token.startswith("gpdmp_") and "\n" not in token  # the token alone on stdout
    assert "shown only now" in err and "GPDMP_API_TOKEN is not set" in err
    assert cli_main(["token", "create", "--scope", "read", "--name", "robot-3"]) == 1
    assert "exists" in capsys.readouterr().err
    assert cli_main(["token", "revoke", "robot-9"]) == 1
    assert "no token named 'robot-9'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as bad_scope:
        cli_main(["token", "create", "--scope", "root", "--name", "x"])
    assert bad_scope.value.code == 2 and "invalid choice: 'root'" in capsys.readouterr().err
    assert cli_main(["token", "list"]) == 0
    listing = capsys.readouterr().out
    assert "robot-3" in listing and "worker" in listing and token not in listing
    assert cli_main(["token", "revoke", "robot-3"]) == 0
    assert "revoked" in capsys.readouterr().out
    assert cli_main(["token", "list"]) == 0
    (row,) = [line for line in capsys.readouterr().out.splitlines() if "robot-3" in line]
    assert row.split()[-1] != "-"  # the revocation time


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)  # serve migrates SQLite
def test_serve_refuses_tokens_without_bootstrap_in_one_line(migrated_url, monkeypatch, capsys):
    monkeypatch.setenv("GPDMP_DATABASE_URL", migrated_url)
    monkeypatch.delenv("GPDMP_API_TOKEN", raising=False)
    assert cli_main(["token", "create", "--scope", "read", "--name", "viewer"]) == 0
    capsys.readouterr()
    assert cli_main(["serve", "--port", "0"]) == 2  # before uvicorn starts
    err = capsys.readouterr().err
    assert "1 active API token(s) but GPDMP_API_TOKEN is not set" in err
    assert "Traceback" not in err


def test_token_cli_on_an_unmigrated_database(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GPDMP_DATABASE_URL", f"sqlite:///{tmp_path / 'empty.sqlite3'}")
    assert cli_main(["token", "list"]) == 1
    assert "gpdmp-service migrate" in capsys.readouterr().err


def test_security_headers(make_client):
    client = make_client(api_token=BOOTSTRAP)
    for path in ("/ui/", "/docs"):
        response = client.get(path)
        assert response.status_code == 200, path
        assert response.headers["content-security-policy"] == PAGE_POLICY
    # No inline script on the docs page: the policy allows scripts of this service only.
    docs = client.get("/docs").text
    assert "<script>" not in docs and 'src="/ui/docs.js"' in docs
    for path in ("/health", "/skills", "/openapi.json"):  # the 401 of /skills included
        assert client.get(path).headers["content-security-policy"] == API_POLICY, path
    for path in ("/ui/", "/docs", "/health", "/skills"):
        headers = client.get(path).headers
        assert headers["x-content-type-options"] == "nosniff", path
        assert headers["x-frame-options"] == "DENY", path
    assert "frame-ancestors 'none'" in PAGE_POLICY and "'unsafe-inline'" not in PAGE_POLICY


def test_token_cli_registers_a_token_from_the_environment(migrated_url, monkeypatch, capsys):
    # A deployment's start-up step (docker-compose.yml's worker-token) stores the workers'
    # token from .env: once, then a no-op on every restart; anything else is refused.
    monkeypatch.setenv("GPDMP_DATABASE_URL", migrated_url)
    secret = tokens.new_token()
    monkeypatch.setenv("WORKER_TOKEN", secret)
    argv = ["token", "create", "--scope", "worker", "--name", "workers", "--from-env",
            "WORKER_TOKEN"]
    assert cli_main(argv) == 0
    out = capsys.readouterr().out
    assert "stored" in out and secret not in out
    assert cli_main(argv) == 0
    assert "stored already, nothing to do" in capsys.readouterr().out
    engine = make_engine(migrated_url)
    try:
        assert tokens.lookup(engine, tokens.digest(secret)) == Identity("workers", "worker")
    finally:
        engine.dispose()
    for value, why in [(tokens.new_token(), "exists"), ("short", "must look like"),
                       ("", "not set")]:
        monkeypatch.setenv("WORKER_TOKEN", value)
        assert cli_main(argv) == 1, value
        assert why in capsys.readouterr().err
    monkeypatch.setenv("WORKER_TOKEN", secret)  # the same token under another scope
    assert cli_main([*argv[:3], "read", *argv[4:]]) == 1
    assert "exists" in capsys.readouterr().err
