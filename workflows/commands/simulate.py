"""``streamosr simulate --out FILE``: a simulated HMan session as a recording.

Every object of the catalogue's first ``--objects`` is explored ``--trials``
times by tapping, indentation and sliding (paper section V.A) with
physically simulated robot dynamics, contact and sensors; the recording
follows ``recordings/FORMAT.md`` (zstd chunks, CRCs) and carries the ground
truth of every trial. Deterministic for a ``--seed``, whatever ``--jobs``.

``--truth-csv FILE`` also writes the true feature table (one row per
exploration). ``--difficulty`` measures how hard the world is for the paper's
simple baselines: it estimates the features of the session (``--out`` or a
temporary recording; or reads ``--features F.csv``), scales them as every
method does, and reports GaussianNB recognition, K-means (true K) ARI and
DBSCAN ARI under the experiments' protocol against the paper's figures
(``simulator/difficulty.py``; the calibration procedure is in
``docs/SIMULATOR.md``).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from typing import Any

from streamosr.cli import add_command, add_common, emit_json, make_progress
from streamosr.errors import Interrupted, UserError

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "simulate",
                    "simulate the HMan robot exploring household objects; write a recording", __doc__, raw=False)
    p.add_argument("--out", metavar="FILE", default=None,
                   help="recording to write (.mcap); '-' writes to standard output (a pipe)")
    p.add_argument("--objects", default="20", metavar="N", help="objects, 1..20 (default 20)")
    p.add_argument("--trials", default="25", metavar="N", help="explorations per object (default 25)")
    p.add_argument("--seed", default="0", metavar="N", help="seed, integer >= 0 (default 0)")
    p.add_argument("--jobs", default=None, metavar="N",
                   help="worker processes (default: number of CPUs); results do not depend on it")
    p.add_argument("--rate", default="1000", metavar="HZ",
                   help="sampling rate of the recording: a divisor of the 1 kHz control rate (100, 250, "
                        "500, ...) or of the 10 kHz physics rate above it (2000, 5000, 10000); default 1000")
    p.add_argument("--jitter", default="0", metavar="FRACTION",
                   help="stamp jitter, a fraction of the period in [0, 0.5): each stamp moves by up to "
                        "+-FRACTION periods (seeded); default 0")
    p.add_argument("--primitives", default="tap,indent,slide", metavar="LIST",
                   help="the primitives each exploration performs, comma-separated (default "
                        "tap,indent,slide; e.g. slide for a texture study): the others' trials are left out")
    p.add_argument("--truth-csv", metavar="FILE", default=None,
                   help="also write the true features (object,repetition,stiffness,...) as CSV")
    p.add_argument("--difficulty", action="store_true",
                   help="GaussianNB recognition, K-means and DBSCAN ARI on the session's estimated, scaled "
                        "features (the paper's protocol, 25 repetitions)")
    p.add_argument("--features", metavar="F.csv", default=None,
                   help="with --difficulty: use this features CSV (streamosr estimate) instead of simulating")
    add_common(p)
    p.set_defaults(func=run)


def _int(name: str, value: Any, low: int, high: int | None = None) -> int:
    try:
        n = int(str(value), 10)
    except ValueError:
        n = None
    if n is None or n < low or (high is not None and n > high):
        rng = f"in [{low}, {high}]" if high is not None else f">= {low}"
        raise UserError(f"--{name} must be an integer {rng}; got {value!r}")
    return n


def run(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.simulator.objects import CATALOGUE

    objects = _int("objects", args.objects, 1, len(CATALOGUE))
    trials = _int("trials", args.trials, 1)
    seed = _int("seed", args.seed, 0)
    jobs = _int("jobs", args.jobs, 1) if args.jobs is not None else (os.cpu_count() or 1)
    rate = _int("rate", args.rate, 1)
    try:
        # deferred: the CLI imports every command module to build its parser
        from streamosr_haptics.simulator.session import sampling

        sampling(rate)
    except ValueError as exc:
        raise UserError(f"--rate: {exc}".replace("rate_hz must", "the rate must")) from None
    try:
        jitter = float(args.jitter)
    except ValueError:
        jitter = math.nan
    if not 0.0 <= jitter < 0.5:
        raise UserError(f"--jitter must be a fraction of the period in [0, 0.5); got {args.jitter!r}")
    prims = tuple(p.strip() for p in str(args.primitives).split(",") if p.strip())
    if not prims or any(p not in ("tap", "indent", "slide") for p in prims) or len(set(prims)) != len(prims):
        raise UserError(f"--primitives must be distinct ones of tap, indent, slide (comma-separated); "
                        f"got {args.primitives!r}")
    if len(prims) < 3 and args.difficulty:
        raise UserError("--difficulty measures the full session; leave --primitives out")
    if (rate != 1000 or jitter) and (args.truth_csv is not None or args.difficulty):
        raise UserError("--rate and --jitter change the recording only; --truth-csv and --difficulty "
                        "describe the 1 kHz session")
    if args.out is None and args.truth_csv is None and not args.difficulty:
        raise UserError("give --out FILE (the recording to write), --truth-csv FILE or --difficulty")
    if args.features is not None and not args.difficulty:
        raise UserError("--features is used by --difficulty; add --difficulty")
    if args.features is not None and not os.path.isfile(args.features):
        raise UserError(f"--features {args.features!r}: no such file")
    if args.difficulty and args.features is None and (objects < 14 or trials < 4):
        raise UserError(f"--difficulty needs >= 14 objects (12 known, 2 novel) and >= 4 trials; "
                        f"got {objects} and {trials}")
    to_stdout = args.out == "-"
    if to_stdout and sys.stdout.isatty():
        raise UserError("--out - writes binary MCAP to standard output; redirect it to a file or a pipe")
    if to_stdout and (args.json or args.difficulty):
        raise UserError("--out - uses standard output for the recording; --json and --difficulty need it too")
    for opt, path in (("--out", args.out), ("--truth-csv", args.truth_csv)):
        if path is not None and not (opt == "--out" and to_stdout):
            parent = os.path.dirname(os.path.abspath(path))
            if os.path.isdir(path):
                raise UserError(f"{opt} {path!r} is a directory; expected a file path")
            if not os.path.isdir(parent):
                raise UserError(f"{opt} {path!r}: directory {parent!r} does not exist")
    result: dict[str, Any] = {}
    if args.truth_csv is not None:
        # deferred: the CLI imports every command module to build its parser
        from streamosr_haptics.simulator.truth import true_features, write_features_csv

        rows = true_features(objects=objects, trials=trials, seed=seed, jobs=jobs)
        write_features_csv(rows, args.truth_csv)
        result["truth_csv"] = args.truth_csv
        if not args.json and args.truth_csv != "-":
            print(f"{args.truth_csv}: the true features of {len(rows)} explorations ({objects} objects x {trials}, "
                  f"seed {seed})", file=sys.stderr if to_stdout else sys.stdout)
    if args.out is not None:
        result.update(_write(args.out, objects, trials, seed, jobs, quiet=args.json, to_stdout=to_stdout,
                             rate_hz=rate, jitter=jitter, primitives=prims))
    if args.difficulty:
        result["difficulty"] = _difficulty(args, objects, trials, seed, jobs)
    if args.json:
        emit_json(result)
    sys.stdout.flush()
    return 0


def _write(out: str, objects: int, trials: int, seed: int, jobs: int, *, quiet: bool,
           to_stdout: bool = False, rate_hz: int = 1000, jitter: float = 0.0,
           primitives: tuple[str, ...] = ("tap", "indent", "slide")) -> dict[str, Any]:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.simulator.session import session_plan
    from streamosr_haptics.simulator.writer import write_session

    total = len(session_plan(objects, trials, seed, primitives=primitives))
    done = [0]
    got: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        # a flag, checked after every trial: an exception raised here could land inside os.fork's
        # at-fork hooks while the pool starts its workers, where Python ignores it (the stop lost)
        got.append(signum)

    def advance(n: int, _total: int) -> None:
        done[0] = n
        bar.update(n)
        if got:
            raise Interrupted(got[0])

    import signal

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with make_progress("simulate", total, unit="trials", quiet=quiet) as bar:
            stats = write_session(out, objects, trials, seed, jobs=jobs, progress=advance, rate_hz=rate_hz,
                                  jitter=jitter, primitives=primitives)
    except (KeyboardInterrupt, Interrupted) as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else 2
        wrote = ("the recording was streamed to standard output, cut short" if to_stdout else
                 f"wrote nothing ({out} is written whole or not at all)")
        raise Interrupted(signum, f"after {done[0]:,} of {total:,} trials simulated; {wrote}") from None
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    if got:  # the signal came after the last trial: the file is whole, but the user asked to stop
        raise Interrupted(got[0], f"after all {total:,} trials; wrote {stats['path']} (complete)")
    if not quiet:
        where = "<stdout>" if to_stdout else stats["path"]
        print(f"{where}: {stats['trials']} trials, {stats['samples']:,} samples, "
              f"{stats['bytes'] / 1e6:.1f} MB ({stats['bytes_per_sample']:.1f} bytes/sample) "
              f"in {stats['seconds']:.1f} s", file=sys.stderr if to_stdout else sys.stdout)
    return stats


def _difficulty(args: argparse.Namespace, objects: int, trials: int, seed: int, jobs: int) -> dict[str, Any]:
    """The baselines' figures on estimated, scaled features (simulating and estimating when needed)."""
    import csv
    import tempfile

    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.simulator.difficulty import (
        PAPER,
        baseline_difficulty,
        features_from_rows,
        within_bands,
    )
    from streamosr_haptics.workflows.commands.estimate import estimate

    with tempfile.TemporaryDirectory(prefix="streamosr-difficulty-") as tmp:
        features = args.features
        if features is None:
            rec = args.out if args.out not in (None, "-") else os.path.join(tmp, "session.mcap")
            if rec != args.out:
                _write(rec, objects, trials, seed, jobs, quiet=True)
            features = os.path.join(tmp, "features.csv")
            with contextlib.redirect_stdout(sys.stderr):
                estimate([rec], features, quiet=True)
        with open(features, newline="") as f:
            rows = list(csv.DictReader(f))
    try:
        X, labels = features_from_rows(rows)
        d = baseline_difficulty(X, labels, seed=0)
    except (KeyError, ValueError) as exc:
        raise UserError(f"--difficulty: {features if args.features else 'the estimated features'}: {exc}") from None
    bands = within_bands(d)
    out = {k: {"mean": d[k]["mean"], "std": d[k]["std"], "paper": PAPER[k][0], "band": PAPER[k][1],
               "within": bands[k]} for k in PAPER}
    out["protocol"] = {**d["protocol"], "features": args.features or "estimated from the simulated session"}
    out["protocol"].pop("dbscan_configs", None)
    if not args.json:
        names = {"gnb_recognition": "GaussianNB recognition", "kmeans_ari": "K-means (true K) ARI",
                 "dbscan_ari": "DBSCAN ARI"}
        print(f"difficulty on estimated, scaled features ({d['protocol']['rows']} rows, "
              f"{d['protocol']['objects']} objects, 12 known, 25 repetitions):")
        for k, name in names.items():
            scale = 100.0 if k == "gnb_recognition" else 1.0
            unit = " %" if k == "gnb_recognition" else ""
            print(f"  {name}: {scale * out[k]['mean']:.3g}{unit} +- {scale * out[k]['std']:.2g} "
                  f"(paper {scale * PAPER[k][0]:.3g}{unit} +- {scale * PAPER[k][1]:.2g}: "
                  f"{'within' if bands[k] else 'OUTSIDE'})")
    return out
