"""Import rules of design.md section 2, checked on the source with ``ast``.

- agents never imports world (nor deploy, recording): an agent knows only its keys;
- world never imports agents (nor deploy, recording);
- protocol imports no other package of the project;
- formations (the public API) only re-exports: no package of the project imports it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROJECT_PACKAGES = {"protocol", "agents", "world", "recording", "deploy", "formations"}
FORBIDDEN: dict[str, set[str]] = {
    "agents": {"world", "deploy", "recording", "formations"},
    "world": {"agents", "deploy", "recording", "formations"},
    "protocol": {"agents", "world", "recording", "deploy", "formations"},
    "recording": {"formations"},
    "deploy": {"formations"},
}
DYNAMIC_IMPORTERS = {"import_module", "__import__"}


def imported_top_level(source: str, package: tuple[str, ...]) -> set[str]:
    """Top-level names of every module ``source`` imports (anywhere in it, TYPE_CHECKING blocks too).

    ``package`` is the importing module's package path (("agents",) for agents/x.py), used
    to resolve relative imports; ``importlib.import_module("x")`` and ``__import__("x")``
    with a literal name count too.
    """
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                if node.module:
                    found.add(node.module.split(".")[0])
            else:
                base = list(package[: len(package) - (node.level - 1)]) if node.level - 1 <= len(package) else []
                parts = base + (node.module.split(".") if node.module else [])
                found.add(parts[0] if parts else "")
        elif isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
            if (
                name in DYNAMIC_IMPORTERS
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and isinstance(node.args[0].value, str)
            ):
                found.add(node.args[0].value.split(".")[0])
    return found


def violations(package: str, files: dict[str, str]) -> list[str]:
    """``path: imports name`` for each forbidden import of ``package`` in ``files`` (path -> source)."""
    found = []
    for path, source in sorted(files.items()):
        parts = tuple(Path(path).parts[:-1])
        for name in sorted(imported_top_level(source, parts) & FORBIDDEN[package]):
            found.append(f"{path}: imports {name}")
    return found


def _sources(package: str) -> dict[str, str]:
    files = sorted((ROOT / package).rglob("*.py"))
    return {str(f.relative_to(ROOT)): f.read_text(encoding="utf-8") for f in files}


# --- self-checks: the scanner finds imports, so the rules can fail -----------------

SYNTHETIC = """
import os, numpy as np
import world.arena
from deploy.cli import main
from typing import TYPE_CHECKING
if TYPE_CHECKING:
    from recording import metrics
from . import sibling
from .dynamics import wrap
from .. import up_one

def later():
    import agents.controller as c
    importlib.import_module("protocol.codec")
    return __import__("scipy")
"""


def test_scanner_finds_every_kind_of_import() -> None:
    found = imported_top_level(SYNTHETIC, ("agents", "sub"))
    # relative imports resolve inside the importing package: '.' -> agents, '..' -> agents
    assert found == {"os", "numpy", "world", "deploy", "typing", "recording", "agents", "protocol", "scipy"}


def test_scanner_resolves_relative_imports() -> None:
    assert imported_top_level("from . import x", ("world",)) == {"world"}
    assert imported_top_level("from .physics import step", ("world",)) == {"world"}
    assert imported_top_level("from ..agents import x", ("world", "sub")) == {"world"}


def test_rules_flag_a_violation() -> None:
    bad = {"agents/spy.py": "from world.arena import Arena\nimport protocol\n"}
    assert violations("agents", bad) == ["agents/spy.py: imports world"]
    assert violations("world", {"world/x.py": "import agents.dynamics"}) == ["world/x.py: imports agents"]
    assert violations("protocol", {"protocol/x.py": "from deploy import cli"}) == ["protocol/x.py: imports deploy"]
    assert violations("protocol", {"protocol/x.py": "import msgspec, zenoh"}) == []


# --- the real tree ------------------------------------------------------------------------


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_import_rules_hold(package: str) -> None:
    files = _sources(package)
    assert f"{package}/__init__.py" in files, f"no sources found for {package}"
    assert len(files) >= 2
    assert violations(package, files) == []


def test_protocol_imports_no_project_package_but_itself() -> None:
    files = _sources("protocol")
    for path, source in files.items():
        others = imported_top_level(source, tuple(Path(path).parts[:-1])) & (PROJECT_PACKAGES - {"protocol"})
        assert not others, f"{path} imports {sorted(others)}"


def test_scanner_sees_real_imports() -> None:
    # agents and world do use protocol: the scan of the real tree is not vacuous
    agents = set().union(*(imported_top_level(s, ("agents",)) for s in _sources("agents").values()))
    world = set().union(*(imported_top_level(s, ("world",)) for s in _sources("world").values()))
    assert {"protocol", "agents", "numpy"} <= agents
    assert {"protocol", "world"} <= world


def private_imports(source: str) -> list[str]:
    """``module.name`` for each private name (``_x``) imported from a project module."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if (
            isinstance(node, ast.ImportFrom)
            and node.level == 0
            and node.module
            and node.module.split(".")[0] in PROJECT_PACKAGES
        ):
            found += [f"{node.module}.{a.name}" for a in node.names if a.name.startswith("_")]
    return found


def test_the_scanner_finds_private_imports() -> None:
    assert private_imports("from world.raycast import _circle_t, cast\nfrom os import _exit") == [
        "world.raycast._circle_t"
    ]


@pytest.mark.parametrize("package", sorted(PROJECT_PACKAGES))
def test_no_module_imports_another_ones_private_names(package: str) -> None:
    bad = {path: names for path, source in _sources(package).items() if (names := private_imports(source))}
    assert bad == {}
