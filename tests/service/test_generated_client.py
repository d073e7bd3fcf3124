"""A client generated from the live OpenAPI document works: the way users make theirs.

openapi-python-client (the version pinned in pyproject.toml's test extra) generates a package
from a real server's /openapi.json; the test imports it from a tmp dir and drives it: read the
default skill (seeded at start), insert a primitive, predict, and get answers the document
declares as errors back parsed into their models. An operation id renamed, an answer
undeclared or declared with the wrong body shows up here as a missing function, a None or a
parse error, as it would for a user.
"""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys
import typing

import pytest

PACKAGE = "gpdmp_client"
TOKEN = "generated-client-token"
# No post hooks: the default ones run ruff over the generated code, which adds nothing to the
# test and would depend on a ruff on PATH. The package name is fixed so the test can import it.
CONFIG = f"package_name_override: {PACKAGE}\npost_hooks: []\n"


@pytest.fixture
def generated(tmp_path, start_server):
    """(the generated package, its module finder, the server) on a fresh SQLite database."""
    server = start_server({"GPDMP_DATABASE_URL": f"sqlite:///{tmp_path / 'gpdmp.sqlite3'}",
                           "GPDMP_API_TOKEN": TOKEN})
    (tmp_path / "config.yaml").write_text(CONFIG)
    out = tmp_path / "client"
    # The command a user runs (service/README.md), against the live document: fetched without
    # the token, as generators do (it holds no data).
    run = subprocess.run(
        [sys.executable, "-m", "openapi_python_client", "generate",
         "--url", f"{server.url}/openapi.json", "--config", str(tmp_path / "config.yaml"),
         "--output-path", str(out), "--fail-on-warning"],
        capture_output=True, text=True, timeout=120, cwd=tmp_path)
    # --fail-on-warning: what it could not generate (an unsupported schema, clashing names)
    # would otherwise be a warning, and the client would silently lack it.
    assert run.returncode == 0, run.stdout + run.stderr
    assert (out / PACKAGE / "__init__.py").is_file()
    sys.path.insert(0, str(out))
    try:
        yield (lambda name: importlib.import_module(f"{PACKAGE}.{name}")), server
    finally:
        sys.path.remove(str(out))
        for name in [m for m in sys.modules if m == PACKAGE or m.startswith(f"{PACKAGE}.")]:
            del sys.modules[name]


def _client_types(function) -> list[str]:
    """The class names the ``client`` parameter of a generated function accepts."""
    annotation = inspect.signature(function).parameters["client"].annotation
    return sorted(t.__name__ for t in typing.get_args(annotation) or (annotation,))


def test_generated_client_inserts_predicts_and_parses_errors(generated, primitive_body):
    module, server = generated
    client_module = module("client")
    models = module("models")
    get_skill = module("api.skills.get_skill")
    add_primitive = module("api.primitives.add_primitive")
    predict = module("api.predict.predict")
    get_primitive = module("api.primitives.get_primitive")
    client = client_module.AuthenticatedClient(base_url=server.url, token=TOKEN, timeout=30.0)
    # The document's bearer scheme: secured operations take only the client with a token,
    # /health (security: []) either.
    assert _client_types(predict.sync) == ["AuthenticatedClient"]
    assert _client_types(module("api.health.health").sync) == ["AuthenticatedClient", "Client"]

    with client:
        skill = get_skill.sync(name="ball-in-cup", client=client)  # seeded at start
        assert isinstance(skill, models.SkillOut) and skill.current_version == 0

        body = models.PrimitiveCreate.from_dict(primitive_body(0.37, client_ref="generated"))
        stored = add_primitive.sync_detailed(client=client, body=body)
        assert stored.status_code == 201, stored.content
        assert isinstance(stored.parsed, models.PrimitiveWrite)
        assert stored.headers["Location"] == f"/primitives/{stored.parsed.primitive.id}"
        assert stored.parsed.primitive.client_ref == "generated"
        version = stored.parsed.model_version.version
        assert version == 1

        prediction = predict.sync(client=client, length=0.37)
        assert isinstance(prediction, models.Prediction), prediction
        assert prediction.version == version
        weights = prediction.weights.to_dict()
        assert sorted(weights) == ["y", "z"] and len(weights["y"]) == 55

        # Declared errors come back parsed, not None: a task outside the skill's range (422),
        # an unknown primitive (404), and no token (401).
        refused = predict.sync(client=client, length=5.0)
        assert isinstance(refused, models.FieldErrors), refused
        assert refused.detail[0].loc == ["query", "length"] and refused.detail[0].msg
        missing = get_primitive.sync(primitive_id=999_999, client=client)
        assert isinstance(missing, models.ErrorMessage) and "not found" in missing.detail

    anonymous = client_module.Client(base_url=server.url, timeout=30.0)
    with anonymous:
        unauthorised = predict.sync_detailed(client=anonymous, length=0.37)
    assert unauthorised.status_code == 401
    assert isinstance(unauthorised.parsed, models.ErrorMessage)
