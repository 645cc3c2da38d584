"""The guides in docs/ against the code: the numbers they quote, the settings tables, the sections
the code points to, the index, the guides' size and tense, and the how-tos' commands.

A number a guide quotes from the code (a default, a constant) is listed once in :data:`QUOTES`:
(guide, a pattern whose groups capture the quoted value, the code's value). A quote that drifts
from the code, or a guide rewritten so that the phrase is gone, fails here (the tests at the end of
the first part show both are caught). Settings tables (``| setting | default | meaning |`` under a
heading naming an operator) are checked against the operators' ``Param`` tables without a list.
"""

from __future__ import annotations

import ast
import math
import os
import re
import shlex
import subprocess
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from streamosr.registry import resolve

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


# -- the code's values ------------------------------------------------------------------------
def param(operator: str, setting: str) -> Any:
    """The default of ``setting`` in the ``Param`` table of a registered operator (or module:Class)."""
    return resolve(operator).params[setting].default


def constant(module: str, name: str) -> Any:
    import importlib

    return getattr(importlib.import_module(module), name)


def cli_default(command: str, dest: str) -> Any:
    """The default of an option of a ``streamosr`` command."""
    from streamosr.cli import build_parser

    return getattr(build_parser().parse_args([command]), dest)


def spec_setting(spec: str, step: str, setting: str) -> Any:
    body = tomllib.loads((ROOT / "pipelines" / spec).read_text())
    return body["steps"][step]["settings"][setting]


def assigned(path: str, name: str) -> Any:
    """The literal assigned to ``name`` in a module's source (a local of a function included):
    ``(value if true, value if false)`` for a conditional expression."""
    tree = ast.parse((ROOT / path).read_text())
    for node in ast.walk(tree):
        if not isinstance(node, ast.Assign):
            continue
        for target in node.targets:
            if isinstance(target, ast.Name) and target.id == name:
                v = node.value
                if isinstance(v, ast.IfExp):
                    return ast.literal_eval(v.body), ast.literal_eval(v.orelse)
                return ast.literal_eval(v)
            if isinstance(target, ast.Tuple) and isinstance(node.value, ast.Tuple):
                for t, v in zip(target.elts, node.value.elts):
                    if isinstance(t, ast.Name) and t.id == name:
                        return ast.literal_eval(v)
    raise LookupError(f"{path}: no assignment to {name!r}")


def signature_default(module: str, qualname: str, arg: str) -> Any:
    import inspect

    obj = constant(module, qualname)
    return inspect.signature(obj).parameters[arg].default


def ints(text: str) -> list[int]:
    return [int(x) for x in re.findall(r"-?\d+", text)]


RUNNER = "streamosr.runner"
CONJUGATE = "streamosr_haptics.operators.recogniser.conjugate"
WORKER = "streamosr_haptics.workflows.live.worker"
BENCH = "streamosr_haptics.workflows.bench.live"
FEED = "streamosr_haptics.workflows.service.rows:FeatureFeed"

#: (guide under docs/, pattern with one group per quoted value, the code's value(s)[, converter]).
#: The converter turns the captured text into the code's units (default: a float per group).
QUOTES: list[tuple[str, str, Callable[[], Any]] | tuple[str, str, Callable[[], Any], Callable[..., Any]]] = [
    # the runner's rollback checkpoint, in the live guide and in the README
    ("LIVE.md", r"checkpoint is every (\d+) batches \(`ROLLBACK_EVERY`\)", lambda: constant(RUNNER, "ROLLBACK_EVERY")),
    ("../README.md", r"last checkpoint \(taken every (\d+) batches\)", lambda: constant(RUNNER, "ROLLBACK_EVERY")),
    ("LIVE.md", r"or (\d+) messages\s+\(`ROLLBACK_MESSAGES`\)", lambda: constant(RUNNER, "ROLLBACK_MESSAGES")),
    # transport and worker
    ("LIVE.md", r"`RobotPublisher\(cache_s=\.\.\.\)`; default \*\*(\d+) s\*\*",
     lambda: constant("streamosr.io.zenoh.publisher", "CACHE_S")),
    ("LIVE.md", r"a heartbeat every ([\d.]+) s", lambda: constant("streamosr.io.zenoh.publisher", "HEARTBEAT_S")),
    ("LIVE.md", r"\(`queue_size`,\s+default (\d+) samples\)", lambda: param("zenoh-source", "queue_size")),
    ("LIVE.md", r"once when it ends, then every (\d+) s \|", lambda: constant(WORKER, "METRICS_REPEAT_S")),
    ("LIVE.md", r"once when a run ends, then every\s+(\d+) s\)", lambda: constant(WORKER, "METRICS_REPEAT_S")),
    ("LIVE.md", r"a full collection of at least (\d+) ms freezes", lambda: constant(WORKER, "GC_FREEZE_AFTER_MS")),
    ("LIVE.md", r"within (\d+) minutes at the latest\s+\(`GC_COMPACT_WITHIN_S`\)",
     lambda: constant(WORKER, "GC_COMPACT_WITHIN_S"), lambda m: float(m) * 60),
    ("LIVE.md", r"WebSocket protocol \(loopback, `127\.0\.0\.1:(\d+)` by default\)", lambda: param("foxglove-sink", "port")),
    # bench live
    ("LIVE.md", r"N ramping ([\d, ]+) \(`--quick`: ([\d, ]+)\) after a warm-up robot",
     lambda: tuple(reversed(assigned("workflows/bench/live.py", "ramp"))), lambda a, b: (ints(a), ints(b))),
    ("LIVE.md", r"`two_workers`: the ramp ([\d, ]+) \(`--quick`: ([\d, ]+)\)",
     lambda: tuple(reversed(assigned("workflows/bench/live.py", "ramp2"))), lambda a, b: (ints(a), ints(b))),
    ("LIVE.md", r"`host_settings` is the one-worker ramp ([\d, ]+)\s+\(`--quick`: ([\d, ]+)\)",
     lambda: tuple(reversed(assigned("workflows/bench/live.py", "ramp_host"))), lambda a, b: (ints(a), ints(b))),
    ("LIVE.md", r"its step of (\d+) robots \(`TARGET_ROBOTS`\)", lambda: constant(BENCH, "TARGET_ROBOTS")),
    ("LIVE.md", r"freezes what exists every ([\d.]+) s \(`GC_FREEZE_EVERY_S`", lambda: constant(WORKER, "GC_FREEZE_EVERY_S")),
    ("BAYES.md", r"`NU0_CAP` \(([\d,]+) degrees", lambda: constant(CONJUGATE, "NU0_CAP"),
     lambda a: float(a.replace(",", ""))),
    ("BAYES.md", r"at least `VAR_FLOOR` \(([\de.-]+) in scaled", lambda: constant(CONJUGATE, "VAR_FLOOR")),
    ("RECOGNISER.md", r"at\s+least `EPSILON_FLOOR` \(([\de.-]+)\)",
     lambda: constant("streamosr_haptics.operators.recogniser.bayes", "EPSILON_FLOOR")),
    ("ROS2.md", r"unsubscribed (\d+) s later \(`RETIRE_S`\)", lambda: constant("streamosr.io.rmw_zenoh.hub", "RETIRE_S")),
    ("LIVE.md", r"the thread drains every\s+(\d+) ms \(`IDLE_DRAIN_MS`\)",
     lambda: constant("streamosr.io.zenoh.hub", "IDLE_DRAIN_MS")),
    ("LIVE.md", r"never fell more than (\d+) ms behind its schedule and the\s+p99 latency is under (\d+) ms",
     lambda: (assigned("workflows/bench/live.py", "max_late_ms"), assigned("workflows/bench/live.py", "max_p99_ms"))),
    ("LIVE.md", r"worker at nice `--nice` \(default (-\d+)\)", lambda: constant(BENCH, "WORKER_NICE")),
    ("LIVE.md", r"`--cpu-latency-us` \(default (\d+)\)", lambda: constant(BENCH, "WORKER_CPU_LATENCY_US")),
    ("LIVE.md", r"(-\d+) is the value `bench live`\s+uses", lambda: constant(BENCH, "WORKER_NICE")),
    ("LIVE.md", r"starts `i × (\d+) s / N` later", lambda: constant(BENCH, "STAGGER_S")),
    # crashes and restarts
    ("LIVE_RECOVERY.md", r"`--snapshot-every-s` \(default (\d+) s\)", lambda: cli_default("live", "snapshot_every_s")),
    ("LIVE_RECOVERY.md", r"at most every ([\d.]+) s while it catches up", lambda: constant(WORKER, "CATCH_UP_SAVE_S")),
    ("LIVE_RECOVERY.md", r"asked\s+again (\d+) s later", lambda: constant("streamosr.io.zenoh.hub", "HISTORY_RETRY_S")),
    ("LIVE_RECOVERY.md", r"at most `reorder_s` \((\d+) s\)", lambda: param("zenoh-source", "reorder_s")),
    ("LIVE_RECOVERY.md", r"`silence_s` \((\d+) s in `live\.toml`\)", lambda: spec_setting("live.toml", "source", "silence_s")),
    ("LIVE_RECOVERY.md", r"after `linger_s` \(([\d.]+) s, for late data\)", lambda: param("zenoh-source", "linger_s")),
    ("LIVE_RECOVERY.md", r"With the defaults \((\d+) s cache, snapshots every (\d+) s\)",
     lambda: (constant("streamosr.io.zenoh.publisher", "CACHE_S"), cli_default("live", "snapshot_every_s"))),
    # the recogniser service
    ("RECOGNISER_SERVICE.md", r"`idle_s` \((\d+) s, `rows\.idle_s`", lambda: param(FEED, "idle_s")),
    ("RECOGNISER_SERVICE.md", r"`horizon_s` \((\d+) h, `rows\.horizon_s`\)", lambda: param(FEED, "horizon_s"),
     lambda h: float(h) * 3600),
    ("RECOGNISER_SERVICE.md", r"listens for\s+`settle_s` \((\d+) s\)",
     lambda: signature_default("streamosr_haptics.workflows.service.live", "RecogniserService", "settle_s")),
    ("RECOGNISER_SERVICE.md", r"60 % of the\s+way to the regression's prediction \(`alpha` ([\d.]+)\)",
     lambda: param("online-clusterer", "alpha")),
    # the live view
    ("FOXGLOVE.md", r"`--foxglove` alone is\s+`127\.0\.0\.1:(\d+)`", lambda: param("foxglove-sink", "port")),
    ("FOXGLOVE.md", r"up to `backlog` messages per client \((\d+)\)", lambda: param("foxglove-sink", "backlog")),
    # the recogniser
    ("RECOGNISER.md", r"`target_novel_rate = ([\d.]+)`", lambda: param("novelty-gate", "target_novel_rate")),
    ("RECOGNISER.md", r"stratified\s+(\d+)-fold cross-validation", lambda: param("novelty-gate", "cv_folds")),
    ("RECOGNISER.md", r"`lambda_mu = lambda_sigma2 = ([\d.]+)`",
     lambda: (param("online-clusterer", "lambda_mu") if param("online-clusterer", "lambda_mu")
              == param("online-clusterer", "lambda_sigma2") else None)),
    ("RECOGNISER.md", r"`tau_out` is not given in the paper\. Default \*\*(\d+)\*\*", lambda: param("online-clusterer", "tau_out")),
    ("RECOGNISER.md", r"`k0 = promotion_prior` \(default (\d+)\)", lambda: param("novelty-gate", "promotion_prior")),
    ("RECOGNISER.md", r'\(`promotion_weight = "(\w+)"`, default\)', lambda: param("novelty-gate", "promotion_weight"), str),
    ("RECOGNISER.md", r"\(`AutoPromotion`, off by default: `min_samples = (\d+)`\)",
     lambda: constant("streamosr_haptics.operators.recogniser.promotion", "AutoPromotion").params["min_samples"].default),
    ("RECOGNISER.md", r"at most `max_spread` \(default ([\d.]+)\)",
     lambda: constant("streamosr_haptics.operators.recogniser.promotion", "AutoPromotion").params["max_spread"].default),
    ("RECOGNISER.md", r"\| `epsilon` \| \(0, 1\), ([\d.]+) \|", lambda: param("novelty-gate", "epsilon")),
    ("RECOGNISER.md", r"\| `calibration_fraction` \| \(0, 1\), ([\d.]+) \|", lambda: param("novelty-gate", "calibration_fraction")),
    ("RECOGNISER.md", r'\| `threshold` \| `"(\w+)"` \(default\)', lambda: param("novelty-gate", "threshold"), str),
    ("RECOGNISER.md", r'\| `calibration` \| `"(\w+)"` \(default\)', lambda: param("novelty-gate", "calibration"), str),
    # the experiments
    ("BASELINES.md", r"N_gen (\d+), tau_update (\d+), tau_out (\d+) for ours and its variants",
     lambda: (param("online-clusterer", "n_gen"), param("online-clusterer", "tau_update"), param("online-clusterer", "tau_out"))),
    ("BASELINES.md", r"ours runs at the paper's values \(alpha ([\d.]+), beta ([\d.]+), N_gen (\d+),\s+tau_update (\d+)\)",
     lambda: tuple(param("online-clusterer", k) for k in ("alpha", "beta", "n_gen", "tau_update"))),
    ("BASELINES.md", r"so the default is the \*\*(\w+)\*\*",
     lambda: constant("streamosr_haptics.workflows.commands.experiment", "DEFAULT_TUNER"), str),
    # the estimators
    ("ESTIMATORS.md", r"\(`indent\.lag_samples`, default (\d+);", lambda: param("indent-estimator", "lag_samples")),
    ("ESTIMATORS.md", r"`accel_noise` ([\d.e-]+) against ([\d.e-]+)",
     lambda: (constant("streamosr_haptics.operators.estimators.indent", "ACCEL_NOISE")["dual"],
              constant("streamosr_haptics.operators.estimators.indent", "ACCEL_NOISE")["cascade"])),
    ("ESTIMATORS.md", r"waits for `settle_s` \(([\d.]+) s\)", lambda: param("indent-estimator", "settle_s")),
    ("ESTIMATORS.md", r"force saturated \(>= (\d+) N\)", lambda: param("indent-estimator", "saturation_force")),
    ("ESTIMATORS.md", r"a gap over (\d+) ms", lambda: param("indent-estimator", "max_gap_s"), lambda ms: float(ms) / 1000),
    ("ESTIMATORS.md", r"contact lost for more than ([\d.]+) s \(indent\) or\s+([\d.]+) s \(slide\)",
     lambda: (param("indent-estimator", "max_contact_loss_s"), param("slide-estimator", "max_contact_loss_s"))),
    ("ESTIMATORS.md", r"no contact in the last (\d+) s", lambda: param("indent-estimator", "max_final_release_s")),
    ("ESTIMATORS.md", r"approach slower than (\d+) mm/s", lambda: param("tap-estimator", "min_approach_speed"),
     lambda mm: float(mm) / 1000),
    ("ESTIMATORS.md", r"less than (\d+) s of running\s+estimate", lambda: param("steady-state", "window_s")),
    ("ESTIMATORS.md", r"under (\d+) % of the window's samples", lambda: param("steady-state", "min_coverage"),
     lambda p: float(p) / 100),
    ("ESTIMATORS.md", r"half means differ by over (\d+) %", lambda: param("steady-state", "max_drift"), lambda p: float(p) / 100),
    ("ESTIMATORS.md", r"the filter sd exceeds (\d+) % of", lambda: param("steady-state", "max_rel_sd"), lambda p: float(p) / 100),
    ("ESTIMATORS.md", r"over the last (\d+) ms of the approach", lambda: param("tap-estimator", "approach_window_s"),
     lambda ms: float(ms) / 1000),
    ("ESTIMATORS.md", r"filter over the (\d+) ms after release", lambda: param("tap-estimator", "rebound_window_s"),
     lambda ms: float(ms) / 1000),
    ("ESTIMATORS.md", r"free-space force of the last (\d+) ms before the impact \(`offset_window_s`",
     lambda: param("tap-estimator", "offset_window_s"), lambda ms: float(ms) / 1000),
    # ROS 2 input
    ("ROS2.md", r"`force_on_n` \(([\d.]+) N", lambda: param("trial-finder", "force_on_n")),
    ("ROS2.md", r"`merge_ms` \((\d+) ms\)", lambda: param("trial-finder", "merge_ms")),
    ("ROS2.md", r"`min_contact_ms` \((\d+) ms\)", lambda: param("trial-finder", "min_contact_ms")),
    ("ROS2.md", r"`tap_max_ms`\s+\((\d+) ms", lambda: param("trial-finder", "tap_max_ms")),
    ("ROS2.md", r"`slide_min_m` \((\d+) mm\)", lambda: param("trial-finder", "slide_min_m"), lambda mm: float(mm) / 1000),
    ("ROS2.md", r"`indent_min_m` \(([\d.]+) mm", lambda: param("trial-finder", "indent_min_m"), lambda mm: float(mm) / 1000),
    ("ROS2.md", r"`\[on - (\d+) ms, off \+ (\d+) ms\]` \(`tap_pre_ms`, `tap_post_ms`",
     lambda: (param("trial-finder", "tap_pre_ms"), param("trial-finder", "tap_post_ms"))),
    ("ROS2.md", r"at\s+most `batch` = (\d+) messages", lambda: param("rosbag-source", "batch")),
    ("ROS2.md", r"less `reorder_ms` \((\d+) ms", lambda: param("rmw-zenoh-source", "reorder_ms")),
    # the simulator's difficulty knobs
    ("SIMULATOR.md", r"\(`SPREAD_SCALE` = ([\d.]+), `SPREAD_HETEROGENEITY` = ([\d.]+),\s+`REGION_WEIGHT` = ([\d.]+), "
     r"`REGION_STRENGTH` = ([\d.]+)\)",
     lambda: tuple(constant("streamosr_haptics.simulator.objects", k)
                   for k in ("SPREAD_SCALE", "SPREAD_HETEROGENEITY", "REGION_WEIGHT", "REGION_STRENGTH"))),
]


def _same(quoted: Any, code: Any) -> bool:
    if isinstance(quoted, tuple | list) and isinstance(code, tuple | list):
        return len(quoted) == len(code) and all(_same(q, c) for q, c in zip(quoted, code))
    if isinstance(quoted, float) and isinstance(code, int | float) and not isinstance(code, bool):
        return math.isclose(quoted, float(code), rel_tol=1e-9, abs_tol=1e-12)
    return quoted == code


def check_quote(text: str, pattern: str, code: Any, convert: Callable[..., Any] | None = None) -> str | None:
    """None when every occurrence of ``pattern`` in ``text`` quotes ``code``; else what is wrong."""
    matches = list(re.finditer(pattern, text))
    if not matches:
        return f"phrase not found: /{pattern}/"
    for m in matches:
        groups = m.groups()
        if convert is not None:
            quoted = convert(*groups)
        else:
            quoted = tuple(float(g) for g in groups)
            quoted = quoted[0] if len(quoted) == 1 else quoted
        if not _same(quoted, code):
            return f"quotes {quoted!r} where the code has {code!r}: {m.group(0)!r}"
    return None


@pytest.mark.parametrize("entry", QUOTES, ids=[f"{q[0]}:{i}" for i, q in enumerate(QUOTES)])
def test_a_guide_quotes_the_code(entry):
    doc, pattern, code = entry[:3]
    convert = entry[3] if len(entry) > 3 else None
    text = (DOCS / doc).read_text()
    problem = check_quote(text, pattern, code(), convert)
    assert problem is None, f"docs/{doc}: {problem}"


def test_a_wrong_quote_is_caught():
    pattern = QUOTES[0][1]
    wrong = "The checkpoint is every 64 batches (`ROLLBACK_EVERY`) or 1024 messages"
    problem = check_quote(wrong, pattern, 32)
    assert problem is not None and "64" in problem and "32" in problem
    assert check_quote(wrong.replace("64", "32"), pattern, 32) is None


def test_a_phrase_gone_from_its_guide_is_caught():
    assert check_quote("no such phrase here", QUOTES[0][1], 32).startswith("phrase not found")


def test_every_occurrence_of_a_quote_is_checked():
    text = "every 32 batches (`ROLLBACK_EVERY`) ... checkpoint is every 64 batches (`ROLLBACK_EVERY`)"
    assert check_quote(text, r"every (\d+) batches \(`ROLLBACK_EVERY`\)", 32) is not None


# -- settings tables --------------------------------------------------------------------------
_HEADING = re.compile(r"^#+ .*$", re.M)
_UNITS = {"MiB": 1 << 20, "KiB": 1 << 10}


def _table_value(cell: str) -> Any:
    """A table's default cell as a value: TOML (backticks and a trailing "(...)" removed)."""
    text = re.sub(r"\s*\([^)]*\)\s*$", "", cell.strip()).replace("`", "").strip()
    if text == "required":
        return "required"
    m = re.fullmatch(r"(\d+) (MiB|KiB)", text)
    if m:
        return int(m.group(1)) * _UNITS[m.group(2)]
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return None  # a description ("the format's"): not a value to compare


def settings_tables(text: str) -> list[tuple[str, str, str, str]]:
    """(operator, setting, default cell, heading) of every ``| setting | default |`` table whose
    heading names one registered operator in backticks."""
    from streamosr.registry import available

    names = set(available())
    out = []
    headings = [(m.start(), m.group(0)) for m in _HEADING.finditer(text)]
    for m in re.finditer(r"^\| setting \| default \|.*\n\|[-| ]+\|\n((?:\|.*\|\n?)+)", text, re.M):
        heading = next((h for pos, h in reversed(headings) if pos < m.start()), "")
        ops = [n for n in re.findall(r"`([a-z0-9-]+)`", heading) if n in names]
        if len(ops) != 1:
            continue
        for row in m.group(1).splitlines():
            cells = [c.strip() for c in row.strip().strip("|").split("|")]
            setting = cells[0].strip("`")
            out.append((ops[0], setting, cells[1], heading))
    return out


def check_settings_table(text: str) -> list[str]:
    problems = []
    for op, setting, cell, heading in settings_tables(text):
        params = resolve(op).params
        if setting not in params:
            problems.append(f"{heading}: `{setting}` is not a setting of {op}")
            continue
        quoted, default = _table_value(cell), params[setting].default
        if quoted is None:
            continue
        if quoted == "required":
            ok = repr(default) == "REQUIRED"
        else:
            ok = _same(float(quoted) if isinstance(quoted, int) and isinstance(default, float) else quoted, default)
        if not ok:
            problems.append(f"{heading}: {op}.{setting} default quoted {cell!r}, the code has {default!r}")
    return problems


GUIDES = sorted(p for p in DOCS.glob("*.md") if p.name not in ("RESULTS.md",))


def test_settings_tables_quote_the_operators_defaults():
    checked = 0
    problems = []
    for path in GUIDES:
        text = path.read_text()
        checked += len(settings_tables(text))
        problems += [f"docs/{path.name}: {p}" for p in check_settings_table(text)]
    assert problems == []
    assert checked >= 15  # mcap-source, sensor-decoder, mcap-sink at least


def test_a_wrong_default_in_a_settings_table_is_caught():
    text = ("## `mcap-source`\n\n| setting | default | meaning |\n|---|---|---|\n"
            "| `chunk` | 512 | messages per chunk |\n| `on_damage` | `\"error\"` | ... |\n")
    problems = check_settings_table(text)
    assert len(problems) == 1 and "chunk" in problems[0] and "256" in problems[0]


# -- sections the code and the guides point to -------------------------------------------------
_REF = re.compile(r"(?:docs/|\.\./)?([A-Z][A-Z0-9_]*\.md)`{0,2}\)?,?[ \t]*(?:\n[ \t]*#?[ \t]*)?\(?\\?[\"“]"
                  r"([A-Z][^\"”\\\n()=]{2,60}(?:\n[ \t]*#?[ \t]*[^\"”\\\n()=]{1,60})?)\\?[\"”]")


def section_references(text: str) -> list[tuple[str, str]]:
    return [(m.group(1), re.sub(r"\s*\n\s*#?\s*", " ", m.group(2)).strip()) for m in _REF.finditer(text)]


def _headings(doc: Path) -> list[str]:
    return [re.sub(r"[`*]", "", h.lstrip("#").strip()).lower() for h in _HEADING.findall(doc.read_text())]


def _resolve_doc(name: str) -> Path | None:
    for base in (DOCS, ROOT / "recordings", DOCS / "howto"):
        if (base / name).exists():
            return base / name
    return None


def unresolved(references: list[tuple[str, str]]) -> list[str]:
    bad = []
    for doc, section in references:
        path = _resolve_doc(doc)
        if path is None:
            continue  # a document of another package or not written yet (the index test lists ours)
        want = section.replace("`", "").lower()
        if not any(h.startswith(want) for h in _headings(path)):
            bad.append(f'{doc}, "{section}"')
    return bad


def _tracked(*suffixes: str) -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    files = [ROOT / f for f in out.split() if f.endswith(suffixes)]
    files += [p for p in DOCS.rglob("*.md") if p not in files]
    return [f for f in files if f.is_file()]


def test_every_section_a_file_points_to_exists():
    bad = []
    for path in _tracked(".py", ".md", ".toml", ".json5", ".sh", ".service", ".conf"):
        if path == Path(__file__).resolve():
            continue  # its own examples of a dangling reference
        text = path.read_text(errors="replace")
        bad += [f"{path.relative_to(ROOT)} -> {r}" for r in unresolved(section_references(text))]
    assert bad == []


def test_a_dangling_section_reference_is_caught():
    text = '(docs/LIVE.md, "Garbage collection") and (docs/LIVE.md, "No such section here")'
    assert unresolved(section_references(text)) == ['LIVE.md, "No such section here"']


# -- the index, the size and the tense of the guides ----------------------------------------------
#: guides the index names that are written on another branch (they must exist once merged)
ELSEWHERE = {"TUTORIAL.md"}


def test_the_index_lists_every_guide_and_how_to():
    index = (DOCS / "README.md").read_text()
    listed = set(re.findall(r"\]\(([^)#]+)\)", index))
    every = {p.relative_to(DOCS).as_posix() for p in DOCS.glob("*.md") if p.name != "README.md"}
    every |= {p.relative_to(DOCS).as_posix() for p in (DOCS / "howto").glob("*.md")}
    assert every - listed == set()
    missing = {t for t in listed if not (DOCS / t).exists() and not t.startswith("..")} - ELSEWHERE
    assert missing == set()


@pytest.mark.parametrize("path", GUIDES + sorted((DOCS / "howto").glob("*.md")), ids=lambda p: p.name)
def test_a_guide_is_short_and_undated(path):
    lines = path.read_text().splitlines()
    assert len(lines) <= (450 if path.name == "LIVE.md" else 500)
    dated = [ln for ln in lines if re.search(r"20\d\d-\d\d-\d\d", ln)]
    assert dated == [], f"{path.name}: dates belong in generated records (docs/bench, docs/results)"
    history = [ln for ln in lines if re.search(r"\bmain at [0-9a-f]{7}|target is still not met|UTC\)", ln)]
    assert history == []


# -- the how-tos' commands --------------------------------------------------------------------
def _blocks(doc: str, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", (DOCS / doc).read_text(), re.M | re.S)


def _streamosr(args: list[str], cwd: Path, path: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(path), "STREAMOSR_NO_PROGRESS": "1"}
    return subprocess.run([sys.executable, "-m", "streamosr", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def _workspace(tmp_path: Path) -> Path:
    (tmp_path / "recordings").mkdir()
    (tmp_path / "recordings" / "sample.mcap").write_bytes((ROOT / "recordings" / "sample.mcap").read_bytes())
    return tmp_path


def test_howto_add_an_operator(tmp_path, monkeypatch):
    import json

    ws = _workspace(tmp_path)
    (ws / "census.py").write_text(_blocks("howto/add-an-operator.md", "python")[0])
    (ws / "census.toml").write_text(_blocks("howto/add-an-operator.md", "toml")[0])
    monkeypatch.syspath_prepend(str(ws))
    import importlib

    from streamosr.testing import check_operator

    check_operator(importlib.import_module("census").TopicCensus)  # the how-to's module, written above
    r = _streamosr(["run", "census.toml", "--stats"], ws, ws)
    assert r.returncode == 0, r.stderr
    rows = [json.loads(ln)["payload"] for ln in (ws / "census.jsonl").read_text().splitlines()]
    assert {row["topic"] for row in rows} == {"/haptics/force", "/haptics/position", "/haptics/command",
                                              "/haptics/trial", "/haptics/ground_truth"}
    r = _streamosr(["run", "census.toml", "--set", "census.min_messages=100"], ws, ws)
    assert r.returncode == 0, r.stderr
    assert len((ws / "census.jsonl").read_text().splitlines()) == 3  # force, position, command
    # the entry point of step 4, as `pip install -e .` would install it
    dist = ws / "census-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: census\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[streamosr.operators]\ncensus = census:TopicCensus\n")
    r = _streamosr(["operators", "--json"], ws, ws)
    assert "topic-census" in {op["name"] for op in json.loads(r.stdout)}


def test_howto_add_an_input_format(tmp_path):
    import json

    ws = tmp_path
    (ws / "csv_rows.py").write_text(_blocks("howto/add-an-input-format.md", "python")[0])
    (ws / "rows.toml").write_text(_blocks("howto/add-an-input-format.md", "toml")[0])
    (ws / "samples.csv").write_text("t_ns,force_n,pos_n\n1000000,0.1,0.0\n2000000,0.2,0.0001\n")
    r = _streamosr(["run", "rows.toml", "--stats"], ws, ws)
    assert r.returncode == 0, r.stderr
    rows = [json.loads(ln) for ln in (ws / "rows.jsonl").read_text().splitlines()]
    assert [(m["log_time"], m["payload"]["force_n"]) for m in rows] == [(1000000, 0.1), (2000000, 0.2)]
    (ws / "samples.csv").write_text("t_ns,force_n\n1000000,oops\n")
    r = _streamosr(["run", "rows.toml"], ws, ws)
    assert r.returncode == 2 and "samples.csv, line 2" in r.stderr


def test_howto_add_a_command(tmp_path):
    import json

    ws = _workspace(tmp_path)
    (ws / "topics_cmd.py").write_text(_blocks("howto/add-a-command.md", "python")[0])
    entry = tomllib.loads(_blocks("howto/add-a-command.md", "toml")[0])["project"]["entry-points"]
    dist = ws / "topics_cmd-0.1.dist-info"  # what `pip install -e .` leaves, written by hand
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: topics-cmd\nVersion: 0.1\n")
    lines = [f"{k} = {v}" for k, v in entry["streamosr.commands"].items()]
    (dist / "entry_points.txt").write_text("[streamosr.commands]\n" + "\n".join(lines) + "\n")
    r = _streamosr(["topics", "recordings/sample.mcap", "--json"], ws, ws)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["/haptics/force"] == 432
    r = _streamosr(["topics", "missing.mcap"], ws, ws)
    assert r.returncode == 2 and r.stderr.strip() == "streamosr: error: missing.mcap: no such recording"


UNITS = sorted((DOCS / "howto" / "deploy").glob("*.service"))


def _exec_start(unit: Path) -> list[str]:
    text = unit.read_text().replace("\\\n", " ")
    line = next(ln for ln in text.splitlines() if ln.startswith("ExecStart="))
    line = line.removeprefix("ExecStart=").replace("%i", "lab-a").replace("%H", "host1").replace("$$", "$")
    return shlex.split(line)


@pytest.mark.parametrize("unit", UNITS, ids=lambda p: p.name)
def test_howto_deploy_units_run_streamosr_commands_that_parse(unit):
    from streamosr.cli import build_parser

    argv = _exec_start(unit)
    assert argv[0] == "/opt/streamosr/.venv/bin/streamosr"
    args = build_parser().parse_args(argv[1:])  # exits (SystemExit) on an option that does not exist
    assert callable(args.func)
    if unit.name.startswith("streamosr-worker@"):
        assert args.robots == ["lab-a-$*"] and args.state_dir == "/var/lib/streamosr/lab-a"
    text = unit.read_text()
    assert "Nice=-10" in text and "Restart=always" in text


def test_howto_deploy_has_a_unit_for_the_router_a_worker_and_the_service_and_a_tuned_profile():
    assert {u.name for u in UNITS} == {"streamosr-router.service", "streamosr-worker@.service",
                                       "streamosr-recogniser.service"}
    tuned = (DOCS / "howto" / "deploy" / "tuned" / "streamosr-worker" / "tuned.conf").read_text()
    assert "include=latency-performance" in tuned
    # the same request as `bench live --cpu-latency-us 0`, the value bench live gives its workers
    assert re.search(r"^force_latency=(\d+)$", tuned, re.M).group(1) == str(constant(BENCH, "WORKER_CPU_LATENCY_US"))
