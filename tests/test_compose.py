"""Static checks of docker-compose.yml, deploy/nginx.conf and the Dockerfile (no Docker here).

Each compose service's command goes through the real command-line code
(``gpdmp.service.cli.main`` with its migrate/serve steps replaced, ``gpdmp.worker.cli._parser``
and ``gpdmp.worker.jobs_cli.service_client``)
with exactly the environment the compose file gives it; ports and URLs are followed from the
workers through nginx to the API; the start order is checked; and every module an image runs
may import only what that image's extras declare. ``problems`` lists every inconsistency, and
``test_breaking_it_is_caught`` proves that each kind of breakage is reported.
"""

from __future__ import annotations

import ast
import copy
import importlib.metadata
import importlib.util
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from unittest import mock
from urllib.parse import urlsplit

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
TOKEN = "compose-test-token"
WORKER_TOKEN = "gpdmp_" + "w" * 43  # the form gpdmp.service.tokens.register accepts
HOST_ENV = {"GPDMP_API_TOKEN": TOKEN, "GPDMP_WORKER_TOKEN": WORKER_TOKEN}  # what .env holds
FIRST_PARTY = {"gpdmp"}  # the one import name of the distribution (service, worker inside)
NGINX_RESOLVE_SINCE = (1, 27, 3)  # `server ... resolve` in open-source nginx


# ---- reading the files --------------------------------------------------------------------------

class MissingVariable(ValueError):
    """A ``${VAR:?message}`` the host environment does not set: compose refuses to start."""


_VARIABLE = re.compile(r"\$\$|\$\{(?P<name>\w+)(?:(?P<op>:?[-?])(?P<arg>[^}]*))?\}")


def interpolate(value, env: dict[str, str]):
    """Compose's variable substitution (``${V}``, ``${V:-default}``, ``${V:?error}``, ``$$``)
    applied to every string of a parsed compose file."""
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if not isinstance(value, str):
        return value

    def substitute(match: re.Match) -> str:
        if match.group(0) == "$$":
            return "$"
        name, op, arg = match["name"], match["op"], match["arg"] or ""
        current = env.get(name)
        unset = current is None or (op is not None and op.startswith(":") and current == "")
        if op in (":?", "?") and unset:
            raise MissingVariable(f"{name}: {arg}")
        if op in (":-", "-") and unset:
            return arg
        return current or ""

    return _VARIABLE.sub(substitute, value)


def load_compose() -> dict:
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())  # merge keys (<<) resolved


def load_nginx(compose: dict) -> str:
    """The nginx config the proxy service mounts at /etc/nginx/nginx.conf."""
    for volume in compose["services"]["proxy"].get("volumes", []):
        source, target = volume.split(":")[:2]
        if target == "/etc/nginx/nginx.conf":
            return (REPO / source).read_text()
    raise AssertionError("the proxy mounts no /etc/nginx/nginx.conf")


def nginx_facts(text: str) -> dict:
    text = re.sub(r"#[^\n]*", "", text)
    upstreams = {name: re.findall(r"\bserver\s+([\w.-]+):(\d+)", body)
                 for name, body in re.findall(r"upstream\s+(\w+)\s*\{([^}]*)\}", text)}
    return {"listen": [int(p) for p in re.findall(r"\blisten\s+(?:[\d.]+:)?(\d+)", text)],
            "proxy_pass": re.findall(r"proxy_pass\s+http://([\w.-]+)\s*;", text),
            "upstreams": {n: [(h, int(p)) for h, p in s] for n, s in upstreams.items()},
            "resolve": re.search(r"\bserver\s+\S+\s+[^;]*\bresolve\b", text) is not None}


def dockerfile_stages(text: str) -> dict[str, dict]:
    """Stage name -> the extras whose requirements it installs (``deploy/requirements.py
    EXTRAS``) and its GPDMP_* ENV."""
    stages: dict[str, dict] = {}
    current = None
    for line in text.replace("\\\n", " ").splitlines():
        if match := re.match(r"FROM\s+\S+\s+AS\s+(\w+)", line, re.I):
            current = stages.setdefault(match[1], {"extras": set(), "env": set()})
        elif current is not None and (match := re.search(r"requirements\.py\s+([\w,-]+)", line)):
            current["extras"] |= {e.strip() for e in match[1].split(",")}
        elif current is not None and line.startswith("ENV "):
            current["env"] |= set(re.findall(r"\b(GPDMP_\w+)=", line))
    return stages


# ---- the project's own code: CLIs, settings, declared dependencies -----------------------------

def _environment(service: dict) -> dict[str, str]:
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) for item in env)
    return {k: str(v) for k, v in env.items()}


def _isolated_env(env: dict[str, str]):
    """os.environ with no GPDMP_* of the test runner, plus ``env``; restored afterwards."""
    patch = mock.patch.dict(os.environ, {})
    patch.start()
    for name in [n for n in os.environ if n.startswith("GPDMP_")]:
        del os.environ[name]
    os.environ.update(env)
    return patch


def run_service_cli(argv: list[str], env: dict[str, str]) -> dict:
    """``gpdmp-service`` with ``argv`` through gpdmp.service.cli.main, migrate and serve replaced:
    what they would have been called with. SystemExit for arguments argparse refuses."""
    from gpdmp.service import cli

    seen: dict = {}
    patch = _isolated_env(env)
    try:
        with (mock.patch.object(cli, "_migrate", lambda s: seen.update(command="migrate",
                                                                        settings=s)),
              mock.patch.object(cli, "_serve", lambda s, w, *_: seen.update(
                  command="serve", settings=s, workers=w) or 0),
              mock.patch.object(cli, "_token", lambda s, a: seen.update(
                  command="token", settings=s, args=a,
                  secret=os.environ.get(a.from_env or "")) or 0)):
            code = cli.main(argv)
    finally:
        patch.stop()
    if code:  # refused before migrate or serve was reached, e.g. a setting that does not validate
        raise RuntimeError(f"gpdmp-service exited with {code}")
    return seen


def run_worker_cli(argv: list[str], env: dict[str, str]) -> dict:
    """``gpdmp-worker`` with ``argv`` through worker.cli's parser, and the URL and token its
    client would use (gpdmp.worker.jobs_cli.service_client, the code path of every job command)."""
    from gpdmp.worker import jobs_cli
    from gpdmp.worker.cli import _parser

    patch = _isolated_env(env)
    try:
        args = _parser().parse_args(argv)
        client = jobs_cli.service_client(args)
    finally:
        patch.stop()
    try:
        return {"command": args.command, "url": client.base_url,
                "authorization": client._http.headers.get("Authorization")}
    finally:
        client.close()


def setting_names(program: str) -> set[str]:
    from pydantic_settings import BaseSettings

    from gpdmp.service.config import Settings
    from gpdmp.worker.jobs_cli import WorkerSettings

    classes: dict[str, type[BaseSettings]] = {"gpdmp-service": Settings,
                                              "gpdmp-worker": WorkerSettings}
    cls = classes[program]
    prefix = cls.model_config["env_prefix"]
    return {prefix + name.upper() for name in cls.model_fields}


def _requirement_name(requirement: str) -> str:
    name = re.match(r"[A-Za-z0-9._-]+", requirement)
    assert name is not None, requirement
    return re.sub(r"[-_.]+", "-", name[0]).lower()


def declared(extras: set[str]) -> set[str]:
    """Distributions an install of the core plus ``extras`` declares: what the Dockerfile's
    ``deploy/requirements.py`` prints for them."""
    spec = importlib.util.spec_from_file_location("requirements", REPO / "deploy/requirements.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return {_requirement_name(r) for r in module.requirements(sorted(extras))}


# The files of each part, as globs from the repository's root: the core is gpdmp/*.py alone
# (service/, worker/, ... live under gpdmp/ too, each its own part). The worker image runs the
# environment plugins shipped in gpdmp/environments/ as well.
CORE, SERVICE, WORKER, MIGRATIONS = ("gpdmp/*.py", "gpdmp/service/**/*.py",
                                     "gpdmp/worker/**/*.py", "gpdmp/migrations/**/*.py")
ENVIRONMENTS = "gpdmp/environments/**/*.py"


def _python_files(parts: list[str]) -> list[Path]:
    return sorted({path for pattern in parts for path in REPO.glob(pattern)})


def _imported_modules(path: Path) -> list[str]:
    """Every absolute import of one file (also inside functions)."""
    modules: list[str] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            modules += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules.append(node.module)
    return modules


def imported_distributions(parts: list[str]) -> dict[str, set[str]]:
    """Third-party top-level module -> the distributions that provide it, for every import
    of the .py files of ``parts`` (globs)."""
    provides = importlib.metadata.packages_distributions()
    found: dict[str, set[str]] = {}
    for path in _python_files(parts):
        for module in _imported_modules(path):
            top = module.split(".")[0]
            if top in sys.stdlib_module_names or top in FIRST_PARTY or top == "__future__":
                continue
            found[top] = {_requirement_name(d) for d in provides.get(top, [top])}
    return found


def first_party_imports(parts: list[str]) -> set[str]:
    """Every ``gpdmp.*`` module imported by the .py files of ``parts`` (globs)."""
    return {module for path in _python_files(parts) for module in _imported_modules(path)
            if module.split(".")[0] == "gpdmp"}


# ---- the checks ---------------------------------------------------------------------------------

def _port_of(url: str) -> int:
    parts = urlsplit(url)
    return parts.port or {"http": 80, "https": 443}[parts.scheme]


def _health_urls(service: dict) -> list[str]:
    test = (service.get("healthcheck") or {}).get("test") or []
    return re.findall(r"https?://[\w.:-]+/\S*?(?=['\"\s]|$)", " ".join(test))


def _condition(compose: dict, service: str, dependency: str) -> str | None:
    depends = compose["services"][service].get("depends_on") or {}
    if isinstance(depends, list):
        return "service_started" if dependency in depends else None
    return (depends.get(dependency) or {}).get("condition")


def problems(compose: dict, nginx_text: str, dockerfile_text: str) -> list[str]:
    """Every inconsistency between the compose topology and the code it runs ([] = none)."""
    found: list[str] = []
    services = compose["services"]
    for required in ("db", "migrate", "api", "proxy", "worker"):
        if required not in services:
            return [f"no '{required}' service"]
    try:
        resolved = interpolate(services, HOST_ENV)
    except MissingVariable as exc:
        return [f"needs a variable beyond {' and '.join(HOST_ENV)} in .env: {exc}"]
    stages = dockerfile_stages(dockerfile_text)
    ran: dict[str, dict] = {}

    # Commands through the real CLIs, with exactly the environment compose gives them.
    for name, service in resolved.items():
        command, env = service.get("command"), _environment(service)
        program = command[0] if isinstance(command, list) and command else None
        gpdmp_env = {k for k in env if k.startswith("GPDMP_")}
        if program not in ("gpdmp-service", "gpdmp-worker"):
            if gpdmp_env or "build" in service:
                found.append(f"{name}: builds or configures gpdmp but runs no gpdmp command "
                             f"(exec-form list): {command}")
            continue
        for variable in sorted(gpdmp_env - setting_names(program)):
            found.append(f"{name}: {variable} is not a setting of {program}")
        try:
            ran[name] = (run_service_cli if program == "gpdmp-service" else run_worker_cli)(
                command[1:], env)
        except SystemExit:
            found.append(f"{name}: {program} refuses the arguments {command[1:]}")
        except Exception as exc:  # noqa: BLE001 (a setting that does not validate, for one)
            found.append(f"{name}: {program} {command[1:]} fails: {type(exc).__name__}: {exc}")
        target = (service.get("build") or {}).get("target")
        if target not in stages:
            found.append(f"{name}: build target {target!r} is not a Dockerfile stage "
                         f"({sorted(stages)})")
            continue
        for variable in sorted(stages[target]["env"] - setting_names(program)):
            found.append(f"Dockerfile stage {target}: ENV {variable} is not a setting of "
                         f"{program}")
    if any(n not in ran for n in ("migrate", "api", "worker")):
        return found + ["migrate, api or worker did not run through its CLI"]
    migrate, api, worker = ran["migrate"], ran["api"], ran["worker"]

    # The database: migrate and the API use the same one, on the db service.
    if migrate.get("command") != "migrate" or api.get("command") != "serve":
        found.append(f"migrate runs {migrate.get('command')!r}, api {api.get('command')!r}")
    url = urlsplit(api["settings"].resolved_database_url)
    if migrate["settings"].resolved_database_url != api["settings"].resolved_database_url:
        found.append("migrate and api use different databases")
    if not url.scheme.startswith("postgresql") or url.hostname != "db":
        found.append(f"api's database is not PostgreSQL on the db service: {url.geturl()}")
    db_env = _environment(resolved["db"])
    if (url.username, url.path.lstrip("/")) != (db_env.get("POSTGRES_USER"),
                                                 db_env.get("POSTGRES_DB")):
        found.append("api's database user or name is not the db service's")
    if "psycopg" in url.scheme and "postgres" not in stages.get(
            services["api"]["build"]["target"], {}).get("extras", set()):
        found.append("the service image does not install the [postgres] extra its URL needs")

    # The API: every interface, with a token (else it refuses to start), no host port.
    from gpdmp.service.app import InsecureBind, check_bind

    settings = api["settings"]
    if settings.host != "0.0.0.0":
        found.append(f"api binds {settings.host}: the proxy cannot reach it")
    try:
        check_bind(settings)
    except InsecureBind as exc:
        found.append(f"api would refuse to start: {exc}")
    try:
        interpolate(services["api"].get("environment"), {})
        found.append("api starts without GPDMP_API_TOKEN in the host environment")
    except MissingVariable:
        pass
    for scaled in ("api", "worker"):
        if resolved[scaled].get("ports") or resolved[scaled].get("container_name"):
            found.append(f"{scaled}: a host port or container_name stops --scale {scaled}=N")
    for health in _health_urls(resolved["api"]):
        if _port_of(health) != settings.port or urlsplit(health).path != "/health":
            found.append(f"api's health check {health} is not its /health on {settings.port}")

    # The proxy: nginx upstream -> api's port; listen -> published port and the workers' URL.
    nginx = nginx_facts(nginx_text)
    for upstream in nginx["proxy_pass"]:
        for host, port in nginx["upstreams"].get(upstream, [(upstream, 80)]):
            if host != "api" or port != settings.port:
                found.append(f"nginx's upstream {host}:{port} is not api:{settings.port}")
    if not nginx["proxy_pass"]:
        found.append("nginx proxies nothing")
    image = resolved["proxy"].get("image", "")
    version = tuple(int(v) for v in re.findall(r"\d+", image.partition(":")[2])[:3])
    if nginx["resolve"] and version < NGINX_RESOLVE_SINCE:
        found.append(f"{image}: `server ... resolve` needs nginx >= 1.27.3")
    published = [int(str(p).rsplit(":", 1)[1]) for p in resolved["proxy"].get("ports", [])]
    if not published or any(port not in nginx["listen"] for port in published):
        found.append(f"proxy publishes {published}, nginx listens on {nginx['listen']}")
    for health in _health_urls(resolved["proxy"]):
        if _port_of(health) not in nginx["listen"]:
            found.append(f"proxy's health check {health} is not a port nginx listens on")
    service_url = urlsplit(worker["url"])
    if service_url.hostname != "proxy" or _port_of(worker["url"]) not in nginx["listen"]:
        found.append(f"the workers' service URL {worker['url']} is not the proxy "
                     f"(http://proxy on one of {nginx['listen']})")
    # Least privilege: the workers send a worker-scoped token that a one-shot step stores
    # before they start, never the admin (bootstrap) token.
    stores = {name: r for name, r in ran.items() if r.get("command") == "token"
              and r["args"].token_command == "create" and r["args"].from_env}
    if worker["authorization"] == f"Bearer {TOKEN}":
        found.append("the workers send the admin token (GPDMP_API_TOKEN): give them a "
                     "worker-scoped one")
    elif not any(worker["authorization"] == f"Bearer {r['secret']}" for r in stores.values()):
        found.append("the workers send a token no service stores (token create --from-env)")
    for name, stored in stores.items():
        if f"Bearer {stored['secret']}" != worker["authorization"]:
            continue
        if stored["args"].scope != "worker":
            found.append(f"{name} stores the workers' token with scope {stored['args'].scope}, "
                         "not worker")
        if _condition(compose, "worker", name) != "service_completed_successfully":
            found.append(f"worker must depend on {name} with service_completed_successfully")
        if _condition(compose, name, "migrate") != "service_completed_successfully":
            found.append(f"{name} must depend on migrate with service_completed_successfully")
        if stored["settings"].resolved_database_url != api["settings"].resolved_database_url:
            found.append(f"{name} stores the token in another database than the api's")
        if services[name].get("restart", "no") != "no":
            found.append(f"{name} is one-shot: it must not be restarted")

    # Start order: db healthy -> migrate done -> api healthy -> proxy healthy -> workers.
    order = [("migrate", "db", "service_healthy"),
             ("api", "migrate", "service_completed_successfully"),
             ("proxy", "api", "service_healthy"),
             ("worker", "proxy", "service_healthy")]
    for service, dependency, condition in order:
        if _condition(compose, service, dependency) != condition:
            found.append(f"{service} must depend on {dependency} with {condition}")
    for name, service in services.items():
        for dependency in service.get("depends_on") or {}:
            if (_condition(compose, name, dependency) == "service_healthy"
                    and not services[dependency].get("healthcheck")):
                found.append(f"{name} waits for {dependency} to be healthy: it has no check")
    if services["migrate"].get("restart", "no") != "no":
        found.append("migrate is one-shot: it must not be restarted")

    # The images: the service one never needs MuJoCo.
    service_target = services["api"]["build"]["target"]
    if "mujoco" in declared(stages.get(service_target, {}).get("extras", set())):
        found.append(f"the service image ({service_target}) installs MuJoCo")
    return found


# ---- the tests ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def files() -> tuple[dict, str, str]:
    compose = load_compose()
    return compose, load_nginx(compose), (REPO / "Dockerfile").read_text()


def test_compose_matches_the_code(files):
    assert problems(*files) == []


def _set(path: str, value) -> Callable[[dict, dict], None]:
    def change(compose: dict, _text: dict) -> None:
        *parents, last = path.split(".")
        node = compose
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        if value is None:
            del node[last]
        else:
            node[last] = value
    return change


def _nginx(old: str, new: str) -> Callable[[dict, dict], None]:
    def change(_compose: dict, text: dict) -> None:
        assert old in text["nginx"]
        text["nginx"] = text["nginx"].replace(old, new)
    return change


SERVE = ["gpdmp-service", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "1"]
BREAKAGES = {
    # name: (a change to the compose file or the nginx config, a word the problem names)
    "worker bypasses the proxy": (
        _set("services.worker.environment.GPDMP_SERVICE_URL", "http://api:8000"), "proxy"),
    "worker URL on a wrong port": (
        _set("services.worker.environment.GPDMP_SERVICE_URL", "http://proxy:8081"), "proxy"),
    "api on another port than nginx's upstream": (
        _set("services.api.command", [*SERVE[:5], "9000", *SERVE[6:]]), "upstream"),
    "api on loopback": (_set("services.api.command", [*SERVE[:3], "127.0.0.1", *SERVE[4:]]),
                        "binds"),
    "a misspelt option": (_set("services.api.command", [*SERVE[:2], "--hots", *SERVE[3:]]),
                          "refuses"),
    "a worker option that does not exist": (
        _set("services.worker.command", ["gpdmp-worker", "run", "--servce", "x"]), "refuses"),
    "api without a token": (_set("services.api.environment.GPDMP_API_TOKEN", None), "token"),
    "workers with the admin token": (
        _set("services.worker.environment.GPDMP_API_TOKEN", "${GPDMP_API_TOKEN}"), "admin"),
    "the workers' token stored with the admin scope": (
        _set("services.worker-token.command",
             ["gpdmp-service", "token", "create", "--name", "compose-workers", "--scope", "admin",
              "--from-env", "WORKER_TOKEN"]), "not worker"),
    "workers before their token is stored": (
        _set("services.worker.depends_on.worker-token", None), "worker-token"),
    "the workers' token stored before the migration": (
        _set("services.worker-token.depends_on", None), "migrate"),
    "a setting that does not exist": (
        _set("services.api.environment.GPDMP_LEASE_SECONDS", "60"), "not a setting"),
    "a setting that does not validate": (
        _set("services.api.environment.GPDMP_JOB_MAX_ATTEMPTS", "0"), "fails"),
    "database credentials on the workers": (
        _set("services.worker.environment.GPDMP_DATABASE_URL", "postgresql://x@db/x"),
        "not a setting"),
    "migrate and api on different databases": (
        _set("services.migrate.environment.GPDMP_DATABASE_URL",
             "postgresql+psycopg://gpdmp:gpdmp@db:5432/other"), "different databases"),
    "migrate before the database is healthy": (
        _set("services.migrate.depends_on.db.condition", "service_started"), "migrate must"),
    "api before the migration finished": (
        _set("services.api.depends_on.migrate.condition", "service_started"), "api must"),
    "workers before the proxy is healthy": (_set("services.worker.depends_on", None),
                                            "worker must"),
    "waiting for a service without a health check": (
        _set("services.proxy.healthcheck", None), "no check"),
    "a fixed host port on the api": (_set("services.api.ports", ["8000:8000"]), "--scale"),
    "proxy publishes a port nginx does not listen on": (_set("services.proxy.ports",
                                                             ["8000:80"]), "listens"),
    "nginx upstream on the wrong port": (_nginx("server api:8000", "server api:8001"),
                                         "upstream"),
    "nginx upstream not the api": (_nginx("server api:8000", "server worker:8000"),
                                   "upstream"),
    "nginx listening elsewhere": (_nginx("listen 8080", "listen 8081"), "proxy"),
    "an nginx without `resolve`": (_set("services.proxy.image", "nginx:1.25.5-alpine"),
                                   "1.27.3"),
    "a build target the Dockerfile lacks": (_set("services.worker.build.target", "wrker"),
                                            "not a Dockerfile stage"),
}


@pytest.mark.parametrize("name", list(BREAKAGES))
def test_breaking_it_is_caught(files, name):
    compose, nginx, dockerfile = files
    change, word = BREAKAGES[name]
    compose, text = copy.deepcopy(compose), {"nginx": nginx}
    change(compose, text)
    found = problems(compose, text["nginx"], dockerfile)
    assert any(word in problem for problem in found), found


def test_breaking_the_dockerfile_is_caught(files):
    compose, nginx, dockerfile = files
    with_mujoco = dockerfile.replace("py service,postgres", "py service,postgres,worker")
    assert any("MuJoCo" in p for p in problems(compose, nginx, with_mujoco))
    no_driver = dockerfile.replace("py service,postgres", "py service")
    assert any("[postgres]" in p for p in problems(compose, nginx, no_driver))


@pytest.mark.parametrize(("image", "folders", "extras"), [
    ("service", [CORE, SERVICE, MIGRATIONS], {"service", "postgres"}),
    ("worker", [CORE, WORKER, ENVIRONMENTS], {"worker"}),
])
def test_each_image_imports_only_what_its_extras_declare(files, image, folders, extras):
    assert dockerfile_stages(files[2])[image]["extras"] == extras
    have = declared(extras)
    missing = {module: dists for module, dists in imported_distributions(folders).items()
               if not dists & have}
    assert missing == {}, f"the {image} image imports undeclared {missing}"


def test_the_service_image_needs_no_mujoco():
    assert "mujoco" not in imported_distributions([CORE, SERVICE, MIGRATIONS])
    assert "mujoco" in imported_distributions([ENVIRONMENTS])  # the check sees imports at all


def test_the_service_image_imports_no_worker_code():
    """The service image ships gpdmp.worker's files (one wheel) but not its dependencies."""
    imports = first_party_imports([CORE, SERVICE, MIGRATIONS])
    assert {m for m in imports if m.startswith(("gpdmp.worker", "gpdmp.environments"))} == set()
    assert "gpdmp.service.db" in imports  # the scan sees them (migrations/env.py)


def test_interpolation_as_compose_does_it():
    env = {"SET": "x", "EMPTY": ""}
    assert interpolate("${SET} ${EMPTY:-d} ${EMPTY-d} ${UNSET:-d} $$", env) == "x d  d $"
    with pytest.raises(MissingVariable):
        interpolate("${EMPTY:?needed}", env)
