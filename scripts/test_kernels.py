"""``make test-kernels``: the determinism-sensitive tests under every CPU / BLAS arithmetic path.

The project promises bit-identical results between two paths of one run (snapshot/restore,
resume, live against replay, the recogniser's decision paths) and a stated tolerance between
the estimators' fast path and filterpy. Those promises must not hold by luck of the CPU a test
was written on, so the tests marked ``exact`` run once per path below, each in a fresh process:

- OpenBLAS's kernel as this machine sets it, as OpenBLAS detects it (``OPENBLAS_CORETYPE``
  unset), and forced to ``Prescott``, ``Haswell``, ``Zen`` and ``SkylakeX``;
- ``OPENBLAS_NUM_THREADS=1`` and ``=2``;
- numba's kernels (the recogniser's portable ``log``/``exp``/Cholesky, the bag scanner) compiled
  for a generic x86-64 instead of this CPU (``NUMBA_CPU_NAME=generic``);
- numpy's dispatch narrowed with ``NPY_DISABLE_CPU_FEATURES``: without AVX-512, and down to its
  baseline. The names are read from the installed numpy (2.4 calls its targets ``X86_V3``,
  ``X86_V4``, ``AVX512_ICL`` ...; it ignores older names such as ``AVX512F`` with a warning, so a
  setting that did not take is an error here, never a silent pass).

Before the tests, a probe in the same environment reports the kernel OpenBLAS really runs
(threadpoolctl), numpy's active targets, and checks that ``A @ B`` agrees with an exact sum to
1e-12: a path this CPU cannot run (a kernel needing AVX-512 on a CPU without it) is reported as
not available here and not counted as passed; every other failure fails the run.

    python scripts/test_kernels.py             # every path
    python scripts/test_kernels.py --list      # the paths and what each sets
    python scripts/test_kernels.py -k Zen      # the paths whose name contains "Zen"
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the probe run in each path's environment: what that environment gives, as JSON on stdout
_PROBE = r"""
import json, warnings
with warnings.catch_warnings(record=True) as seen:
    warnings.simplefilter("always")
    import numpy as np
from numpy.lib._utils_impl import _opt_info
from threadpoolctl import threadpool_info
rng = np.random.default_rng(0)
A, B = rng.normal(size=(64, 48)), rng.normal(size=(48, 32))
ref = (A[:, :, None] * B[None]).sum(axis=1)
blas = [i for i in threadpool_info() if i.get("user_api") == "blas"]
print(json.dumps({
    "numpy_targets": _opt_info(),
    "warnings": [str(w.message) for w in seen],
    "blas": [{"kernel": i.get("architecture"), "threads": i.get("num_threads"),
              "version": i.get("version")} for i in blas],
    "matmul_ok": bool(np.allclose(A @ B, ref, rtol=1e-12, atol=1e-12)),
}))
"""


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def _numpy_targets(python: str) -> list[str]:
    out = subprocess.run([python, "-c", "from numpy._core._multiarray_umath import __cpu_dispatch__ "
                          "as d; print(' '.join(d))"], capture_output=True, text=True, check=True)
    return out.stdout.split()


def paths(python: str) -> list[tuple[str, dict[str, str | None], str]]:
    """(name, environment changes, what the CPU needs for it) of every path; ``None`` unsets."""
    targets = _numpy_targets(python)
    wide = [t for t in targets if "512" in t or t == "X86_V4"]
    out: list[tuple[str, dict[str, str | None], str]] = [
        ("as set here", {}, ""),
        ("OPENBLAS_CORETYPE unset (detected)", {"OPENBLAS_CORETYPE": None, "OPENBLAS_L2_SIZE": None}, ""),
    ]
    for core, needs in (("Prescott", ""), ("Haswell", "avx2"), ("Zen", "avx2"),
                        ("SkylakeX", "avx512f")):
        out.append((f"OPENBLAS_CORETYPE={core}", {"OPENBLAS_CORETYPE": core}, needs))
    out += [("OPENBLAS_NUM_THREADS=1", {"OPENBLAS_NUM_THREADS": "1"}, ""),
            ("OPENBLAS_NUM_THREADS=2", {"OPENBLAS_NUM_THREADS": "2"}, ""),
            ("numba for a generic x86-64 (NUMBA_CPU_NAME=generic)", {"NUMBA_CPU_NAME": "generic"}, "")]
    if wide:
        out.append((f"numpy without AVX-512 (NPY_DISABLE_CPU_FEATURES={' '.join(wide)})",
                    {"NPY_DISABLE_CPU_FEATURES": " ".join(wide)}, ""))
    if targets:
        out.append((f"numpy baseline only (NPY_DISABLE_CPU_FEATURES={' '.join(targets)})",
                    {"NPY_DISABLE_CPU_FEATURES": " ".join(targets)}, ""))
    return out


def _env(changes: dict[str, str | None]) -> dict[str, str]:
    env = dict(os.environ)
    for k, v in changes.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    return env


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--list", action="store_true", help="list the paths and exit")
    ap.add_argument("-k", dest="only", default="", help="only the paths whose name contains this")
    ap.add_argument("--jobs", default="2", help="pytest-xdist processes per path (default 2)")
    args, pytest_args = ap.parse_known_args(argv)
    python = sys.executable
    flags = _cpu_flags()
    chosen = [p for p in paths(python) if args.only in p[0]]
    if args.list:
        for name, changes, needs in chosen:
            print(f"{name}: {changes or 'nothing changed'}" + (f" (needs {needs})" if needs else ""))
        return 0
    if not chosen:
        print(f"test-kernels: no path's name contains {args.only!r}", file=sys.stderr)
        return 2
    rows, failed = [], 0
    for name, changes, needs in chosen:
        env = _env(changes)
        if needs and flags and needs not in flags:
            rows.append((name, "not available here", f"this CPU has no {needs}", ""))
            continue
        probe = subprocess.run([python, "-c", _PROBE], env=env, capture_output=True, text=True)
        if probe.returncode != 0:
            failed += 1
            rows.append((name, "FAILED", f"probe exit {probe.returncode}: "
                         f"{(probe.stderr.strip().splitlines() or [''])[-1][:200]}", ""))
            continue
        seen = json.loads(probe.stdout)
        blas = ", ".join(f"{b['kernel']} x{b['threads']}" for b in seen["blas"]) or "no BLAS seen"
        setting = "; ".join(seen["warnings"])
        if setting or not seen["matmul_ok"]:
            failed += 1
            rows.append((name, "FAILED", setting or "A @ B differs from the exact sum", blas))
            continue
        t0 = time.monotonic()
        cmd = [python, "-m", "pytest", "-m", "exact", "-q", "-p", "no:cacheprovider",
               *(["-n", args.jobs, "--dist", "loadgroup"] if args.jobs != "0" else []), *pytest_args]
        print(f"\n== {name}: OpenBLAS {blas}; numpy {seen['numpy_targets']}", flush=True)
        run = subprocess.run(cmd, env=env, cwd=ROOT)
        took = time.monotonic() - t0
        ok = run.returncode == 0
        failed += not ok
        rows.append((name, "passed" if ok else f"FAILED (pytest exit {run.returncode})",
                     f"numpy {seen['numpy_targets']}; {took:.0f} s", blas))
    print("\ntest-kernels: the exact tests under each arithmetic path")
    width = max(len(r[0]) for r in rows)
    for name, result, detail, blas in rows:
        print(f"  {name:<{width}}  {result:<18} {('OpenBLAS ' + blas + '; ') if blas else ''}{detail}")
    ran = sum(r[1] == "passed" for r in rows)
    absent = len(rows) - ran - failed
    print(f"test-kernels: {ran} of {len(rows)} paths passed, {failed} failed"
          + (f", {absent} not available on this CPU" if absent else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
