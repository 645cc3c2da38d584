"""The README and the tutorial are held to what the commands do.

- every figure the README quotes is the one a command wrote under the same name (the results
  table against ``docs/results/``, the estimator accuracy against ``docs/ESTIMATOR_ACCURACY.md``,
  the tested versions against ``requirements.lock``), and it quotes no other figure;
- every command of the README's usage block and of ``docs/TUTORIAL.md`` runs, in order, in a fresh
  clone and a folder that is not the repository's root, exits 0 and prints the expected line.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TUTORIAL = ROOT / "docs" / "TUTORIAL.md"

# -- documents as data -------------------------------------------------------------------------


def section(text: str, title: str) -> str:
    """The text of the ``## title`` section."""
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert m, f"no section {title!r}"
    return m.group(1)


def blocks(text: str, lang: str) -> list[str]:
    """The fenced code blocks of ``lang`` in ``text``, in order."""
    return re.findall(rf"^```{lang}\n(.*?)^```", text, re.M | re.S)


def table(text: str) -> list[list[str]]:
    """The rows of the first Markdown table in ``text`` (header first, the separator left out)."""
    rows = [line for line in text.splitlines() if line.startswith("|")]
    cells = [[c.strip() for c in r.strip("|").split("|")] for r in rows]
    return [cells[0]] + [r for r in cells[2:]]


def commands(block: str) -> list[str]:
    """One command per line of a README block, its trailing comment removed."""
    out = []
    for line in block.splitlines():
        line = re.split(r"\s{2,}#", line)[0].strip()
        if line and not line.startswith("#"):
            out.append(line)
    return out


# -- figures -----------------------------------------------------------------------------------


def _generated_cell(name: str, row: str, column: str) -> str:
    md = (ROOT / "docs" / "results" / f"{name}.md").read_text()
    head, *rows = table(md)
    assert column in head, f"{name}.md has no column {column!r} ({head})"
    match = [r for r in rows if r[0] == row]
    assert match, f"{name}.md has no row {row!r}"
    return match[0][head.index(column)]


def _results_rows() -> list[list[str]]:
    head, *rows = table(section(README.read_text(), "Results on the simulated session"))
    assert head == ["figure", "table", "row", "column", "streamosr", "paper (real objects)"]
    return rows


def test_every_results_figure_is_the_generated_one():
    rows = _results_rows()
    assert len(rows) >= 10
    for figure, name, row, column, ours, paper in rows:
        assert _generated_cell(name, row, column) == ours, (figure, name, row, column)
        if paper != "–":  # the paper's figure, as the generated table quotes it
            assert paper in (ROOT / "docs" / "results" / f"{name}.md").read_text(), (figure, paper)


def _accuracy_sentence() -> re.Match[str]:
    text = " ".join(section(README.read_text(), "Results on the simulated session").split())
    m = re.search(r"stiffness (\S+ %), viscosity (\S+ %), restitution (\S+), friction (\S+); over all "
                  r"explorations (\S+ %) / (\S+ %) / (\S+) / (\S+)\.", text)
    assert m, "the estimator accuracy sentence"
    return m


def test_the_estimator_accuracy_is_the_generated_one():
    m = _accuracy_sentence()
    head, *rows = table((ROOT / "docs" / "ESTIMATOR_ACCURACY.md").read_text())
    worst = next(r for r in rows if r[0] == "**worst object**")
    every = next(r for r in rows if r[0] == "all explorations")
    assert [c.strip("*") for c in worst[3:7]] == list(m.groups()[:4])
    assert every[3:7] == list(m.groups()[4:])


def _lock_versions() -> dict[str, str]:
    found = re.findall(r"^([a-z0-9_.-]+)==([^\s\\]+)", (ROOT / "requirements.lock").read_text(), re.M)
    return {name.lower(): version for name, version in found}


def test_the_tested_versions_are_the_locked_ones():
    text = " ".join(README.read_text().split())
    listed = re.search(r"with hashes\): (.*?) \(a test holds this list to the lock\)", text)
    assert listed
    lock = _lock_versions()
    pairs = [p.rsplit(" ", 1) for p in listed.group(1).split(", ")]
    assert len(pairs) >= 8
    for name, version in pairs:
        assert lock.get(name.lower()) == version, (name, version, lock.get(name.lower()))


def test_the_readme_quotes_no_other_figure():
    """Every decimal figure, percentage or mean ± std of the README is one the tests above check
    (or a setting's default, a version, an address, a tolerance), never one typed from a run."""
    text = README.read_text()
    results = section(text, "Results on the simulated session")
    rows = [line for line in results.splitlines() if line.startswith("|")]  # checked, cell by cell
    text = text.replace(results, "\n".join(line for line in results.splitlines() if line not in rows))
    text = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)  # commands and examples
    text = re.sub(r"`[^`]*`", "", text)  # code spans: options, files, versions in specifiers
    text = " ".join(text.split())
    text = text.replace(_accuracy_sentence().group(0), "")
    text = re.sub(r"with hashes\): .*? \(a test holds this list to the lock\)", "", text)
    from streamosr_haptics.operators.recogniser.gate import NoveltyGate

    rate = NoveltyGate().target_novel_rate  # the primer's "about 5 %": the gate's default target
    text = text.replace(f"about {100 * rate:.0f} % of them", "")
    allowed = r"Python 3\.11|127\.0\.0\.1|\d+\.\d+\.x|0\.27\.0|1e-9"
    text = re.sub(allowed, "", text)
    figures = re.findall(r"\d+(?:\.\d+)?\s?%|\d+\.\d+|±", text)
    assert figures == [], figures


# -- commands ----------------------------------------------------------------------------------

#: one line each command of the README's usage block prints (its first words -> the line)
USAGE_EXPECT = {
    "export REPO": None,
    "mkdir -p": None,
    "streamosr simulate --out session.mcap": "session.mcap: 1500 trials, 13,500,000 samples",
    "streamosr inspect session.mcap": "trials:     1,500 (1,500 valid, 0 invalid)",
    "streamosr estimate session.mcap": "features.csv: 500 rows (487 valid, 13 invalid)",
    "streamosr split features.csv": "known.csv: 450 rows of 18 objects to train on",
    "streamosr simulate --objects 4": "today.mcap: 24 trials, 216,000 samples",
    "streamosr replay today.mcap": "decided: 8 explorations: 5 known (ceramic_mug 2, sponge 2, cork_board 1), 3 novel "
                                   "in 2 clusters, 0 rejected",
    "streamosr decisions today-results.mcap": "8 explorations: 5 known (ceramic_mug 2, sponge 2, cork_board 1), 3 "
                                              "novel in 2 clusters, 0 rejected",
    "streamosr label today-results.mcap": "today-results.mcap (results): 2 live clusters",
    "streamosr evaluate features.csv": "recognition rate (known)            95.54 ±  2.34 %",
    "streamosr run": "example: end; 1368 messages through 2 steps",
}


def _expected(cmd: str) -> str | None:
    keys = [k for k in USAGE_EXPECT if cmd.startswith(k)]
    assert keys, f"the README's usage block runs {cmd!r}: give it an expected line in USAGE_EXPECT"
    return USAGE_EXPECT[max(keys, key=len)]


def _clone(tmp: Path) -> Path:
    """A fresh clone of the repository (its committed files), else a copy of its tracked files."""
    dest = tmp / "clone"
    git = shutil.which("git")
    if git and (ROOT / ".git").exists():
        subprocess.run([git, "clone", "--quiet", "--no-hardlinks", str(ROOT), str(dest)], check=True)
    else:  # an unpacked source tree: its files without the local state
        shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(".venv*", "build", "cache", ".git", "__pycache__"))
    return dest


class Shell:
    """Commands run one after another as a user types them: ``cd`` and ``export`` carry over."""

    def __init__(self, cwd: Path, env: dict[str, str], state: Path):
        self.env, self.state = env, state
        state.mkdir(parents=True, exist_ok=True)
        (state / "cwd").write_text(str(cwd))
        (state / "env.sh").write_text("")

    def run(self, cmd: str, timeout: float = 600) -> subprocess.CompletedProcess:
        script = (f'source "{self.state}/env.sh"; cd "$(cat "{self.state}/cwd")"\n{cmd}\nrc=$?\n'
                  f'export -p > "{self.state}/env.sh"; pwd > "{self.state}/cwd"; exit $rc\n')
        return subprocess.run(["bash", "-c", script], capture_output=True, text=True, env=self.env,
                              timeout=timeout)


def _env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("STREAMOSR_")}
    env.update(HOME=str(tmp / "home"), XDG_CACHE_HOME=str(tmp / "home" / ".cache"), STREAMOSR_NO_PROGRESS="1",
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}")
    (tmp / "home").mkdir()
    return env


def _says(out: str, expected: str) -> bool:
    """Whether a line of ``out`` holds ``expected`` (``…`` stands for anything, in order)."""
    parts = [p.strip() for p in expected.split("…")]
    for line in out.splitlines():
        at = 0
        for p in parts:
            at = line.find(p, at) if p else at
            if at < 0:
                break
            at += len(p)
        else:
            return True
    return False


# slow: a fresh clone, and the README's commands on a full simulated session
@pytest.mark.slow
def test_the_usage_block_runs_as_written_in_a_fresh_clone(tmp_path):
    clone = _clone(tmp_path)
    block = blocks(section((clone / "README.md").read_text(), "Usage"), "sh")[0]
    cmds = commands(block)
    assert len(cmds) >= 10
    sh = Shell(clone, _env(tmp_path), tmp_path / "shell")
    for cmd in cmds:
        want = _expected(cmd)
        r = sh.run(cmd)
        assert r.returncode == 0, (cmd, r.stderr[-2000:])
        if want is not None:
            assert _says(r.stdout + r.stderr, want), (cmd, want, r.stdout[-3000:], r.stderr[-1000:])
    work = tmp_path / "home" / "streamosr-work"
    assert (work / "today-results.mcap").is_file() and not (clone / "features.csv").exists()


def tutorial_steps(text: str) -> list[tuple[str, list[str]]]:
    """(command, the lines it prints) for every ``sh`` block of the tutorial, in order; the lines are
    the ``text`` block right after it (none when another ``sh`` block or prose comes first)."""
    steps: list[tuple[str, list[str]]] = []
    prev_end = 0
    for m in re.finditer(r"^```(sh|text)\n(.*?)^```", text, re.M | re.S):
        kind, body = m.group(1), m.group(2)
        if kind == "sh":
            steps.append((body.strip(), []))
        elif steps and not steps[-1][1] and text[prev_end:m.start()].strip() == "":
            steps[-1][1].extend(line for line in body.splitlines() if line.strip())
        prev_end = m.end()
    return steps


# slow: a fresh clone, and the README's commands on a full simulated session
@pytest.mark.slow
def test_the_tutorial_runs_as_written_in_a_fresh_clone(tmp_path):
    clone = _clone(tmp_path)
    steps = tutorial_steps((clone / "docs" / "TUTORIAL.md").read_text())
    assert len(steps) >= 10
    scratch = tmp_path / "tutorial"
    scratch.mkdir()
    sh = Shell(scratch, _env(tmp_path), tmp_path / "shell")
    for cmd, lines in steps:
        r = sh.run(cmd)
        assert r.returncode == 0, (cmd, r.stderr[-2000:])
        for line in lines:
            assert _says(r.stdout + r.stderr, line), (cmd, line, r.stdout[-3000:], r.stderr[-1000:])
    # a bag replayed with --train-features and held-out objects: known and novel decisions printed
    replay = next(lines for cmd, lines in steps if cmd.startswith("streamosr replay day2-bag"))
    decided = next(line for line in replay if line.startswith("decided: "))
    assert re.search(r" [1-9]\d* known .* [1-9]\d* novel ", decided)
    assert not list(clone.glob("*.csv")) and (scratch / "day2-results.mcap").is_file()


@pytest.mark.parametrize("expected, out, ok", [
    ("a … b", "x a then b", True), ("a … b", "b then a", False), ("exact", "an exact line", True),
])
def test_expected_lines_match_with_ellipses(expected, out, ok):
    assert _says(out, expected) is ok
