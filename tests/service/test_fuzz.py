"""Property-based tests of the whole API from its own OpenAPI document (schemathesis).

Whatever /openapi.json exposes is fuzzed, so a new endpoint is covered as soon as it is routed.
A real uvicorn (``gpdmp-service serve``) on a SQLite file and on PostgreSQL; schemathesis' CLI
runs its fuzzing phase (valid and invalid requests for every operation) and its stateful phase
(sequences following the document's links, e.g. create a skill, read it, delete it). It fails
on any 5xx, any response whose status code, content type, headers or body the document does not
declare, and any schema-invalid request that is accepted. Not checked: that every
schema-valid request is accepted (positive_data_acceptance): some rules span fields or the
stored skill (weights per the skill's dimensions, start/goal per dimension), which JSON Schema
cannot state; those get 422 by design. Nor that a deleted resource is gone (use_after_free):
DELETE /primitives/{id} retracts, and the primitive stays readable for audit by design.

Bounded for CI: MAX_EXAMPLES per operation and a fixed seed (GPDMP_FUZZ_SEED picks another,
GPDMP_FUZZ_EXAMPLES more examples, e.g. for a longer local search).
"""

from __future__ import annotations

import os
import subprocess
import sys

import httpx

from gpdmp.service.migrate import upgrade

MAX_EXAMPLES = int(os.environ.get("GPDMP_FUZZ_EXAMPLES", "40"))
SEED = os.environ.get("GPDMP_FUZZ_SEED", "8")
CHECKS = ("not_a_server_error,status_code_conformance,content_type_conformance,"
          "response_headers_conformance,response_schema_conformance,negative_data_rejection,"
          "missing_required_header,unsupported_method,ensure_resource_availability")


def test_api_fuzzed_from_its_openapi_document(database_url, start_server, tmp_path,
                                              primitive_body):
    if not database_url.startswith("sqlite"):
        upgrade(database_url)  # PostgreSQL: migrating is a separate step before serving
    server = start_server({"GPDMP_DATABASE_URL": database_url})
    # A few primitives, so that the model, predict and primitive-id operations have data.
    with httpx.Client(base_url=server.url, timeout=30) as http:
        for length in (0.31, 0.35, 0.40):
            assert http.post("/primitives", json=primitive_body(length)).status_code == 201
    command = [
        sys.executable, "-c", "from schemathesis.cli import schemathesis; schemathesis()",
        "run", f"{server.url}/openapi.json",
        "--phases", "fuzzing,stateful", "--checks", CHECKS,
        "--max-examples", str(MAX_EXAMPLES), "--seed", SEED, "--workers", "1",
        "--request-timeout", "30", "--suppress-health-check", "all",
        "--report-dir", str(tmp_path / "schemathesis-report"),
    ]
    run = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path,
                         env={**os.environ, "NO_COLOR": "1"})
    assert run.returncode == 0, run.stdout[-6000:] + run.stderr[-2000:] + server.output()
    assert " passed" in run.stdout and "generated" in run.stdout, run.stdout[-2000:]
