"""The benchmark records under ``docs/bench/``: run ``streamosr bench TARGET --json`` and keep
the result with what it was measured on, then render every record into ``docs/bench/README.md``.

    python scripts/bench_records.py run engine source estimators [--quick] [--out docs/bench]
    python scripts/bench_records.py run live --quick --bench-args "--runs 2"
    python scripts/bench_records.py run live-ros2      # streamosr bench live --ros2
    python scripts/bench_records.py render [--out docs/bench]      # offline, from the JSON files

``make bench-records`` runs it (``QUICK=1`` for the short runs, ``BENCH_TARGETS=...`` to choose);
``make bench-summary`` only renders. A record is ``<target>.json`` (``<target>.quick.json`` for
``--quick``): ``{"benchmark", "command", "quick", "generated_utc", "commit", "changed", "host",
"wall_s", "result"}``, ``result`` being exactly what ``streamosr bench TARGET --json`` printed.
Every benchmark measures its baseline in the same run; the summary shows each headline figure
beside that baseline and their ratio, never a figure alone.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "bench"

#: the baseline of ``bench source``: the faster of mcap's two readers in the same run
_FASTER_MCAP = "max:mcap_seeking_samples_per_s,mcap_stream_crc_samples_per_s"

#: records of a benchmark's variant: record name -> (benchmark, its options)
VARIANTS: dict[str, tuple[str, list[str]]] = {"live-ros2": ("live", ["--ros2"])}

#: per benchmark: what it measures, then its headline rows
#: (figure, key, baseline measured in the same run, key, ratio key or None, what the ratio is).
#: A ratio key of None computes figure / baseline. Keys are dotted paths into the result.
HEADLINES: dict[str, tuple[str, list[tuple[str, str, str, str, str | None, str]]]] = {
    "engine": ("three pass-through steps under the runner against a plain Python loop over the "
               "same messages", [
                   ("engine, samples/s", "engine_samples_per_s", "plain loop, samples/s",
                    "plain_samples_per_s", "ratio_engine_to_loop", "time, engine / loop"),
               ]),
    "source": ("`mcap-source` (alone, under the runner, with `sensor-decoder`) against the plain "
               "`mcap` readers on the same file", [
                   ("`mcap-source`, samples/s", "source_samples_per_s",
                    "the faster `mcap` reader, samples/s", _FASTER_MCAP,
                    "source_to_mcap", "speed, source / faster mcap reader"),
                   ("source + decoder, samples/s", "source_decoder_samples_per_s",
                    "the faster `mcap` reader, samples/s", _FASTER_MCAP,
                    "source_decoder_to_mcap", "speed, source + decoder / faster mcap reader"),
               ]),
    "estimators": ("the three estimators and the steady state under the runner against the "
                   "filterpy reference of the same equations", [
                       ("engine, full session projected, s", "projected_full_session_s",
                        "filterpy reference, the same, s", "reference_full_session_s",
                        "ratio_reference_to_engine", "time, reference / engine"),
                       ("indent kernel, µs/sample", "fast_kernel_us_per_sample.indent",
                        "filterpy indent, µs/sample", "reference_us_per_sample.indent",
                        "kernel_speedup.indent", "time, reference / kernel"),
                       ("engine, the indentation on 2 threads, s", "engine_s",
                        "the indentation on one thread, s", "engine_one_thread_s",
                        "ratio_one_thread_to_threads", "time, one thread / 2 threads"),
                   ]),
    "recogniser": ("one decision of the recogniser and one online-ARI update against "
                   "scikit-learn on the same stream", [
                       ("`OnlineARI` update, µs (1 000 samples)", "ari_update_us_at_1k",
                        "`adjusted_rand_score` recomputed, µs", "sklearn_ari_us_at_1k",
                        "ari_speedup_vs_sklearn", "time, sklearn / ours"),
                       ("decision p50, µs", "decision_us_p50",
                        "one `GaussianNB.predict` call, µs", "sklearn_nb_predict_us",
                        "decision_vs_sklearn_nb_predict", "time, decision / predict"),
                       ("bayes: learn_one (decide + update) p50, µs", "decision_us_p50_bayes",
                        "paper: learn_one p50, µs", "decision_us_p50",
                        "decision_bayes_vs_paper", "time, bayes / paper"),
                       ("bayes: decide only (predict_one) p50, µs", "decide_only_us_p50_bayes",
                        "paper: decide only p50, µs", "decide_only_us_p50",
                        "decide_only_bayes_vs_paper", "time, bayes / paper"),
                   ]),
    "ros2": ("`rosbag-source` decoding a 1 kHz WrenchStamped bag (MCAP, sqlite3, ROS 1) to columns against "
             "rosbags", [
        ("file -> columns, messages/s", "messages_per_s", "rosbags `deserialize_cdr`, messages/s",
         "rosbags_deserialize_messages_per_s", "ratio_to_rosbags", "speed, ours / rosbags"),
        ("file -> columns, messages/s", "messages_per_s", "rosbags `AnyReader`, messages/s",
         "rosbags_reader_messages_per_s", "ratio_to_rosbags_reader", "speed, ours / rosbags"),
        ("sqlite3 storage -> columns, messages/s", "sqlite3.messages_per_s", "MCAP storage -> columns, messages/s",
         "messages_per_s", "sqlite3.ratio_to_mcap", "time, sqlite3 / MCAP"),
        ("ROS 1 bag -> columns, messages/s", "ros1.messages_per_s", "MCAP storage -> columns, messages/s",
         "messages_per_s", "ros1.ratio_to_mcap", "time, ROS 1 / MCAP"),
    ]),
    "baselines": ("the Isolation Forest's numpy backend and the experiments' ARI against "
                  "scikit-learn", [
                      ("numpy forest fit, ms", "iforest_fit_ms", "scikit-learn fit, ms",
                       "sklearn_iforest_fit_ms", "iforest_fit_speedup", "time, sklearn / ours"),
                      ("numpy forest score, ms", "iforest_score_ms", "scikit-learn score, ms",
                       "sklearn_iforest_score_ms", "iforest_score_speedup", "time, sklearn / ours"),
                      ("`adjusted_rand`, µs", "ari_us", "scikit-learn ARI, µs", "sklearn_ari_us",
                       "ari_speedup", "time, sklearn / ours"),
                  ]),
    "simulate": ("the simulator writing a session against the plain writer of the same "
                 "messages (the I/O and compression floor)", [
                     ("simulate and write, s", "seconds", "plain writer, s",
                      "baseline_write_seconds", "ratio_to_baseline_write",
                      "time, simulator / writer"),
                 ]),
    "dataset": ("40 simulated recordings estimated as one dataset on a Dask LocalCluster of 2 "
                "worker processes (its start-up included) against the same in this process", [
                    ("`estimate DIR --jobs 2`, s", "jobs2_s", "`estimate DIR --jobs 1`, s", "jobs1_s",
                     "speedup_jobs2_over_jobs1", "time, jobs 1 / jobs 2"),
                    ("two plain processes, half the inputs each, s", "pair_s", "`estimate DIR --jobs 1`, s",
                     "jobs1_s", "machine_speedup", "time, jobs 1 / the pair (the machine's ceiling)"),
                ]),
    "live": ("robots one worker sustains at 1 kHz, and the latency of the running estimates, "
             "against a plain zenoh put through the same router", [
                 ("p99 latency, ms (largest sustained step)", "p99_ms",
                  "plain zenoh put, p99 ms", "baseline_p99_ms", "ratio_p99_to_baseline",
                  "latency, worker / put"),
                 ("p50 latency, ms (largest sustained step)", "p50_ms",
                  "plain zenoh put, p50 ms", "baseline_p50_ms", None, "latency, worker / put"),
                 ("transport floor, p99 ms", "floor.p99_ms", "worker, same step, p99 ms",
                  "floor.worker_p99_ms", None, "latency, floor / worker"),
                 ("transport floor, CPU-s per robot-s", "floor.cpu_per_robot_s",
                  "worker, same step", "floor.worker_cpu_per_robot_s",
                  "floor.floor_share_of_worker_cpu", "CPU, floor / worker"),
             ]),
    "live-ros2": ("ROS 2 robots on rmw_zenoh (a WrenchStamped and a PoseStamped per sample, 1 kHz each) "
                  "on one worker, against a plain zenoh-python subscriber of the same messages", [
                      ("worker CPU per ROS 2 robot, cores (largest sustained step)", "cpu_per_robot_core",
                       "plain subscriber, same step, cores", "plain_cpu_per_robot_core", "ratio_to_plain",
                       "CPU, worker / plain subscriber"),
                  ]),
}

#: counts and verdicts shown under a benchmark's rows (no baseline: they are the outcome)
OUTCOMES: dict[str, list[tuple[str, str]]] = {
    "live": [("robots sustained (default priority)", "robots_sustained"),
             ("robots with p99 under 10 ms (default priority, first run)", "robots_p99_under_10ms"),
             ("runs keeping 20 robots under a 10 ms p99", "runs_at_target"),
             ("runs (--runs)", "runs_total"),
             ("two workers: robots sustained", "two_workers.robots_sustained"),
             ("headline worker's nice value", "worker_nice"),
             ("host settings: robots with p99 under 10 ms", "host_settings.robots_p99_under_10ms"),
             ("host settings: nice value", "host_settings.nice"),
             ("host settings: CPU wake-up latency request, µs", "host_settings.cpu_latency_us"),
             ("CPU time stolen, % of wanted (whole run)", "machine.stolen_of_wanted_pct")],
    "live-ros2": [("ROS 2 robots sustained, lossless", "robots_sustained"),
                  ("p99 latency to the running estimates, ms", "p99_ms")],
    "dataset": [("inputs", "inputs"), ("both tables equal the single runs, byte for byte", "jobs2_equals_singles"),
                ("inputs at once with --jobs 2 (2: both workers busy throughout)", "jobs2_inputs_at_once"),
                ("--jobs 2's speed-up over the machine's ceiling (1: the scheduler costs nothing)", "dask_efficiency")],
    "source": [("acceptance: source >= 5 M samples/s", "acceptance_source_5M_per_s"),
               ("acceptance: source >= 70 % of mcap", "acceptance_source_70pct_of_mcap")],
    "estimators": [("indent kernel with the smoother at lag 20 (default), µs/sample", "indent_us_per_sample_by_lag.20"),
                   ("indent kernel without the smoother (lag 0), µs/sample", "indent_us_per_sample_by_lag.0"),
                   ("the smoother's share of the indent kernel at lag 20", "smoother_share_at_default_lag"),
                   ("engine, samples/s", "engine_samples_per_s"),
                   ("real-time factor", "real_time_factor")],
    "recogniser": [("ARI update growth, 100 k / 1 k samples", "ari_growth_ratio")],
    "baselines": [("score correlation, numpy / scikit-learn", "iforest_score_correlation")],
    "ros2": [("ROS 1 bag read into batches (not converted), messages/s", "ros1.read_only_messages_per_s")],
}


def lookup(result: dict[str, Any], key: str) -> Any:
    """The value at a dotted ``key`` of ``result`` (``max:k1,k2``: the larger), or None."""
    if key.startswith("max:"):
        values = [lookup(result, k) for k in key[4:].split(",")]
        numbers = [v for v in values if isinstance(v, int | float)]
        return max(numbers) if numbers else None
    value: Any = result
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def fmt(value: Any) -> str:
    """A figure as the table shows it: 3 significant digits, thousands grouped."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        if value == 0:
            return "0"
        if abs(value) >= 1000:
            return f"{value:,.0f}"
        return f"{value:.3g}"
    return str(value)


def record_name(target: str, quick: bool) -> str:
    return f"{target}.quick.json" if quick else f"{target}.json"


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


#: where a local change can move a figure (a change to docs/ or to this script cannot)
CODE_PATHS = ("streamosr/", "operators/", "workflows/", "simulator/", "pipelines/", "pyproject.toml",
              "requirements.lock")


def changed_files() -> list[str]:
    """Tracked files changed since the commit (the figures are the commit's only without them)."""
    out = _git("status", "--porcelain", "--untracked-files=no")
    # "XY path" per line; _git strips the output, so the first line may have lost X's blank
    return sorted(parts[1] for line in out.splitlines() if len(parts := line.split(maxsplit=1)) == 2)


def host() -> dict[str, Any]:
    """What the figures were measured on (they are only comparable within one record)."""
    info: dict[str, Any] = {"cpus": os.cpu_count(), "python": platform.python_version(),
                            "platform": platform.platform(), "nice": os.nice(0)}
    try:
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    return info


def run(target: str, *, quick: bool, out: Path, extra: list[str]) -> Path:
    """Run one benchmark with ``--json`` and write its record; returns the record's path."""
    bench, options = VARIANTS.get(target, (target, []))
    cmd = [sys.executable, "-m", "streamosr", "bench", bench, "--json", *options]
    cmd += ["--quick"] if quick else []
    cmd += extra
    shown = " ".join(["streamosr", *cmd[3:]])
    before = host()
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        sys.stderr.write(done.stderr)
        raise SystemExit(f"bench_records: `{shown}` failed with exit code {done.returncode}")
    record = {
        "benchmark": target,
        "command": shown,
        "quick": quick,
        "generated_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": _git("rev-parse", "--short", "HEAD"),
        "changed": changed_files(),
        "host": before,
        "wall_s": round(wall, 1),
        "warnings": [ln for ln in done.stderr.splitlines() if "warning" in ln],
        "result": json.loads(done.stdout),
    }
    out.mkdir(parents=True, exist_ok=True)
    path = out / record_name(target, quick)
    path.write_text(json.dumps(record, indent=1, sort_keys=False) + "\n")
    return path


def load_records(out: Path) -> list[dict[str, Any]]:
    records = []
    for path in sorted(out.glob("*.json")):
        rec = json.loads(path.read_text())
        rec["_file"] = path.name
        records.append(rec)
    order = list(HEADLINES)
    records.sort(key=lambda r: (order.index(r["benchmark"]) if r["benchmark"] in order else len(order),
                                r["benchmark"], bool(r.get("quick"))))
    return records


def rows(record: dict[str, Any]) -> list[list[str]]:
    """The summary rows of one record: figure, value, baseline, value, ratio."""
    result = record["result"]
    name = record["benchmark"]
    out: list[list[str]] = []
    if name in HEADLINES:
        for label, key, base_label, base_key, ratio_key, ratio_doc in HEADLINES[name][1]:
            value, base = lookup(result, key), lookup(result, base_key)
            if ratio_key is not None:
                ratio = lookup(result, ratio_key)
            elif isinstance(value, int | float) and isinstance(base, int | float) and base:
                ratio = value / base
            else:
                ratio = None
            ratio_txt = "–" if ratio is None else f"{fmt(ratio)} ({ratio_doc})"
            out.append([label, fmt(value), base_label, fmt(base), ratio_txt])
        for label, key in OUTCOMES.get(name, []):
            value = lookup(result, key)
            if value is not None:
                out.append([label, fmt(value), "", "", ""])
    else:  # a benchmark this script does not know: every top-level number, as it is
        for key, value in result.items():
            if isinstance(value, int | float):
                out.append([f"`{key}`", fmt(value), "", "", ""])
    return out


def render(records: list[dict[str, Any]]) -> str:
    """``docs/bench/README.md`` from the records."""
    lines = [
        "# Benchmark records",
        "",
        "Generated by `python scripts/bench_records.py render` (`make bench-summary`) from the JSON",
        "records beside this file. Do not edit by hand: `make bench-records` runs the benchmarks",
        "again (`QUICK=1` for the short runs) and rewrites the records and this page.",
        "",
        "Each benchmark measures its own baseline **in the same run**, on the same machine and the",
        "same data, and the figure that matters is the ratio: absolute times move with the machine",
        "and its load (these records come from a shared 2-core virtual machine), the ratio much",
        "less. Compare records only through their ratios, and only records of the same mode.",
        "",
    ]
    if not records:
        lines += ["No record yet: run `make bench-records`.", ""]
        return "\n".join(lines)
    lines += ["| benchmark | figure | value | baseline, same run | value | ratio |",
              "|---|---|---|---|---|---|"]
    for rec in records:
        name = rec["benchmark"] + (" (quick)" if rec.get("quick") else "")
        for i, row in enumerate(rows(rec)):
            lines.append("| " + " | ".join([f"`{name}`" if i == 0 else "", *row]) + " |")
    lines += ["", "`make bench-records` runs every benchmark but `live`. `bench live` takes the machine for",
              "minutes (`--quick` about three, in full much longer) and measures latency, so it has its",
              "own target, `make bench-record-live`, for a machine doing nothing else; on a shared",
              "machine give it `LIVE_ARGS=\"--nice 10 --cpu-latency-us off\"` (the record's command says",
              "what it ran with)."]
    if not any(r["benchmark"] == "live" and not r.get("quick") for r in records):
        lines += ["No full `live.json` record is here yet: make it with `make bench-record-live` on a",
                  "quiet host (without `QUICK=1`)."]
    lines += ["", "## What each benchmark measures", ""]
    seen = set()
    for rec in records:
        name = rec["benchmark"]
        if name in seen:
            continue
        seen.add(name)
        what = HEADLINES.get(name, ("(no description in scripts/bench_records.py)", []))[0]
        lines.append(f"- `{name}`: {what}.")
    lines += ["", "## The records", "",
              "| file | command | generated | commit | wall time | host (CPUs, load average at start, nice) |",
              "|---|---|---|---|---|---|"]
    for rec in records:
        h = rec.get("host", {})
        load = " / ".join(f"{x:g}" for x in h.get("load_average", []))
        code = [f for f in rec.get("changed", []) if f.startswith(CODE_PATHS)]
        commit = (rec.get("commit") or "?") + (" (+ local changes to the code)" if code else "")
        lines.append(f"| [{rec['_file']}]({rec['_file']}) | `{rec['command']}` | "
                     f"{rec.get('generated_utc', '?')} | {commit} | {fmt(rec.get('wall_s'))} s | "
                     f"{h.get('cpus', '?')}, {load or '?'}, {h.get('nice', '?')} |")
    notes = [(rec["_file"], w) for rec in records for w in rec.get("warnings", [])]
    if notes:
        lines += ["", "Warnings the benchmarks printed:", ""]
        lines += [f"- {f}: {w.strip()}" for f, w in notes]
    lines.append("")
    return "\n".join(lines)


def write_summary(out: Path) -> Path:
    path = out / "README.md"
    path.write_text(render(load_records(out)))
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run benchmarks with --json, write their records and the summary")
    r.add_argument("targets", nargs="+", help="benchmarks: engine, source, estimators, recogniser, ros2, "
                   "baselines, simulate, live, live-ros2")
    r.add_argument("--quick", action="store_true", help="each benchmark's --quick run")
    r.add_argument("--out", type=Path, default=DEFAULT_OUT)
    r.add_argument("--bench-args", default="", metavar="ARGS",
                   help="more options for streamosr bench, one string (e.g. \"--nice 10\")")
    s = sub.add_parser("render", help="rewrite README.md from the JSON records (offline)")
    s.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    if args.cmd == "run":
        extra = shlex.split(args.bench_args)
        for target in args.targets:
            path = run(target, quick=args.quick, out=args.out, extra=extra)
            print(f"bench_records: {path}", file=sys.stderr)
    print(f"bench_records: {write_summary(args.out)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
