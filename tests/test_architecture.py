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
    """The recogniser's modules share ``baselines._checks``; running the baselines package's
    ``__init__`` must not import river, the SVM, the MLP or the VAE (a live worker's start-up)."""
    code = (
        "import sys;"
        "import streamosr_haptics.operators.recognition.operators;"
        "from streamosr_haptics.operators.baselines import _checks;"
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
