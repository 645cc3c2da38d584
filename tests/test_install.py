"""A wheel built from the repository, installed in a fresh venv outside it, works from another folder.

Nothing is installed under a generic top-level name (``operators``, ``pipelines``,
``simulator``, ``workflows``): a local ``operators.py`` in the working directory shadows
nothing. Every path the code needs at run time comes from the installed package.

The fresh venv gets the wheel alone (``--no-deps``); its dependencies come from this
test environment's site-packages through a ``.pth`` line (a plain path: the editable
install's hooks there are not run), so the test needs no network and no second install.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    """(the fresh venv's bin folder, its site-packages) with the repository's wheel installed."""
    tmp = tmp_path_factory.mktemp("install")
    wheels = tmp / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "-w", str(wheels), str(ROOT)], check=True, capture_output=True, text=True, cwd=tmp)
    wheel, = wheels.glob("streamosr-*.whl")
    env_dir = tmp / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--quiet", "--no-deps",
                    str(wheel)], check=True, capture_output=True, text=True, cwd=tmp)
    (site / "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return env_dir / "bin", site


def _run(bin_dir: Path, cwd: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["STREAMOSR_NO_PROGRESS"] = "1"
    env["STREAMOSR_CACHE"] = str(cwd / "cache")
    return subprocess.run([str(bin_dir / "streamosr"), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_no_generic_top_level_package_is_installed(installed):
    _, site = installed
    tops = {p.name for p in site.iterdir()}
    assert {"operators", "pipelines", "simulator", "workflows"} & tops == set()
    assert {"streamosr", "streamosr_haptics"} <= tops
    assert (site / "streamosr_haptics" / "pipelines" / "replay.toml").is_file()  # package data


def test_the_installed_commands_work_from_another_folder(installed, tmp_path):
    bin_dir, site = installed
    (tmp_path / "operators.py").write_text("raise ImportError('a local operators.py must not be imported')\n")
    (tmp_path / "workflows").mkdir()
    (tmp_path / "workflows" / "__init__.py").write_text("raise ImportError('nor a local workflows/')\n")
    r = _run(bin_dir, tmp_path, "operators", "-v", "--json")
    assert r.returncode == 0, r.stderr
    ops = {o["name"]: o for o in json.loads(r.stdout)}
    assert "error" not in ops["sensor-decoder"] and ops["indent-estimator"]["path"].startswith(
        "streamosr_haptics.operators.")
    r = _run(bin_dir, tmp_path, "simulate", "--objects", "20", "--trials", "2", "--out", "s.mcap")
    assert r.returncode == 0, r.stderr
    r = _run(bin_dir, tmp_path, "estimate", "s.mcap", "--out", "f.csv", "--json")
    assert r.returncode == 0, r.stderr
    est = json.loads(r.stdout)
    assert est["rows"] == 40 and est["valid"] >= 36
    r = _run(bin_dir, tmp_path, "replay", "s.mcap", "--train-features", "f.csv", "--out", "r.mcap", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["mode"] == "streaming" and rep["decisions"] == est["valid"]
    assert (tmp_path / "r.mcap").is_file() and not (tmp_path / "cache").exists()


def test_the_contract_suite_runs_on_the_installed_operators(installed, tmp_path):
    # the cases are on the classes, fed from package code: nothing of the repository is needed
    bin_dir, _ = installed
    script = tmp_path / "check.py"
    script.write_text(
        "import tempfile\n"
        "from pathlib import Path\n"
        "from streamosr.operator import Source\n"
        "from streamosr.registry import available, resolve\n"
        "from streamosr.testing import check_operator\n"
        "checked, without = [], []\n"
        "for name in sorted(available()):\n"
        "    cls = resolve(name)\n"
        "    if issubclass(cls, Source):\n"
        "        continue\n"
        "    with tempfile.TemporaryDirectory() as tmp:\n"
        "        if cls.contract_case(Path(tmp)) is None:\n"
        "            without.append(name)\n"
        "            continue\n"
        "    check_operator(cls)\n"
        "    checked.append(name)\n"
        "print(' '.join(checked))\n"
        "print(' '.join(without))\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run([str(bin_dir / "python"), str(script)], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    checked, without = (set(line.split()) for line in r.stdout.split("\n")[:2])
    assert without == set()
    assert {"sensor-decoder", "tap-estimator", "indent-estimator", "slide-estimator", "steady-state",
            "ros2-haptics", "trial-finder", "novelty-gate", "online-clusterer", "mcap-sink", "zenoh-sink",
            "passthrough"} <= checked
