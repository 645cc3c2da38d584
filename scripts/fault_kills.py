"""The 20-kill acceptance run of the live fault tests: a 4-robot live session through a router,
the worker killed with SIGKILL at ``--kills`` seeded random moments and restarted within 2 s;
prints (JSON) the lost samples, duplicate and missing results against a replay of each robot's
recording. Not a test (it takes minutes): ``python scripts/fault_kills.py --kills 20 --seed 1``.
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
    replayed,
    worker,
    write_recording,
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--objects", type=int, default=4, help="explorations per robot (16 s each)")
    args = ap.parse_args()
    from streamosr.io.zenoh_config import listening_locators, open_session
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
    w = worker(ep, "fk-$*", state, str(train), "--expect-robots", "4", "--out", str(tmp / "res-{robot}.mcap"))
    rs = [Robot(ep, r, seed=10 + i, objects=args.objects) for i, r in enumerate(robots)]
    session_s = 16.0 * args.objects
    moments = sorted(rng.uniform(2.0, session_s - 2.0) for _ in range(args.kills))
    t0 = time.monotonic()
    for at in moments:
        time.sleep(max(0.0, at - (time.monotonic() - t0)))
        kill(w)
        time.sleep(rng.uniform(0.0, 2.0))
        w = worker(ep, "fk-$*", state, str(train), "--expect-robots", "4", "--out", str(tmp / "res-{robot}.mcap"))
    summary = finish(w, session_s + 300)  # the robots stay up (their caches too) until the last worker is done
    for r in rs:
        r.release()
        r.join(60)
    heard.close()
    report: dict = {"kills": args.kills, "seed": args.seed, "robots": {}}
    for i, r in enumerate(rs):
        write_recording(tmp / f"rec-{r.robot}.mcap", r.robot, 10 + i, r.start_ns, objects=args.objects)
        want = replayed(tmp / f"rec-{r.robot}.mcap", str(train))
        got = {t: heard.of(r.robot, t) for t in DECIDED}
        s = summary["robots"].get(r.robot, {})
        report["robots"][r.robot] = {
            "lost_messages": s.get("missing"), "gaps": s.get("gaps"),
            "duplicate": {t: sum(max(0, got[t].count(p) - 1) for p in want[t]) for t in DECIDED},
            "missing": {t: sum(1 for p in want[t] if p not in got[t]) for t in DECIDED},
            "unexpected": {t: sum(1 for p in got[t] if p not in want[t]) for t in DECIDED},
            "trials": len(want["/trial/end"]), "decisions": len(want["/decisions"]),
        }
        r.close()
    router.close()
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
