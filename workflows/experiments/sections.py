"""Experiments beyond the paper that ``streamosr experiment`` runs as separate sections.

Each section module (``streamosr_haptics.workflows.experiments.<module>``) provides

- ``TITLE``: its heading;
- ``run(X, labels, *, repetitions, seed, quick, jobs) -> dict`` with ``"aggregate"``,
  ``"per_repetition"`` and ``"setup"``;
- ``markdown(result) -> str`` (the table and the computed comments) and
  ``figure(result, path)`` (a PNG).

:func:`write_section` writes NAME.md / NAME.png / NAME.json; :func:`append_sections`
adds the sections to the report ``experiment all`` wrote, after its own content,
so the report's generator does not need to know them.
"""

from __future__ import annotations

import importlib
import json
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from streamosr.cli import emit_json, json_safe
from streamosr.errors import UserError

__all__ = ["SECTIONS", "append_sections", "map_splits", "pyplot", "run_section", "save_figure",
           "with_notes", "write_section"]

#: experiment name -> module under streamosr_haptics.workflows.experiments
SECTIONS: dict[str, str] = {"promotion": "promotion", "conformal": "conformal",
                            "robustness": "robustness"}


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str, title: str) -> None:
    import matplotlib.pyplot as plt

    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def with_notes(lines: list[str], notes: list[str]) -> str:
    """A markdown table's lines, then the notes as a bullet list."""
    return "\n".join(lines) + "\n\n" + "".join(f"- {n}\n" for n in notes)


def _module(name: str) -> Any:
    return importlib.import_module(f"streamosr_haptics.workflows.experiments.{SECTIONS[name]}")


def map_splits(fn: Callable[..., dict[str, Any]], items: Iterable[Any], jobs: int,
               **kwargs: Any) -> list[dict[str, Any]]:
    """``[fn(item, **kwargs) for item in items]``, in ``jobs`` processes when > 1 (same results:
    every item is seeded by itself; one BLAS thread per process)."""
    from threadpoolctl import threadpool_limits

    items = list(items)
    if jobs <= 1 or len(items) <= 1:
        with threadpool_limits(1):
            return [fn(it, **kwargs) for it in items]
    import multiprocessing as mp

    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
        return list(pool.map(_call, [(fn, it, kwargs) for it in items]))


def _call(job: tuple[Callable[..., dict[str, Any]], Any, dict[str, Any]]) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    fn, item, kwargs = job
    with threadpool_limits(1):
        return fn(item, **kwargs)


def run_section(name: str, X: Any, labels: Any, **kwargs: Any) -> dict[str, Any]:
    """Run section ``name`` (``kwargs``: repetitions, seed, quick, jobs)."""
    return _module(name).run(X, labels, **kwargs)


def write_section(name: str, result: dict[str, Any], out: Path, setup: dict[str, Any]) -> str:
    """Write NAME.md / .png / .json into ``out``; returns the markdown."""
    mod = _module(name)
    out.mkdir(parents=True, exist_ok=True)
    md = (f"## {mod.TITLE}\n\nFeatures: {setup['features']}; {setup['rows_used']} rows, "
          f"{setup['classes']} classes.\n\n{mod.markdown(result)}\n\n![{name}]({name}.png)\n")
    (out / f"{name}.md").write_text(md)
    mod.figure(result, str(out / f"{name}.png"))
    with open(out / f"{name}.json", "w") as f:
        json.dump(json_safe({"experiment": name, "setup": setup, **result}), f, indent=1)
    return md


def append_sections(report: Path, texts: dict[str, str], out: Path) -> None:
    """Append the sections' markdown to ``report`` (figure links made relative to it)."""
    rel = os.path.relpath(out, report.parent)
    parts = [report.read_text().rstrip("\n"), ""]
    for name, md in texts.items():
        md = md.replace(f"]({name}.png)", f"]({rel}/{name}.png)")
        parts += ["\n".join(line for line in md.splitlines() if not line.startswith("Features: "))
                  .replace("\n\n\n", "\n\n"), ""]
    report.write_text("\n".join(parts))


def _setup(feats: Any, reps: int, args: Any, wall_s: float) -> dict[str, Any]:
    import numpy as np

    return {"features": feats.source, "features_kind": feats.kind, "rows_used": len(feats.table),
            "rows_total": feats.rows_total, "classes": len(np.unique(feats.table.labels)),
            "repetitions": reps, "seed": args.seed, "quick": args.quick, "jobs": args.jobs,
            "wall_s": wall_s}


def _run_one(name: str, feats: Any, args: Any, reps: int) -> tuple[dict[str, Any], dict[str, Any]]:
    import time

    t0 = time.perf_counter()
    res = run_section(name, feats.table.X, feats.table.labels, repetitions=reps, seed=args.seed,
                      quick=args.quick, jobs=args.jobs)
    return res, _setup(feats, reps, args, time.perf_counter() - t0)


def command(name: str, args: Any, reps: int) -> int:
    """``streamosr experiment NAME`` for a section: run, write NAME.md/.png/.json, print."""
    import sys

    # deferred: experiments.data loads scipy (~0.17 s); the CLI's parser imports this module
    from streamosr_haptics.workflows.experiments.data import load_features

    if reps < 1:
        raise UserError(f"--repetitions must be >= 1; got {reps}")
    if args.jobs < 1:
        raise UserError(f"--jobs must be >= 1; got {args.jobs}")
    feats = load_features(args.features, quiet=args.json)
    res, setup = _run_one(name, feats, args, reps)
    out = Path(args.out)
    md = write_section(name, res, out, setup)
    if args.json:
        emit_json({name: {"aggregate": res["aggregate"]}, "setup": {**setup, **res["setup"]}})
    else:
        print(md)
        print(f"wrote {name}.md/.png/.json to {out} ({setup['wall_s']:.0f} s)", file=sys.stderr)
    return 0


def run_all(args: Any, reps: int, setup: dict[str, Any], out: Path) -> dict[str, str]:
    """Every section, for ``experiment all``: their markdown by name."""
    # deferred: experiments.data loads scipy (~0.17 s); the CLI's parser imports this module
    from streamosr_haptics.workflows.experiments.data import load_features

    feats = load_features(args.features, quiet=True)
    texts = {}
    for name in SECTIONS:
        res, s = _run_one(name, feats, args, reps)
        texts[name] = write_section(name, res, out, s)
    return texts
