"""The 20-kill acceptance run of the live fault tests: a 4-robot live session through a router,
the worker killed with SIGKILL at ``--kills`` seeded random moments (each a random time of up to
``--life-s`` after the restarted worker serves again) and restarted within 2 s;
prints (JSON) the lost samples, duplicate and missing results (on zenoh and in each robot's
continued results MCAP) against a replay of each robot's recording. Not a test (it takes minutes): ``python scripts/fault_kills.py --kills 20 --seed 1``.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.live.fault_harness import (  # noqa: E402
    DECIDED,
    Heard,
    Robot,
    finish,
    kill,
    mcap_results,
    replayed,
    worker,
    write_recording,
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--objects", type=int, default=8, help="explorations per robot (16 s each)")
    ap.add_argument("--life-s", type=float, default=4.0,
                    help="a worker is killed a uniform random time of up to this after it serves")
    args = ap.parse_args()
    from streamosr.io.zenoh.config import listening_locators, open_session
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    rng = random.Random(args.seed)
    tmp = Path(tempfile.mkdtemp(prefix="fault-kills-"))
    train = tmp / "train.csv"
    write_features_csv(true_features(20, 5, seed=100), train)
    router = open_session(mode="router", listen=["tcp/127.0.0.1:0"], adminspace=True)
    ep = listening_locators(router)[0]
    robots = [f"fk-{i}" for i in range(4)]
    heard = Heard(ep, "fk-$*")
    state = tmp / "state"
    def start(k: int):
        return worker(ep, "fk-$*", state, str(train), "--expect-robots", "4", "--out", str(tmp / "res-{robot}.mcap"),
                      "--worker-id", f"fk-w{k}")

    def serving(k: int, limit_s: float = 60.0) -> float:
        """Seconds until worker ``k`` serves (its liveliness token is up: subscribed, dispatching)."""
        t = time.monotonic()
        while time.monotonic() - t < limit_s:
            if any(r.ok is not None for r in heard.session.liveliness().get(f"streamosr/_workers/fk-w{k}")):
                break
            time.sleep(0.05)
        return time.monotonic() - t

    w = start(0)
    rs = [Robot(ep, r, seed=10 + i, objects=args.objects) for i, r in enumerate(robots)]
    session_s = 16.0 * args.objects
    t0 = time.monotonic()
    startup, moments = [serving(0)], []
    for k in range(1, args.kills + 1):
        # a random moment of the worker's life once it serves: catching up on the caches'
        # history, mid-trial, mid-decision, mid-snapshot; then a restart within 2 s
        time.sleep(rng.uniform(0.0, args.life_s))
        moments.append(round(time.monotonic() - t0, 2))
        kill(w)
        time.sleep(rng.uniform(0.0, 2.0))
        w = start(k)
        startup.append(serving(k))
    summary = finish(w, session_s + 300)  # the robots stay up (their caches too) until the last worker is done
    for r in rs:
        r.release()
        r.join(60)
    heard.close()
    report: dict = {"kills": args.kills, "seed": args.seed, "session_s": session_s, "kill_moments_s": moments,
                    "worker_startup_s": [round(x, 2) for x in startup], "robots": {}}
    for i, r in enumerate(rs):
        write_recording(tmp / f"rec-{r.robot}.mcap", r.robot, 10 + i, r.start_ns, objects=args.objects)
        want = replayed(tmp / f"rec-{r.robot}.mcap", str(train))
        got = {t: heard.of(r.robot, t) for t in DECIDED}
        s = summary["robots"].get(r.robot, {})
        path = tmp / f"res-{r.robot}.mcap"
        written = mcap_results(path) if path.exists() else {t: [] for t in DECIDED}
        report["robots"][r.robot] = {
            "lost_messages": s.get("missing"), "gaps": s.get("gaps"),
            "duplicate": {t: sum(max(0, got[t].count(p) - 1) for p in want[t]) for t in DECIDED},
            "missing": {t: sum(1 for p in want[t] if p not in got[t]) for t in DECIDED},
            "unexpected": {t: sum(1 for p in got[t] if p not in want[t]) for t in DECIDED},
            "trials": len(want["/trial/end"]), "decisions": len(want["/decisions"]),
            # the results MCAP, continued by every restarted worker: each result once, as the replay
            "mcap_duplicate": {t: sum(max(0, written[t].count(p) - 1) for p in want[t]) for t in DECIDED},
            "mcap_missing": {t: sum(1 for p in want[t] if p not in written[t]) for t in DECIDED},
            "zenoh_equal_to_replay": all(got[t] == want[t] for t in DECIDED),
            "mcap_equal_to_replay": all(written[t] == want[t] for t in DECIDED),
        }
        r.close()
    router.close()
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
