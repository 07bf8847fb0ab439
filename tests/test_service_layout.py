"""The library stands without the service: importing any module of ``rewrite`` imports nothing of
``app``, and the service's ``serve`` and ``worker`` commands reach ``rewrite`` only through the
``rewrite.commands`` entry point group (so ``rewrite --help`` still lists them when installed)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import rewrite

BIN = Path(sys.executable).parent

_IMPORT_ALL = """
import importlib, pkgutil, sys
import rewrite
names = [m.name for m in pkgutil.walk_packages(rewrite.__path__, "rewrite.")]
for name in names:
    importlib.import_module(name)
service = sorted(m for m in sys.modules if m == "app" or m.startswith("app."))
print(len(names), service)
"""


def test_importing_every_rewrite_module_imports_no_app_module() -> None:
    done = subprocess.run([sys.executable, "-c", _IMPORT_ALL], capture_output=True, text=True, timeout=300,
                          env={"OMP_NUM_THREADS": "1", "PATH": str(BIN)})
    assert done.returncode == 0, done.stderr
    count, service = done.stdout.split(" ", 1)
    assert int(count) > 30 and service.strip() == "[]", done.stdout


def test_no_rewrite_source_names_app() -> None:
    root = Path(rewrite.__file__).parent
    for path in root.rglob("*.py"):
        lines = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()]
        assert not [line for line in lines if line.startswith(("import app", "from app"))], path


def test_help_lists_the_service_commands_from_their_entry_points() -> None:
    from importlib.metadata import entry_points

    plugins = {entry.name: entry.value for entry in entry_points(group="rewrite.commands")}
    assert plugins == {"serve": "app.cli:register_serve", "worker": "app.cli:register_worker"}
    shown = subprocess.run([str(BIN / "rewrite"), "--help"], capture_output=True, text=True, timeout=120).stdout
    commands = [line.split()[0] for line in shown.split("commands:")[1].splitlines()[2:] if line.startswith("    ")
                and not line.startswith("     ")]
    assert {"dub", "serve", "worker", "remote"} <= set(commands), shown
    worker = subprocess.run([str(BIN / "rewrite"), "worker", "--processes", "0"], capture_output=True, text=True,
                            timeout=120)
    assert worker.returncode == 2 and worker.stderr == "rewrite: error: --processes 0: give 1 or more\n"
