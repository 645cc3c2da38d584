"""A simulated session written twice: as a recording (MCAP) and as one CSV file per trial."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from streamosr_haptics.simulator.session import session_id, session_plan, simulate_trial
from streamosr_haptics.simulator.writer import write_session

#: the table profile of the files :func:`write_tables` writes in SI units (names: OBJECT_PRIMITIVE_REP.csv)
PROFILE_SI = """
[table]
time = { column = "t_ns", unit = "ns" }

[force]
normal = { column = "fz", unit = "N" }
tangential = { column = "fx", unit = "N" }

[position]
normal = { column = "z", unit = "m" }
tangential = { column = "x", unit = "m" }

[trials]
per = "file"
session = "SESSION"
pattern = '^(?P<object>.+)_(?P<primitive>tap|indent|slide)_(?P<repetition>\\d+)\\.csv$'
"""

#: the same files in mN, mm and ms
PROFILE_UNITS = (PROFILE_SI.replace('"t_ns", unit = "ns"', '"t_ms", unit = "ms"')
                 .replace('unit = "N"', 'unit = "mN"').replace('unit = "m"', 'unit = "mm"'))


def write_recording(path: Path, objects: int, trials: int, seed: int = 0) -> Path:
    write_session(path, objects=objects, trials=trials, seed=seed)
    return path


def _fmt_ms(t: np.ndarray) -> np.ndarray:
    """Integer nanoseconds as exact decimal milliseconds."""
    return np.char.add(np.char.add((t // 1_000_000).astype(str), "."),
                       np.char.zfill((t % 1_000_000).astype(str), 6))


def write_tables(folder: Path, objects: int, trials: int, seed: int = 0, *, units: bool = False) -> Path:
    """Every trial of the session :func:`write_recording` writes as ``OBJECT_PRIMITIVE_REP.csv``
    (the values as the recording holds them: float32), in SI units or (``units``) mN, mm, ms."""
    folder.mkdir(parents=True, exist_ok=True)
    for plan in session_plan(objects, trials, seed):
        tr = simulate_trial(plan.obj_index, plan.primitive, plan.repetition, seed=seed, t0_ns=plan.start_ns)
        t = tr["t_ns"]
        k = 1000.0 if units else 1.0
        vals = [np.asarray(tr[c], np.float32).astype(np.float64) * k for c in ("force_n", "force_t", "pos_n", "pos_t")]
        text = [np.char.mod("%.9g", v) for v in vals]
        time = _fmt_ms(t) if units else t.astype(str)
        rows = np.stack([time, *text], axis=1)
        head = ("t_ms" if units else "t_ns") + ",fz,fx,z,x"
        path = folder / f"{plan.object}_{plan.primitive}_{plan.repetition}.csv"
        with open(path, "w") as f:
            f.write(head + "\n")
            f.write("\n".join(",".join(r) for r in rows.tolist()))
            f.write("\n")
    return folder


def profile_text(seed: int = 0, *, units: bool = False) -> str:
    return (PROFILE_UNITS if units else PROFILE_SI).replace("SESSION", session_id(seed))
