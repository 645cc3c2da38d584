"""``make demo``: the main job end to end on the full simulated session.

1. Simulate the paper's session (20 objects x 25 explorations, seed 0) once and
   cache it in the user's cache folder (:mod:`streamosr.cache`; the file name carries a hash
   of the simulator's source, so a changed simulator regenerates it).
2. Replay it through ``pipelines/replay.toml`` (estimators -> steady state ->
   open-set recogniser -> monitor -> results MCAP) with the protocol
   split of repetition 0, print the summary and the online ARI curve (text plot
   and ``demo-ari.png`` in the cache folder).
3. Run the paper's 25-repetition protocol on the feature rows the replay
   extracted and print the table beside the paper's figures.

Run as ``python -m streamosr_haptics.workflows.commands.demo [--repetitions N] [--cache DIR]``.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from streamosr.cache import cache_dir, note, shown
from streamosr.errors import Interrupted, UserError

__all__ = ["default_cache_dir", "main", "simulated_session"]


def default_cache_dir() -> Path:
    """Where the simulated session and its features are cached: :func:`streamosr.cache.cache_dir`."""
    return cache_dir()


def _simulator_hash() -> str:
    # deferred: the simulator loads numba (~0.2 s); experiments.data imports this module
    import streamosr_haptics.simulator as simulator

    h = hashlib.sha256()
    for p in sorted(Path(simulator.__file__).parent.glob("*.py")):  # the installed simulator's source
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:10]


def simulated_session(cache: Path, *, objects: int = 20, trials: int = 25, seed: int = 0) -> Path:
    """The cached recording of a simulated session (simulated on first use)."""
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"session-{objects}x{trials}-seed{seed}-{_simulator_hash()}.mcap"
    if path.is_file():
        note(f"using the simulated session cached in {shown(path)}")
        return path
    tmp = path.with_name(path.name + ".tmp")
    note(f"simulating {objects} objects x {trials} explorations (seed {seed}) once, into {shown(path)}")
    cmd = [sys.executable, "-m", "streamosr", "simulate", "--out", str(tmp), "--objects",
           str(objects), "--trials", str(trials), "--seed", str(seed)]
    child = subprocess.Popen(cmd)
    try:
        returncode = child.wait()
    except (KeyboardInterrupt, Interrupted) as exc:
        child.send_signal(signal.SIGINT)  # let it stop its workers and remove its partial file
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        signum = exc.signum if isinstance(exc, Interrupted) else 2
        raise Interrupted(signum, f"while simulating the session for {path}; wrote nothing") from None
    if returncode in (130, 143):
        raise Interrupted(returncode - 128, f"while simulating the session for {path}; wrote nothing")
    if returncode != 0:
        raise SystemExit(f"[demo] simulation failed (exit code {returncode})")
    os.replace(tmp, path)
    for stale in cache.glob(f"session-{objects}x{trials}-seed{seed}-*.mcap"):
        if stale != path:  # made by an older simulator
            stale.unlink()
    return path


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m streamosr_haptics.workflows.commands.demo", description=__doc__)
    ap.add_argument("--cache", default=str(default_cache_dir()),
                    help="cache folder (default: $STREAMOSR_CACHE, else $XDG_CACHE_HOME/streamosr)")
    ap.add_argument("--objects", type=int, default=20)
    ap.add_argument("--trials", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repetitions", type=int, default=25, help="protocol repetitions (default 25)")
    args = ap.parse_args(argv)

    # deferred: replay and evaluate (~0.1 s): experiments.data imports this module without them
    from streamosr_haptics.workflows.commands.evaluate import format_report
    from streamosr_haptics.workflows.commands.evaluate import run as evaluate
    from streamosr_haptics.workflows.commands.replay import format_summary, replay, save_plot

    t0 = time.perf_counter()
    cache = Path(args.cache)
    try:
        rec = simulated_session(cache, objects=args.objects, trials=args.trials, seed=args.seed)
        t_sim = time.perf_counter() - t0
        print("[demo] replaying the recording through pipelines/replay.toml ...")
        features = cache / "demo-features.csv"
        s = replay([str(rec)], seed=args.seed, out=str(cache / "demo-results.mcap"),
                   features_out=str(features))
        png = cache / "demo-ari.png"
        save_plot(s["curve"], png, title=f"online ARI, simulated session, seed {args.seed}, "
                                         f"repetition 0")
        print()
        print(format_summary(s))
        print(f"ARI curve: {png}")
        print()
        print(f"[demo] the paper's protocol, {args.repetitions} repetitions, on the features the "
              f"replay estimated ({features}):")
        res = evaluate(str(features), repetitions=args.repetitions, known_classes=12,
                       seed=args.seed)
        print(format_report(res, excluded=False))  # the replay above listed the invalid rows
    except UserError as exc:
        print(f"streamosr: error: {exc}", file=sys.stderr)
        return 2
    total = time.perf_counter() - t0
    print(f"\n[demo] done in {total:.1f} s (simulation {t_sim:.1f} s, replay {s['wall_s']:.1f} s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
