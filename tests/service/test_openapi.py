"""The OpenAPI document as a contract for generated clients: stable operation ids, and every
answer an operation can give declared with the body the service really sends.

Generated clients name their functions after the operation ids (openapi-python-client:
``api/<tag>/<operation_id>.py``), so renaming one breaks every user's client: OPERATION_IDS is
the checked-in list, and a change shows up in this file's diff. A client also parses only the
answers the document declares (an undeclared one, or one declared without a body, comes back as
None), so the declared error bodies are checked here against real answers; test_fuzz.py does
the same for whatever schemathesis generates, test_generated_client.py with a generated client.
"""

from __future__ import annotations

import re
from typing import Any

from gpdmp.service import schemas
from gpdmp.service.app import create_app
from gpdmp.service.config import Settings

OPERATION_IDS = {
    "GET /health": "health",
    "POST /primitives": "add_primitive",
    "GET /primitives": "list_primitives",
    "GET /primitives/{primitive_id}": "get_primitive",
    "DELETE /primitives/{primitive_id}": "retract_primitive",
    "GET /predict": "predict",
    "GET /model": "get_model",
    "GET /model/history": "get_model_history",
    "POST /model/validity": "add_validity",
    "GET /model/validity": "list_validity",
    "GET /model/validity/{evaluation_id}": "get_validity",
    "GET /skills": "list_skills",
    "POST /skills": "add_skill",
    "GET /skills/{name}": "get_skill",
    "DELETE /skills/{name}": "delete_skill",
    "GET /skills/{name}/aliases": "list_aliases",
    "GET /skills/{name}/aliases/{alias}": "get_alias",
    "PUT /skills/{name}/aliases/{alias}": "set_alias",
    "DELETE /skills/{name}/aliases/{alias}": "delete_alias",
    "POST /jobs": "submit_job",
    "GET /jobs": "list_jobs",
    "GET /jobs/{job_id}": "get_job",
    "POST /jobs/{job_id}/cancel": "cancel_job",
    "POST /jobs/claim": "claim_job",
    "POST /jobs/{job_id}/heartbeat": "heartbeat_job",
    "POST /jobs/{job_id}/complete": "complete_job",
    "POST /jobs/{job_id}/fail": "fail_job",
    "GET /auth/me": "get_me",
    "POST /campaigns": "start_campaign",
    "GET /campaigns": "list_campaigns",
    "GET /campaigns/{campaign_id}": "get_campaign",
    "POST /campaigns/{campaign_id}/cancel": "cancel_campaign",
    "GET /skills/{name}/suggest": "suggest_task",
}
SNAKE_CASE = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)*$")
# Operations without a parameter or body: nothing to refuse with 422 (or 400).
NO_INPUT = {"health", "list_skills", "get_me"}
WITH_BODY = {"add_primitive", "add_validity", "add_skill", "submit_job", "claim_job",
             "heartbeat_job", "complete_job", "fail_job", "set_alias", "start_campaign"}
FIELD_ERRORS = {"$ref": "#/components/schemas/FieldErrors"}
ERROR_MESSAGE = {"$ref": "#/components/schemas/ErrorMessage"}


def _document(tmp_path, **settings) -> dict:
    # The document needs no database: the app is built, its lifespan never run.
    url = f"sqlite:///{tmp_path / 'unused.sqlite3'}"
    return create_app(Settings(database_url=url, **settings)).openapi()


def _operations(document: dict) -> dict[str, dict]:
    return {f"{method.upper()} {path}": operation
            for path, methods in document["paths"].items()
            for method, operation in methods.items()}


def _body_schema(response: dict) -> dict | None:
    return response.get("content", {}).get("application/json", {}).get("schema")


def test_operation_ids_are_the_checked_in_ones(tmp_path):
    operations = _operations(_document(tmp_path))
    ids = {key: operation["operationId"] for key, operation in operations.items()}
    assert ids == OPERATION_IDS  # a new, renamed or removed operation: update the list
    assert len(set(ids.values())) == len(ids)
    assert all(SNAKE_CASE.match(i) for i in ids.values()), ids
    # the dashboard, its redirects and the docs page are no operations
    assert not any(p == "/" or p.startswith(("/ui", "/docs")) for p in _document(tmp_path)["paths"])


def test_every_answer_is_declared_with_its_real_body(tmp_path):
    document = _document(tmp_path)
    # FastAPI's default 422 body is not what the service sends (http_errors.validation_details).
    assert "HTTPValidationError" not in document["components"]["schemas"]
    for key, operation in _operations(document).items():
        op_id, responses = operation["operationId"], operation["responses"]
        codes = set(responses)
        assert "413" in codes and "401" not in codes, key  # no token here
        assert ("422" in codes) == (op_id not in NO_INPUT), key
        assert ("400" in codes) == (op_id in WITH_BODY), key
        for code, response in responses.items():
            if code in ("400", "413", "422"):
                assert _body_schema(response) == FIELD_ERRORS, (key, code)
            elif code in ("404", "409") or (code == "503" and op_id != "health"):
                assert _body_schema(response) == ERROR_MESSAGE, (key, code)
            if code == "503":
                assert response["headers"]["Retry-After"]["required"], key
        success = sorted(c for c in codes if c.startswith("2"))
        expected = {"add_primitive": ["201"], "add_skill": ["201"], "add_validity": ["201"],
                    "submit_job": ["202"], "delete_skill": ["204"], "claim_job": ["200", "204"],
                    "set_alias": ["200", "201"], "delete_alias": ["204"], "start_campaign": ["202"]}
        assert success == expected.get(op_id, ["200"]), key
        if op_id != "delete_skill" and "204" not in codes:
            assert _body_schema(responses[success[0]]), key


def test_401_is_declared_where_a_token_guards(tmp_path):
    operations = _operations(_document(tmp_path, api_token="s3cret-token"))
    for key, operation in operations.items():
        guarded = operation["operationId"] != "health"  # /health stays open
        assert ("401" in operation["responses"]) == guarded, key
        if guarded:
            unauthorised = operation["responses"]["401"]
            assert _body_schema(unauthorised) == ERROR_MESSAGE, key
            assert unauthorised["headers"]["WWW-Authenticate"]["required"], key


def _check_against_document(document: dict, method: str, path: str, response) -> None:
    """``response``'s status is declared for the operation, and its body has the declared form."""
    declared = _operations(document)[f"{method} {path}"]["responses"]
    assert str(response.status_code) in declared, (path, response.status_code, response.text)
    schema = _body_schema(declared[str(response.status_code)])
    assert schema is not None, (path, response.status_code)  # every answer declares its body
    # the model the declared schema was made from (#/components/schemas/<name>)
    model = getattr(schemas, schema["$ref"].rsplit("/", 1)[1])
    model.model_validate(response.json())

def test_real_error_answers_match_the_declared_bodies(make_client, primitive_body):
    client = make_client(max_body_bytes=20_000, api_token="s3cret-token")
    document = client.app.openapi()
    auth = {"Authorization": "Bearer s3cret-token"}
    cases: list[tuple[str, str, str, dict[str, Any]]] = [
        # (method, path as in the document, request path, keyword arguments)
        ("GET", "/predict", "/predict?length=0.4", {}),                        # 401
        ("GET", "/predict", "/predict?length=0.4", {"headers": auth}),         # 409, none stored
        ("GET", "/predict", "/predict?length=abc", {"headers": auth}),         # 422
        ("GET", "/predict", "/predict?length=0.4&skill=nope", {"headers": auth}),  # 404
        ("POST", "/primitives", "/primitives", {"headers": auth, "json": {"task": {}}}),  # 422
        ("POST", "/primitives", "/primitives", {"headers": {**auth, "content-type":
                                                            "application/json"},
                                                "content": b'{"task": "\xff"}'}),  # 400
        ("POST", "/primitives", "/primitives", {"headers": auth, "json":
                                                {"weights": {"y": [1.0] * 5000}}}),  # 413
        ("GET", "/primitives/{primitive_id}", "/primitives/7", {"headers": auth}),  # 404
        ("POST", "/skills", "/skills", {"headers": auth, "json": {
            "name": "ball-in-cup", "task": [{"name": "length"}],
            "dmp": {"dims": ["x"], "duration": 1.0, "start": [0.0], "goal": [1.0]}}}),  # 409
    ]
    seen = set()
    for method, path, url, kwargs in cases:
        response = client.request(method, url, **kwargs)
        _check_against_document(document, method, path, response)
        seen.add(response.status_code)
    assert seen == {400, 401, 404, 409, 413, 422}
    created = client.post("/primitives", json=primitive_body(0.37), headers=auth)
    _check_against_document(document, "POST", "/primitives", created)
    assert created.status_code == 201 and created.headers["Location"].startswith("/primitives/")
