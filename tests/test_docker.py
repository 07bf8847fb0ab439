"""docker/Dockerfile and docker/compose.yaml, checked statically (no Docker engine here): the
compose file parses and wires api, workers, Redis, PostgreSQL and one shared media volume; the
commands the image runs exist in the package with those flags; what the Dockerfile copies exists."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import yaml

from app.settings import Settings
from rewrite.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def _instructions(dockerfile: str) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) per instruction, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", dockerfile)
    lines = [line.strip() for line in text.splitlines() if line.strip() and not line.strip().startswith("#")]
    return [(line.split(None, 1)[0].upper(), line.split(None, 1)[1] if " " in line else "") for line in lines]


def _argv(command: str | list[str]) -> list[str]:
    return shlex.split(command) if isinstance(command, str) else list(command)


def _json_args(arguments: str) -> list[str]:
    return yaml.safe_load(arguments)  # a JSON array is valid YAML


def test_compose_has_the_services_and_one_shared_volume(compose: dict) -> None:
    services = compose["services"]
    assert {"api", "worker", "redis", "postgres"} <= set(services)
    api, worker = services["api"], services["worker"]
    assert api["build"]["dockerfile"] == "docker/Dockerfile" and (DOCKER / api["build"]["context"]).resolve() == ROOT
    assert api["image"] == worker["image"]  # the same code in every role
    for service in (api, worker):
        env = service["environment"]
        assert env["REWRITE_QUEUE_URL"].startswith("redis://redis:")
        assert env["REWRITE_DATABASE_URL"].startswith("postgresql://") and "@postgres:" in env["REWRITE_DATABASE_URL"]
        mounts = dict(volume.split(":")[:2][::-1] for volume in service["volumes"])
        assert mounts[env["REWRITE_DATA_DIR"]] in compose["volumes"]
        assert set(service["depends_on"]) == {"redis", "postgres"}
        # every variable the compose file sets is a setting the service reads
        fields = {f"REWRITE_{name.upper()}" for name in Settings.model_fields}
        assert set(env) <= fields
    assert api["volumes"] == worker["volumes"]
    assert worker["deploy"]["replicas"] >= 2
    port = int(api["ports"][0].split(":")[-1])
    assert _argv(api["command"])[_argv(api["command"]).index("--port") + 1] == str(port)


def test_commands_exist_in_the_package(compose: dict) -> None:
    dockerfile = (DOCKER / "Dockerfile").read_text()
    commands = [_argv(service["command"]) for service in compose["services"].values()
                if "command" in service and _argv(service["command"])[0] == "rewrite"]
    commands += [_json_args(args) for name, args in _instructions(dockerfile) if name == "CMD"]
    assert len(commands) == 3
    parser = build_parser()
    for argv in commands:
        assert argv[0] == "rewrite"
        args = parser.parse_args(argv[1:])  # exits (failing the test) on an unknown command or flag
        assert args.func.__module__ == "app.cli"
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'rewrite = "rewrite.cli:main"' in pyproject


def test_dockerfile_is_slim_non_root_with_a_healthcheck(tmp_path: Path) -> None:
    instructions = _instructions((DOCKER / "Dockerfile").read_text())
    bases = [args for name, args in instructions if name == "FROM"]
    assert all("slim" in base for base in bases)
    users = [args for name, args in instructions if name == "USER"]
    assert users and users[-1] not in ("root", "0")
    healthcheck = [args for name, args in instructions if name == "HEALTHCHECK"]
    assert len(healthcheck) == 1 and "/healthz" in healthcheck[0]
    from app.api import create_app

    assert "/healthz" in create_app(Settings(open=True, data_dir=tmp_path)).openapi()["paths"]
    exposed = [args for name, args in instructions if name == "EXPOSE"]
    assert exposed == ["8000"]


def test_copied_files_exist() -> None:
    instructions = _instructions((DOCKER / "Dockerfile").read_text())
    copies = [args.split() for name, args in instructions if name == "COPY"]
    sources = [part for args in copies if not args[0].startswith("--from") for part in args[:-1]]
    assert sources
    for source in sources:
        assert (ROOT / source).exists(), source
    ignore = (DOCKER / "Dockerfile.dockerignore").read_text().split()
    for source in sources:  # the build context keeps what is copied
        assert f"!{source.rstrip('/')}" in ignore or f"!{source.rstrip('/')}/" in ignore, source
    env = " ".join(args for name, args in instructions if name == "ENV")
    models = re.search(r"REWRITE_MODELS_DIR=(\S+)", env).group(1)
    assert any(args[-1] == models for args in copies)  # the models are where the code looks
