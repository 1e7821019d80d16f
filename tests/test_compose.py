"""docker-compose.yml and the Dockerfile, checked against the code (Docker is not needed):
every command parses with the real command line, vsss's or Ray's, so a renamed option fails
here; every VSSS_ variable is one the code reads; the data volume, the database and Ray's
token are shared as the services need. `docker compose config` runs too where Compose is
installed."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import typer
import yaml
from sqlalchemy.engine import make_url

from cli import app
from league.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker-compose.yml"
DOCKERFILE = ROOT / "Dockerfile"
PYPROJECT = ROOT / "pyproject.toml"
OUR_IMAGE = ("ray-head", "ray-worker", "runner", "api")
DATA_USERS = ("api", "runner", "ray-worker")  # where bundles and trajectories are read
RAY_NODES = ("ray-head", "ray-worker", "runner")
SERVES = (
    "from fastapi.testclient import TestClient; from web.app import create_app; "
    "print(TestClient(create_app()).get({path!r}).status_code)"
)
_DEFAULTED = re.compile(r"\$\{(\w+):-([^}]*)\}")


@pytest.fixture(scope="module")
def services() -> dict:
    return yaml.safe_load(COMPOSE.read_text())["services"]


def resolved(value: str) -> str:
    """A value as Compose reads it when the variables it defaults are unset."""
    return _DEFAULTED.sub(lambda m: m.group(2), value)


def steps(service: dict) -> list[list[str]]:
    """The commands a service runs: its command, or each `&&` step of a `sh -c` script."""
    command = service["command"]
    command = shlex.split(command) if isinstance(command, str) else list(command)
    if command[:2] != ["sh", "-c"]:
        return [command]
    found: list[list[str]] = [[]]
    for token in shlex.split(command[2]):
        if token == "&&":
            found.append([])
        elif token != "exec" or found[-1]:
            found[-1].append(token)
    return found


def parse(args: list[str]) -> dict:
    """The parameters `vsss ...` or `ray ...` would run with, parsed by the real command line
    (an unknown option or a bad value raises)."""
    if args[0] == "vsss":
        command = typer.main.get_command(app)
    elif args[0] == "ray":
        command = pytest.importorskip("ray.scripts.scripts").cli
    else:
        raise AssertionError(f"a command that is neither vsss nor ray: {args}")
    rest = [resolved(a) for a in args[1:]]
    name = args[0]
    while hasattr(command, "commands"):  # a group: the next argument names its subcommand
        name, rest = rest[0], rest[1:]
        assert name in command.commands, f"{args[0]} has no command {name!r}"
        command = command.commands[name]
    return command.make_context(name, rest).params


def commands(services: dict, name: str) -> dict[str, dict]:
    """A service's steps by program ("vsss" or "ray"), parsed."""
    return {step[0]: parse(step) for step in steps(services[name])}


def environment(service: dict) -> dict[str, str]:
    env = service.get("environment", {})
    if isinstance(env, list):
        env = dict(item.split("=", 1) for item in env)
    return {k: str(v) for k, v in env.items()}


def data_dir(services: dict) -> str:
    (path,) = {environment(services[name])["VSSS_DATA_DIR"] for name in DATA_USERS}
    return path


def test_five_services_four_of_them_on_our_image(services):
    assert set(services) == {"postgres", "ray-head", "ray-worker", "runner", "api"}
    assert services["postgres"]["image"] == "postgres:17"
    assert {(services[n]["image"], services[n]["build"]) for n in OUR_IMAGE} == {
        ("vsss-league:latest", ".")
    }


def test_every_command_parses_with_the_real_command_line(services):
    api = commands(services, "api")["vsss"]
    # the viewer is the app's own (/viewer/): no port of its own to publish
    assert (api["host"], api["worker"], api["viewer"]) == ("0.0.0.0", False, True)
    head = commands(services, "ray-head")["ray"]
    assert (head["head"], head["num_cpus"], head["block"]) == (True, 0, True)
    cluster = f"ray-head:{head['port']}"
    worker_node = commands(services, "ray-worker")["ray"]
    assert (worker_node["address"], worker_node["block"]) == (cluster, True)
    assert worker_node["num_cpus"] == 2  # RAY_WORKER_CPUS's default
    runner = commands(services, "runner")
    # the runner joins as a node without CPUs, then its driver connects through that node
    assert (runner["ray"]["address"], runner["ray"]["num_cpus"]) == (cluster, 0)
    assert not runner["ray"]["block"]  # so that the script goes on to the worker
    assert (runner["vsss"]["executor"], runner["vsss"]["address"]) == ("ray", cluster)
    assert [s[0] for s in steps(services["runner"])] == ["ray", "vsss"]


def test_every_vsss_variable_is_one_the_code_reads(services):
    prefix = Settings.model_config["env_prefix"]
    known = {f"{prefix}{name}".upper() for name in Settings.model_fields}
    stack = [typer.main.get_command(app)]
    while stack:
        command = stack.pop()
        stack += getattr(command, "commands", {}).values()
        for param in command.params:
            envvar = getattr(param, "envvar", None)
            known |= {envvar} if isinstance(envvar, str) else set(envvar or ())
    used = {k for s in services.values() for k in environment(s) if k.startswith("VSSS_")}
    assert used and used <= known, used - known


def test_the_database_url_names_the_postgres_service(services):
    (url,) = {resolved(environment(services[n])["VSSS_DATABASE_URL"]) for n in DATA_USERS}
    url = make_url(url)
    postgres = environment(services["postgres"])
    assert url.drivername == "postgresql+psycopg"
    assert (url.host, url.port) == ("postgres", 5432)
    assert (url.username, url.password, url.database) == (
        postgres["POSTGRES_USER"],
        postgres["POSTGRES_PASSWORD"],
        postgres["POSTGRES_DB"],
    )


def test_the_database_driver_is_importable_with_the_postgres_extra(services):
    pytest.importorskip("psycopg", reason="the postgres extra is not installed")
    extras = tomllib.loads(PYPROJECT.read_text())["project"]["optional-dependencies"]
    assert any(req.startswith("psycopg") for req in extras["postgres"])
    url = make_url(resolved(environment(services["api"])["VSSS_DATABASE_URL"]))
    assert url.get_dialect().import_dbapi().__name__ == "psycopg"


def test_the_api_publishes_its_port_and_checks_a_path_it_serves(services):
    api = services["api"]
    port = commands(services, "api")["vsss"]["port"]
    assert api["ports"] == [f"{port}:{port}"]
    check = " ".join(api["healthcheck"]["test"])
    ((checked_port, path),) = re.findall(r"http://127\.0\.0\.1:(\d+)(/[\w./-]*)", check)
    assert int(checked_port) == port
    # in a fresh interpreter: under pytest, tests/web can shadow the web package
    served = subprocess.run(
        [sys.executable, "-c", SERVES.format(path=path)], capture_output=True, text=True, cwd=ROOT
    )
    assert served.returncode == 0, served.stderr[-2000:]
    assert served.stdout.split() == ["200"]


def test_one_named_volume_holds_the_data_in_every_container_that_reads_it(services):
    volumes = yaml.safe_load(COMPOSE.read_text())["volumes"]
    path = data_dir(services)
    mounted = set()
    for name in DATA_USERS:
        sources = [v.split(":")[0] for v in services[name]["volumes"] if v.split(":")[1] == path]
        assert len(sources) == 1, (name, services[name]["volumes"])
        mounted.add(sources[0])
    (volume,) = mounted
    assert volume in volumes  # named, not a host folder
    assert "pgdata" in volumes and services["postgres"]["volumes"][0].startswith("pgdata:")
    dockerfile = DOCKERFILE.read_text()
    assert f"ENV VSSS_DATA_DIR={path}" in dockerfile


def test_ray_workers_scale(services):
    worker = services["ray-worker"]
    assert "container_name" not in worker
    assert "ports" not in worker


def test_restart_policies_everywhere_and_health_where_others_wait(services):
    assert {s["restart"] for s in services.values()} == {"unless-stopped"}
    for name in ("postgres", "ray-head", "api"):
        assert services[name]["healthcheck"]["test"][0] == "CMD", name
    assert parse(services["ray-head"]["healthcheck"]["test"][1:])["address"] == "ray-head:6379"
    for name, service in services.items():
        for dependency, condition in service.get("depends_on", {}).items():
            assert condition == {"condition": "service_healthy"}, (name, dependency)
            assert "healthcheck" in services[dependency], (name, dependency)
    # the API migrates the database before it listens: the runner waits, so one migrates
    assert "api" in services["runner"]["depends_on"]


def test_ray_nodes_and_the_driver_share_one_token_from_the_environment(services):
    auth = {(environment(services[n])["RAY_AUTH_MODE"], environment(services[n])["RAY_AUTH_TOKEN"])
            for n in RAY_NODES}  # fmt: skip
    ((mode, token),) = auth
    assert mode == "token"
    assert token.startswith("${RAY_AUTH_TOKEN:?")  # required from .env, never written here


def test_the_dockerfile_installs_the_pinned_torch_first_then_the_extras_as_a_user():
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    (torch,) = [d for d in project["dependencies"] if d.startswith("torch")]
    dockerfile = DOCKERFILE.read_text()
    installs = re.findall(r"pip install (\S+)", dockerfile)
    assert installs[:2] == [torch, "'.[ray,postgres]'"]
    assert {"ray", "postgres"} <= set(project["optional-dependencies"])
    assert re.findall(r"^FROM (\S+)$", dockerfile, flags=re.MULTILINE) == ["python:3.11-slim"]
    (user,) = re.findall(r"^USER (\S+)$", dockerfile, flags=re.MULTILINE)
    assert user not in ("root", "0")


def test_the_image_copies_every_package_the_project_installs():
    """A package left out of the image would install nothing for it: `vsss` itself (cli/)
    would not import."""
    found = tomllib.loads(PYPROJECT.read_text())["tool"]["setuptools"]["packages"]["find"]
    packages = {pattern.rstrip("*") for pattern in found["include"]}
    copied = set(re.findall(r"^COPY (\S+) \1$", DOCKERFILE.read_text(), flags=re.MULTILINE))
    assert packages == copied == {"arena", "agents", "analytics", "league", "web", "cli"}
    assert {p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file()} == packages


def test_docker_compose_accepts_the_file():
    if shutil.which("docker") is None:
        pytest.skip("docker is not installed")
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode != 0:
        pytest.skip("Docker Compose is not installed")
    env = {**os.environ, "RAY_AUTH_TOKEN": "test-token"}  # the variable the file requires
    checked = subprocess.run(
        ["docker", "compose", "-f", str(COMPOSE), "config", "-q"],
        capture_output=True, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    assert checked.returncode == 0, checked.stderr
