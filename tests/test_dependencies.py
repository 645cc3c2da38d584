"""Every third-party module the code imports is a declared (and so locked) dependency.

A package that is only there because another one pulls it in can vanish with that package's next
release; the code that imports it then breaks on a fresh install. The product's packages may
import only ``[project].dependencies``; the tests and scripts may also import the ``dev`` extra.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("streamosr", "operators", "workflows", "simulator", "pipelines")
FIRST_PARTY = {"streamosr", "streamosr_haptics", "tests", "operators", "workflows", "simulator",
               "pipelines"}


def _name(requirement: str) -> str:
    """A requirement's distribution name, normalised (PEP 503)."""
    return re.sub(r"[-_.]+", "-", re.split(r"[\s<>=!~;\[(]", requirement.strip(), maxsplit=1)[0]).lower()


def _declared() -> tuple[set[str], set[str]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return ({_name(r) for r in project["dependencies"]},
            {_name(r) for r in project["optional-dependencies"]["dev"]})


def _third_party_imports(folders: tuple[str, ...]) -> dict[str, set[str]]:
    """Top-level module -> the files importing it (absolute imports, at any depth of the code)."""
    found: dict[str, set[str]] = {}
    # a module that lies in the scanned folders (an example plugin's own package) is not third-party
    local = {p.stem if p.suffix == ".py" else p.name for f in folders for p in (ROOT / f).rglob("*")
             if p.suffix == ".py" or (p / "__init__.py").exists()}
    for folder in folders:
        for path in (ROOT / folder).rglob("*.py"):
            if ".venv" in path.parts:
                continue
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module] if isinstance(node, ast.ImportFrom) and node.module
                         and node.level == 0 else [])
                for n in names:
                    top = n.split(".")[0]
                    if top not in sys.stdlib_module_names and top not in FIRST_PARTY | local:
                        found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def _undeclared(folders: tuple[str, ...], allowed: set[str]) -> dict[str, list[str]]:
    dists = packages_distributions()
    out = {}
    for module, files in _third_party_imports(folders).items():
        owners = {_name(d) for d in dists.get(module, [])}
        if not owners & allowed:
            out[f"{module} (from {sorted(owners) or 'no installed distribution'})"] = sorted(files)[:3]
    return out


def test_the_product_imports_only_declared_dependencies():
    runtime, _ = _declared()
    assert _undeclared(PRODUCT, runtime) == {}


def test_tests_and_scripts_import_only_declared_or_dev_dependencies():
    runtime, dev = _declared()
    assert _undeclared(("tests", "scripts", "examples", "docs"), runtime | dev) == {}


def test_the_check_finds_an_undeclared_import(tmp_path, monkeypatch):
    """The check itself can fail: a module importing a package that is installed only as another
    package's dependency is named."""
    pkg = tmp_path / "fake"
    pkg.mkdir()
    (pkg / "m.py").write_text("import threadpoolctl\nfrom numpy import ones\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    bad = _undeclared(("fake",), {"numpy"})
    assert list(bad) == ["threadpoolctl (from ['threadpoolctl'])"] and bad[next(iter(bad))] == ["fake/m.py"]
