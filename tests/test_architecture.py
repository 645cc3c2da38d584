"""The layout rules: the engine imports no haptics; pipelines hold only specs."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = ("streamosr_haptics", "operators", "pipelines", "simulator", "workflows")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module":
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                found.add(node.args[0].value.split(".")[0])
    return found


def _fresh_python(code: str) -> str:
    """What ``code`` prints in a fresh interpreter (``sys.modules`` as a new process has it)."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    return out.stdout.strip()


def test_engine_source_imports_no_haptic_package():
    offenders = {}
    for path in (ROOT / "streamosr").rglob("*.py"):
        bad = _imports(path) & set(FORBIDDEN)
        if bad:
            offenders[str(path.relative_to(ROOT))] = sorted(bad)
    assert offenders == {}


def test_importing_the_engine_loads_no_haptic_module():
    code = (
        "import sys, streamosr, streamosr.cli, streamosr.runner, streamosr.pipeline, streamosr.io.sinks;"
        "streamosr.cli.build_parser;"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r}))"
    )
    assert _fresh_python(code) == "[]"


def test_pipelines_folder_is_wiring_only():
    code_files = [p.name for p in (ROOT / "pipelines").glob("*.py") if p.name != "__init__.py"]
    assert code_files == []
    specs = list((ROOT / "pipelines").glob("*.toml"))
    assert specs, "pipelines/ must hold TOML specs"


def test_operators_import_no_file_or_socket_layer():
    offenders = {}
    for path in (ROOT / "operators").rglob("*.py"):
        mods = _imports(path)
        bad = mods & {"mcap", "zenoh", "socket", "streamosr.io"}
        tree_text = path.read_text()
        if "streamosr.io" in tree_text and "streamosr.io.payload" not in tree_text:
            bad.add("streamosr.io")
        if bad:
            offenders[str(path.relative_to(ROOT))] = sorted(bad)
    assert offenders == {}


def test_the_recogniser_loads_no_baseline_it_does_not_use():
    """A live worker imports the recogniser's operators; neither they nor the baselines package's
    ``__init__`` may import river, the SVM, the MLP or the VAE (its start-up)."""
    code = (
        "import sys;"
        "import streamosr_haptics.operators.recognition.operators;"
        "import streamosr_haptics.operators.baselines;"
        "heavy = [m for m in ('river', 'sklearn.svm', 'sklearn.neural_network', "
        "'streamosr_haptics.operators.baselines.vae', 'streamosr_haptics.operators.baselines.clustering') "
        "if m in sys.modules];"
        "print(','.join(heavy))"
    )
    assert _fresh_python(code) == ""
    # and the public names still import, on first use
    from streamosr_haptics.operators.baselines import IOKMClusterer, TinyVAE

    assert IOKMClusterer.__name__ == "IOKMClusterer" and TinyVAE.__name__ == "TinyVAE"
    import streamosr_haptics.operators.baselines as b

    with pytest.raises(AttributeError, match="has no attribute 'Nope'"):
        b.Nope  # noqa: B018


def test_the_fast_estimators_do_not_load_the_filterpy_reference():
    """The reference backend is imported when an estimator first asks for it (1.4 s of start-up)."""
    code = (
        "import sys;"
        "from streamosr_haptics.operators.estimators import IndentEstimator;"
        "IndentEstimator();"
        "print('filterpy' in sys.modules, end=' ');"
        "IndentEstimator(backend='filterpy');"
        "print('filterpy' in sys.modules)"
    )
    assert _fresh_python(code) == "False True"


#: what a plain model of the recogniser may not import: the engine's dataflow layer and operators
_OPERATOR_LAYER = ("streamosr.operator", "streamosr.message", "streamosr.runner", "streamosr.pipeline",
                   "streamosr.testing", "streamosr_haptics.operators.recognition",
                   "streamosr_haptics.workflows")


def _module_imports(path: Path) -> set[str]:
    """Every absolute module an import statement in ``path`` names (``from a.b import c``: a.b and a.b.c)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return found


def test_the_recognisers_models_import_no_operator():
    """operators/recogniser/ holds plain numpy models (fit, predict_one, learn_one, promote,
    to_state): the pipeline's operators adapt them, never the other way round."""
    offenders = {}
    for path in (ROOT / "operators" / "recogniser").rglob("*.py"):
        bad = sorted(m for m in _module_imports(path) if m.startswith(_OPERATOR_LAYER))
        if bad:
            offenders[path.name] = bad
    assert offenders == {}


def test_no_private_import_across_the_haptic_packages():
    """A package uses another's public modules only (``baselines`` and ``recogniser`` share
    ``recogniser.checks``, never a ``_private`` module of the other)."""
    offenders = {}
    for path in (ROOT / "operators").rglob("*.py"):
        own = path.relative_to(ROOT / "operators").parts[0]
        for m in _module_imports(path):
            parts = m.split(".")
            if parts[:2] == ["streamosr_haptics", "operators"] and len(parts) > 3 \
                    and parts[2] != own and any(p.startswith("_") and p != "__init__" for p in parts[3:]):
                offenders.setdefault(str(path.relative_to(ROOT)), []).append(m)
    assert offenders == {}


def _module_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module-level import graph of the modules under ``root`` (installed as ``package``)."""
    names = {package + "." + ".".join(p.relative_to(root).with_suffix("").parts).removesuffix(".__init__"): p
             for p in root.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in names.items():
        deps = set()
        for node in ast.parse(path.read_text()).body:  # module level only: what runs on import
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                # ``from pkg import submodule`` needs the submodule, not the package's other names
                mods = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in names
                        else node.module for a in node.names]
            else:
                mods = []
            deps.update(m for m in mods if m in names and m != name)
        graph[name] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of ``graph`` (one per strongly connected component of 2+ modules)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_operators_packages_have_no_import_cycle():
    assert _cycles(_module_graph(ROOT / "operators", "streamosr_haptics.operators")) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_everyday_commands_do_not_load_the_bench_package():
    """Benchmarks and host tuning (``streamosr.bench``) stay out of the product: building the CLI,
    importing every command module and ``streamosr estimate --help`` load none of it."""
    code = (
        "import contextlib, importlib, io, sys;"
        "from streamosr.cli import main;"
        "from streamosr_haptics.workflows.commands import COMMANDS, module_name;"
        "[importlib.import_module(module_name(c)) for c in COMMANDS];"
        "out = io.StringIO();"
        "with_exit = contextlib.suppress(SystemExit);\n"
        "with with_exit, contextlib.redirect_stdout(out): main(['estimate', '--help'])\n"
        "assert 'usage' in out.getvalue();"
        "print(sorted(m for m in sys.modules if m == 'streamosr.bench' or m.startswith('streamosr.bench.')))"
    )
    assert _fresh_python(code) == "[]"


# -- import cycles ------------------------------------------------------------------------------
#: the project's packages by folder: streamosr/ is the engine, the rest install as streamosr_haptics.*
_PACKAGES = {"streamosr": "streamosr", "operators": "streamosr_haptics.operators",
             "workflows": "streamosr_haptics.workflows", "simulator": "streamosr_haptics.simulator"}

def _project_modules() -> dict[str, Path]:
    mods = {}
    for folder, pkg in _PACKAGES.items():
        for path in (ROOT / folder).rglob("*.py"):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join([pkg, *parts])] = path
    return mods


def _import_graph() -> tuple[dict[str, set[str]], list[tuple[str, int, bool]]]:
    """Module -> the project modules it imports, at any depth (functions too; not under
    ``TYPE_CHECKING``), and every import statement inside a function: (module, line, has a reason).

    ``from a import b`` depends on module ``a.b`` when there is one (``a``'s ``__init__`` runs
    first, as for every submodule: a package is not counted as depending on its parent), else on ``a``.
    """
    mods = _project_modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    deferred: list[tuple[str, int, bool]] = []
    for mod, path in mods.items():
        text = path.read_text()
        lines = text.splitlines()
        tree = ast.parse(text, filename=str(path))
        import_lines = {n for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))
                        for n in range(node.lineno, node.end_lineno + 1)}
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]

        def visit(node: ast.AST, in_function: bool, mod: str = mod, lines: list[str] = lines,
                  package: str = package, import_lines: set[int] = import_lines) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                    continue
                inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
                targets: set[str] = set()
                if isinstance(child, ast.Import):
                    targets = {a.name for a in child.names}
                elif isinstance(child, ast.ImportFrom):
                    base = child.module or ""
                    if child.level:
                        up = package.split(".")[: len(package.split(".")) - child.level + 1]
                        base = ".".join(up + ([base] if base else []))
                    targets = {f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in child.names}
                hit = {t for t in targets if t in mods and t != mod}
                graph[mod] |= hit
                if hit and in_function:
                    top = child.lineno - 1  # a block of imports shares the comment above its first
                    while top in import_lines:
                        top -= 1
                    said = any("# deferred:" in x for x in lines[max(top - 1, 0): child.end_lineno])
                    deferred.append((mod, child.lineno, said))
                visit(child, inner)

        visit(tree, False)
    return graph, deferred


def test_no_import_cycle_among_the_project_modules():
    """streamosr/, operators/, simulator/ and workflows/ import each other without a cycle,
    counting the imports inside functions (a cycle a function-level import hides is one still)."""
    cycles = _cycles(_import_graph()[0])
    assert cycles == [], f"import cycles: {cycles}"


def test_every_function_level_import_of_a_project_module_says_why():
    """An import inside a function is for start-up cost (or an optional, heavy dependency) and
    says so in a ``# deferred: <reason>`` comment on its line or the line above it. No allowance
    is left: every one says why (there were 282 without a reason at main 8da855c)."""
    missing = [f"{m}:{line}" for m, line, why in _import_graph()[1] if not why]
    assert missing == []


# -- the declared pipeline is the one that runs ------------------------------------------------------
_STEP_EDIT_MUTATORS = {"update", "setdefault", "pop", "clear", "popitem"}

def _step_edits(path: Path) -> list[tuple[str, int, str]]:
    """Where ``path`` edits a spec's steps: ``X.steps[...] =`` / ``del``, ``X.settings[...] =`` / ``del``,
    ``X.settings.update(...)`` (and the other mutators), ``X.settings =``, ``X.inputs =``, ``X.operator =``;
    as (function, line, what)."""
    found: list[tuple[str, int, str]] = []

    def named(node: ast.AST, attrs: set[str]) -> bool:
        return isinstance(node, ast.Attribute) and node.attr in attrs

    class Visitor(ast.NodeVisitor):
        def __init__(self) -> None:
            self.where = ["<module>"]

        def visit_FunctionDef(self, node: ast.FunctionDef | ast.AsyncFunctionDef) -> None:
            self.where.append(node.name)
            self.generic_visit(node)
            self.where.pop()

        visit_AsyncFunctionDef = visit_FunctionDef

        def target(self, t: ast.AST, node: ast.stmt) -> None:
            if isinstance(t, (ast.Tuple, ast.List)):
                for e in t.elts:
                    self.target(e, node)
            elif (isinstance(t, ast.Subscript) and named(t.value, {"steps", "settings"})) or \
                    named(t, {"settings", "inputs", "operator"}):
                found.append((self.where[-1], node.lineno, ast.unparse(t)))

        def visit_Assign(self, node: ast.Assign) -> None:
            for t in node.targets:
                self.target(t, node)
            self.generic_visit(node)

        def visit_AugAssign(self, node: ast.AugAssign) -> None:
            self.target(node.target, node)
            self.generic_visit(node)

        def visit_AnnAssign(self, node: ast.AnnAssign) -> None:
            self.target(node.target, node)
            self.generic_visit(node)

        def visit_Delete(self, node: ast.Delete) -> None:
            for t in node.targets:
                self.target(t, node)
            self.generic_visit(node)

        def visit_Call(self, node: ast.Call) -> None:
            func = node.func
            if isinstance(func, ast.Attribute) and func.attr in _STEP_EDIT_MUTATORS and \
                    named(func.value, {"steps", "settings"}):
                found.append((self.where[-1], node.lineno, ast.unparse(func)))
            self.generic_visit(node)

    Visitor().visit(ast.parse(path.read_text()))
    return found


def test_no_workflow_module_edits_a_specs_steps():
    """Commands fill in a spec's ``[params]``; where the graph depends on the input (a bag's robots,
    a table's adapter, a live spec over recordings) they rewrite it through the Pipeline's recorded
    operations (configure, replace, insert_before, remove, expand), never by assigning into its steps."""
    edits = [f"{path.relative_to(ROOT).as_posix()}:{line} {what} (in {fn})"
             for path in sorted((ROOT / "workflows").rglob("*.py")) for fn, line, what in _step_edits(path)]
    assert edits == [], "fill in spec parameters or use Pipeline's rewrites instead of editing steps: " + "; ".join(edits)


def test_the_step_edit_finder_finds_each_kind(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("def f(p, s):\n    p.steps['a'].settings['x'] = 1\n    del p.steps['b']\n"
                    "    s.settings.update(y=2)\n    s.inputs = []\n    p.steps['c'] = s\n    q = s.settings.get('z')\n")
    assert [(fn, line) for fn, line, _ in _step_edits(path)] == [("f", 2), ("f", 3), ("f", 4), ("f", 5), ("f", 6)]
