"""``streamosr experiment NAME``: the paper's Tables I-III and Figs. 3-5, with the baselines.

NAME is novelty (Table I), classification (Table II), clustering (Table III),
oracle (the estimator against the truth), novel-fraction (Fig. 3),
hyperparameters (Fig. 4), update-threshold (Fig. 5), tuning (grid against
TPE at budgets 6-50) or all. Each writes NAME.md (the table), NAME.png (the figure) and NAME.json
into --out, and prints the table (--json: the result as JSON). ``all`` also
writes the report (--report, default OUT/RESULTS.md).

Every method sees the recogniser protocol's splits and stream order; every
method is tuned on the training split only, with the same budget and rule
(docs/BASELINES.md). Results do not depend on --jobs: repetition r is seeded
from SeedSequence([seed, r]) whatever process runs it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from streamosr.cli import add_command, add_common, emit_json, make_progress
from streamosr.errors import Interrupted, UserError
from streamosr_haptics.workflows.experiments.search import (
    BUDGET,
    BUDGETS,
    DEFAULT_TUNER,
    QUICK_BUDGETS,
    TUNERS,
)
from streamosr_haptics.workflows.experiments.sections import SECTIONS

__all__ = ["EXPERIMENTS", "Plan", "add_parser", "run"]

EXPERIMENTS = ("novelty", "classification", "clustering", "oracle", "novel-fraction",
               "hyperparameters", "update-threshold", "tuning")
_TABLES = ("novelty", "classification", "clustering")
TITLES = {
    "novelty": "Table I: novelty detection (known / novel / overall accuracy)",
    "classification": "Table II: recognition rate of known objects",
    "clustering": "Table III: clustering of the samples our gate routes to clustering (ARI)",
    "oracle": "The oracle experiment: the new-cluster estimate against the truth",
    "tuning": "Tuning: grid against optuna TPE at equal budgets (test score)",
    "novel-fraction": "Fig. 3: ARI as the share of novel classes grows",
    "hyperparameters": "Fig. 4: ARI against alpha, beta and N_gen",
    "update-threshold": "Fig. 5: online ARI against samples fed, per tau_update",
}


class Plan:
    """The sizes of a run: repetitions, inner folds and sweeps (full or --quick)."""

    def __init__(self, *, repetitions: int, quick: bool) -> None:
        self.repetitions = repetitions
        self.quick = quick
        self.folds = 2 if quick else 3
        self.vae_epochs = 60 if quick else 150
        self.fractions = (0.1, 0.4, 0.9) if quick else tuple(round(0.1 * i, 1) for i in range(1, 10))
        self.sweeps: dict[str, tuple[float, ...]] = (
            {"alpha": (0.0, 0.4, 1.0), "beta": (1.0, 1.5, 3.0), "n_gen": (1, 10, 40)} if quick else
            {"alpha": tuple(round(0.1 * i, 1) for i in range(11)),
             "beta": (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0),
             "n_gen": (1, 5, 10, 20, 40, 60, 80, 100)})
        self.taus = (1, 15) if quick else (1, 5, 10, 15, 20, 30)
        self.denstream_tuning_reps = min(repetitions, 3 if quick else 5)
        self.budgets = QUICK_BUDGETS if quick else BUDGETS


# -- worker side --------------------------------------------------------------------------------
_DATA: dict[str, np.ndarray] = {}


def _work(kind: str, split: Any, kwargs: dict[str, Any],
          data: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.experiments import tasks
    from streamosr_haptics.workflows.experiments.tuning import inner_splits, tune_clusterers

    X, labels = data if data is not None else (_DATA["X"], _DATA["labels"])
    if kind == "tables":
        return tasks.tables_task(X, labels, split, **kwargs)
    if kind == "oracle":
        # deferred: the CLI imports every command module to build its parser
        from streamosr_haptics.workflows.experiments.oracle import oracle_task

        return oracle_task(X, labels, split, **kwargs)
    if kind == "tuning":
        # deferred: the CLI imports every command module to build its parser
        from streamosr_haptics.workflows.experiments.tuner_study import tuning_task

        return tuning_task(X, labels, split, **kwargs)
    if kind == "denstream-tuning":
        Xtr, ytr = X[split.train], labels[split.train]
        share = 1.0 - len(split.known) / len(np.unique(labels))
        inner = inner_splits(ytr, seed=split.seed, folds=kwargs["folds"], novel_share=share)
        return tune_clusterers(Xtr, ytr, inner, split.seed, ("DenStream",),
                               tuner=kwargs["tuner"])["DenStream"]
    if kind == "novel-fraction":
        res = tasks.fraction_task(X, labels, split, denstream=kwargs["denstream"])
        return {"fraction": kwargs["fraction"], **res}
    if kind == "hyperparameters":
        return tasks.hyperparameter_task(X, labels, split, sweeps=kwargs["sweeps"])
    if kind == "update-threshold":
        return tasks.update_task(X, labels, split, taus=kwargs["taus"])
    raise KeyError(kind)


# -- driver side --------------------------------------------------------------------------------
def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (the worker processes)."""
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _map(jobs: list[tuple[str, Any, dict[str, Any]]], X: np.ndarray, labels: np.ndarray,
         advance: Callable[[], None], client: Any = None) -> list[dict[str, Any]]:
    """Run ``jobs`` (as Dask tasks on ``client`` when given, else here); results in job order."""
    out: list[dict[str, Any] | None] = [None] * len(jobs)
    if client is None or len(jobs) <= 1:
        saved = dict(_DATA)
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            _DATA["X"], _DATA["labels"] = X, labels
            try:
                for i, job in enumerate(jobs):
                    out[i] = _work(*job)
                    advance()
            finally:
                _DATA.clear()
                _DATA.update(saved)
        return out  # type: ignore[return-value]
    # deferred: dask.distributed only with --jobs N > 1
    from distributed import as_completed

    # deferred: with dask.distributed, as above
    from streamosr.batch import broadcast

    data = broadcast(client, [X, labels])  # once per worker, not once per task
    futures = [client.submit(_task, job, data[0], data[1], key=f"experiment-{job[0]}-{i}", pure=False)
               for i, job in enumerate(jobs)]
    index = {f.key: i for i, f in enumerate(futures)}
    try:
        for fut in as_completed(futures):
            out[index[fut.key]] = fut.result()
            advance()
    except BaseException:  # SIGINT / SIGTERM or a task's error: nothing left running on the cluster
        client.cancel(futures)
        raise
    return out  # type: ignore[return-value]


def _task(job: tuple[str, Any, dict[str, Any]], X: np.ndarray, labels: np.ndarray) -> dict[str, Any]:
    """One job on a Dask worker: one BLAS thread (same numbers whatever --jobs is)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return _work(*job, data=(X, labels))


def _known_for(fraction: float, n_classes: int) -> int:
    return int(np.clip(n_classes - round(fraction * n_classes), 2, n_classes - 1))


def run(names: list[str], *, features: str | None = None, repetitions: int = 25, seed: int = 0,
        quick: bool = False, jobs: int = 1, quiet: bool = False,
        tuner: str = DEFAULT_TUNER) -> dict[str, Any]:
    """Run the experiments ``names``; returns ``{name: {"aggregate", "per_repetition"}, "setup"}``.

    ``tuning`` needs the tables (it compares tuners on their two best
    baselines), so asking for it runs Tables I-III as well.
    """
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.operators.recogniser.protocol import splits
    from streamosr_haptics.workflows.experiments.data import load_features
    from streamosr_haptics.workflows.experiments.report import aggregate

    if repetitions < 1:
        raise UserError(f"--repetitions must be >= 1; got {repetitions}")
    if jobs < 1:
        raise UserError(f"--jobs must be >= 1; got {jobs}")
    if tuner not in TUNERS:
        raise UserError(f"--tuner must be one of {', '.join(TUNERS)}; got {tuner!r}")
    feats = load_features(features, quiet=quiet)
    X, labels = feats.table.X, feats.table.labels
    n_classes = len(np.unique(labels))
    known = int(round(0.6 * n_classes))  # the paper: 12 of 20
    if n_classes - known < 1 or known < 4:
        raise UserError(f"{feats.source}: need at least 7 object classes for the 60/40 split "
                        f"with tuning; got {n_classes}")
    plan = Plan(repetitions=repetitions, quick=quick)
    std = list(splits(labels, repetitions=repetitions, known_classes=known, seed=seed))
    t0, cpu0 = time.perf_counter(), _cpu_seconds()

    phase1: list[tuple[str, Any, dict[str, Any]]] = []
    want_tables = any(n in _TABLES or n == "tuning" for n in names)
    if want_tables:
        phase1 += [("tables", s, {"folds": plan.folds, "vae_epochs": plan.vae_epochs,
                                  "tuner": tuner}) for s in std]
    if "novel-fraction" in names and not want_tables:
        phase1 += [("denstream-tuning", s, {"folds": plan.folds, "tuner": tuner})
                   for s in std[:plan.denstream_tuning_reps]]
    if "oracle" in names:
        phase1 += [("oracle", s, {"folds": plan.folds}) for s in std]
    if "hyperparameters" in names:
        phase1 += [("hyperparameters", s, {"sweeps": plan.sweeps}) for s in std]
    if "update-threshold" in names:
        phase1 += [("update-threshold", s, {"taus": plan.taus}) for s in std]
    frac_splits = []
    if "novel-fraction" in names:
        for f in plan.fractions:
            k = _known_for(f, n_classes)
            frac_splits += [(f, s) for s in splits(labels, repetitions=repetitions,
                                                   known_classes=k, seed=seed)]
    total = len(phase1) + len(frac_splits) + (len(std) if "tuning" in names else 0)
    results: dict[str, Any] = {}
    # deferred: the CLI imports every command module to build its parser
    from streamosr.batch import dask_cluster

    with dask_cluster(jobs) as client, \
            make_progress("experiment " + ",".join(names), total, unit="tasks", quiet=quiet) as bar:
        done = [0]

        def advance() -> None:
            done[0] += 1
            bar.update(done[0])

        out1 = _map(phase1, X, labels, advance, client)
        by_kind: dict[str, list[dict[str, Any]]] = {}
        for job, res in zip(phase1, out1):
            by_kind.setdefault(job[0], []).append(res)
        if "novel-fraction" in names:
            if want_tables:
                ds_cfgs = [r["chosen"]["clustering"]["DenStream"]["config"]
                           for r in by_kind["tables"][:plan.denstream_tuning_reps]]
            else:
                ds_cfgs = [r["config"] for r in by_kind["denstream-tuning"]]
            # deferred: the CLI imports every command module to build its parser
            from streamosr_haptics.workflows.experiments.report import mode_config

            mode, _ = mode_config(ds_cfgs)
            ds_cfg = next(c for c in ds_cfgs if mode_config([c])[0] == mode)
            jobs2 = [("novel-fraction", s, {"fraction": f, "denstream": ds_cfg})
                     for f, s in frac_splits]
            by_kind["novel-fraction"] = _map(jobs2, X, labels, advance, client)
            results["novel-fraction-denstream-config"] = ds_cfg
        if "tuning" in names:
            # deferred: the CLI imports every command module to build its parser
            from streamosr_haptics.workflows.experiments.tuner_study import pick_methods

            methods = pick_methods({t: aggregate(t, by_kind["tables"])["rows"] for t in _TABLES})
            jobs3 = [("tuning", s, {"methods": methods, "budgets": plan.budgets,
                                    "folds": plan.folds, "known": r["chosen"]})
                     for s, r in zip(std, by_kind["tables"])]
            by_kind["tuning"] = _map(jobs3, X, labels, advance, client)
    for name in names:
        reps = by_kind["tables"] if name in _TABLES else by_kind[name]
        results[name] = {"aggregate": aggregate(name, reps), "per_repetition": reps}
    results["setup"] = {
        "features": feats.source, "features_kind": feats.kind, "rows_used": len(labels),
        "rows_total": feats.rows_total, "rows_excluded": feats.rows_excluded,
        "classes": n_classes, "known_classes": known, "repetitions": repetitions, "seed": seed,
        "quick": quick, "jobs": jobs, "folds": plan.folds, "wall_s": time.perf_counter() - t0,
        "fractions": plan.fractions, "sweeps": plan.sweeps, "taus": plan.taus,
        "tuner": tuner, "budget": BUDGET, "budgets": plan.budgets,
        "cpu_s": _cpu_seconds() - cpu0,
    }
    return results


# -- output ---------------------------------------------------------------------------------
def _header(name: str, setup: dict[str, Any]) -> str:
    return (f"{TITLES[name]}\n\nFeatures: {setup['features']}; {setup['rows_used']} rows, "
            f"{setup['classes']} classes, {setup['known_classes']} known per repetition; "
            f"{setup['repetitions']} repetitions, seed {setup['seed']}"
            f"{' (quick: small sweeps, 2 tuning folds)' if setup['quick'] else ''}.")


def write_outputs(results: dict[str, Any], names: list[str], out: Path) -> dict[str, str]:
    """Write NAME.md / NAME.png / NAME.json for each experiment; returns the markdown texts."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.experiments.report import comments, figure, markdown

    out.mkdir(parents=True, exist_ok=True)
    setup = results["setup"]
    texts = {}
    for name in names:
        agg = results[name]["aggregate"]
        table = markdown(name, agg)
        notes = comments(name, agg)
        if name == "novel-fraction":
            notes.append("DenStream configuration (tuned on training splits, most often chosen): "
                         f"{results['novel-fraction-denstream-config']}; ours at the paper's values.")
        md = f"## {_header(name, setup)}\n\n{table}\n\n" + "".join(f"- {n}\n" for n in notes)
        md += f"\n![{name}]({name}.png)\n"
        (out / f"{name}.md").write_text(md)
        figure(name, agg, str(out / f"{name}.png"), TITLES[name])
        with open(out / f"{name}.json", "w") as f:
            # deferred: the CLI imports every command module to build its parser
            from streamosr.cli import json_safe

            extra = ({"denstream_config": results["novel-fraction-denstream-config"]}
                     if name == "novel-fraction" else {})
            json.dump(json_safe({"experiment": name, "setup": setup, **extra, **results[name]}), f,
                      indent=1)
        texts[name] = md
    return texts


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "experiment",
                    "the paper's tables and figures, with the baselines", __doc__)
    p.add_argument("name", choices=(*EXPERIMENTS, *SECTIONS, "all"), metavar="NAME",
                   help="one of " + ", ".join((*EXPERIMENTS, *SECTIONS, "all")))
    p.add_argument("--features", metavar="F.csv", default=None,
                   help="features CSV (default: the full simulated session, cached in cache/)")
    p.add_argument("--repetitions", type=int, default=None,
                   help="random splits (default 25; 3 with --quick)")
    p.add_argument("--seed", type=int, default=0, help="seed of the splits (default 0)")
    p.add_argument("--out", default="experiments", metavar="DIR",
                   help="where tables, figures and JSON go (default ./experiments)")
    p.add_argument("--report", default=None, metavar="FILE",
                   help="with `all`: the report file (default DIR/RESULTS.md)")
    p.add_argument("--quick", action="store_true",
                   help="3 repetitions, small sweeps, 2 tuning folds, budgets 6 and 12 for "
                        "`tuning` (a smoke run)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (results do not change)")
    p.add_argument("--tuner", choices=TUNERS, default=DEFAULT_TUNER,
                   help=f"how every method is tuned at the budget of {BUDGET} configurations "
                        f"(default {DEFAULT_TUNER}: the better one measured by `experiment tuning`)")
    add_common(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.experiments.results_doc import write_results_doc

    if args.report and args.name != "all":
        raise UserError(f"--report is only for `experiment all` (the report covers every "
                        f"experiment); got NAME {args.name!r}")
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.experiments import sections

    reps = args.repetitions if args.repetitions is not None else (3 if args.quick else 25)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: is a file, expected a folder")
    # deferred: the CLI imports every command module to build its parser
    from streamosr.cli import check_outputs

    check_outputs(("--out", str(out / "RESULTS.md")), ("--report", args.report))
    if args.name in sections.SECTIONS:
        return sections.command(args.name, args, reps)
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    try:
        results = run(names, features=args.features, repetitions=reps, seed=args.seed,
                      quick=args.quick, jobs=args.jobs, quiet=args.json, tuner=args.tuner)
    except KeyboardInterrupt:
        raise Interrupted(2, f"while computing {', '.join(names)}; wrote nothing to {out} "
                             "(tables are written when every repetition is done)") from None
    except Interrupted as exc:
        if exc.account:
            raise
        raise Interrupted(exc.signum, f"while computing {', '.join(names)}; wrote nothing to {out} "
                                      "(tables are written when every repetition is done)") from None
    texts = write_outputs(results, names, out)
    if args.name == "all":
        report = Path(args.report) if args.report else out / "RESULTS.md"
        write_results_doc(results, texts, out, report)
        sections.append_sections(report, sections.run_all(args, reps, results["setup"], out), out)
    if args.json:
        emit_json({name: {"aggregate": results[name]["aggregate"]} for name in names}
                  | {"setup": results["setup"]})
    else:
        for name in names:
            print(texts[name])
        print(f"wrote {', '.join(f'{n}.md/.png/.json' for n in names)} to {out}"
              + (f"; report {report}" if args.name == "all" else "")
              + f" ({results['setup']['wall_s']:.0f} s, {results['setup']['cpu_s']:.0f} s CPU)",
              file=sys.stderr)
    return 0

