"""Tables, figures and comments of the ``oracle`` and ``tuning`` experiments.

Called by :mod:`streamosr_haptics.workflows.experiments.report` (same conventions: mean ± std
over repetitions, population std; paired wins / ties / losses per repetition).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr_haptics.workflows.experiments.methods import BATCH
from streamosr_haptics.workflows.experiments.search import BUDGET

__all__ = ["aggregate_study", "comments_study", "figure_study", "markdown_study", "mean_std", "paired"]


def mean_std(values: Any) -> dict[str, Any]:
    """Mean, population std and count of the finite ``values``, and the values themselves."""
    v = np.asarray(values, float)
    ok = v[np.isfinite(v)]
    return {"mean": float(ok.mean()) if len(ok) else float("nan"),
            "std": float(ok.std()) if len(ok) else float("nan"), "n": int(len(ok)),
            "values": v.tolist()}


def paired(a: Any, b: Any) -> dict[str, int]:
    """Wins / ties / losses of ``a`` over ``b``, pair by pair (NaN pairs skipped).

    >>> paired([1, 2, 3], [1, 1, 4])
    {'wins': 1, 'ties': 1, 'losses': 1}
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok]
    return {"wins": int(np.sum(d > 1e-12)), "ties": int(np.sum(np.abs(d) <= 1e-12)),
            "losses": int(np.sum(d < -1e-12))}


def _wtl(p: dict[str, int]) -> str:
    return f"{p['wins']} / {p['ties']} / {p['losses']}"


def _pm(m: dict[str, Any], digits: int = 3, scale: float = 1.0) -> str:
    if not np.isfinite(m["mean"]):
        return "n/a"
    return f"{scale * m['mean']:.{digits}f} ± {scale * m['std']:.{digits}f}"


def aggregate_study(name: str, reps: list[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate of ``oracle`` or ``tuning``."""
    if name == "oracle":
        rows = {m: {"ari_all": mean_std([r["rows"][m]["ari_all"] for r in reps])}
                for m in reps[0]["rows"]}
        first = next(iter(rows))
        for m in rows:
            rows[m]["vs_ours"] = paired(rows[m]["ari_all"]["values"], rows[first]["ari_all"]["values"])
        with_d = [r for r in reps if "diagnostics" in r]
        diag = ({k: mean_std([r["diagnostics"][k] for r in with_d]) for k in with_d[0]["diagnostics"]}
                if with_d else {})
        lam = {v: {k: mean_std([r["lambda"][v][k] for r in reps]) for k in ("validation", "test")}
               for v in reps[0]["lambda"] if v != "loco"}
        loco = {k: mean_std([r["lambda"]["loco"][k] for r in reps])
                for k in ("lambda_mu", "lambda_sigma2", "test")}
        return {"rows": rows, "diagnostics": diag, "lambda": lam, "loco": loco}
    if name == "tuning":
        rows: dict[str, Any] = {}
        for table in (t for t in reps[0] if t != "repetition"):
            rows[table] = {}
            for method, res in reps[0][table].items():
                out: dict[str, Any] = {}
                for b in res["grid"]:
                    g = [r[table][method]["grid"][b]["test"] for r in reps]
                    t = [r[table][method]["tpe"][b]["test"] for r in reps]
                    out[b] = {"grid": mean_std(g), "tpe": mean_std(t), "tpe_vs_grid": paired(t, g)}
                rows[table][method] = out
        return {"rows": rows, "verdict": _verdict(rows)}
    raise KeyError(name)


def _verdict(rows: dict[str, Any]) -> dict[str, Any]:
    """TPE against grid at the default budget, over every (table, method, repetition)."""
    b = str(BUDGET)
    wins = ties = losses = 0
    diffs = []
    for table in rows.values():
        for res in table.values():
            if b not in res:
                continue
            p = res[b]["tpe_vs_grid"]
            wins, ties, losses = wins + p["wins"], ties + p["ties"], losses + p["losses"]
            diffs.append(res[b]["tpe"]["mean"] - res[b]["grid"]["mean"])
    mean = float(np.mean(diffs)) if diffs else float("nan")
    better = "tpe" if wins > losses and mean > 0 else "grid"
    return {"budget": BUDGET, "wins": wins, "ties": ties, "losses": losses,
            "mean_difference": mean, "better": better}


def _marked(method: str) -> str:
    """The method's name, with "(batch)" for the batch clusterers."""
    if method == "IOKM":
        return "IOKM (batch: passes x (K-1) sweeps)"
    return f"{method} (batch)" if method in BATCH else method


def markdown_study(name: str, agg: dict[str, Any]) -> str:
    out: list[str] = []
    if name == "oracle":
        out += ["| new-cluster estimate (paper values: alpha 0.4, beta 1.5) | ARI (online, all "
                "routed) | against the first row (wins / ties / losses) |", "|---|---|---|"]
        for m, r in agg["rows"].items():
            out.append(f"| {m} | {_pm(r['ari_all'])} | {_wtl(r['vs_ours'])} |")
        d = agg["diagnostics"]
        if d:
            out += ["", "| the estimate, each routed novel sample as a founder | median per "
                    "repetition (mean ± std) |", "|---|---|",
                    f"| regression centre W_mu a_x: distance from the class mean (class std) | "
                    f"{_pm(d['centre_regression'], 2)} |",
                    f"| paper's centre (alpha 0.4): distance | {_pm(d['centre_paper'], 2)} |",
                    f"| founding sample: distance (a sample of the class: median 1.83) | "
                    f"{_pm(d['centre_sample'], 2)} |",
                    f"| regression variance W_sigma2 a_x / class variance | {_pm(d['var_ratio'], 2)} |"]
        out += ["", "| ridge lambda (eqs. 8-9) | validation ARI (inner folds of the training "
                "split) | test ARI |", "|---|---|---|"]
        for v, r in agg["lambda"].items():
            out.append(f"| {v} | {_pm(r['validation'])} | {_pm(r['test'])} |")
        lo = agg["loco"]
        out.append(f"| leave-one-class-out choice (median lambda_mu {np.median(lo['lambda_mu']['values']):g}, "
                   f"lambda_sigma2 {np.median(lo['lambda_sigma2']['values']):g}) | – | "
                   f"{_pm(lo['test'])} |")
    elif name == "tuning":
        for table, methods in agg["rows"].items():
            out += [f"**{table}** (test score)", "",
                    "| method | budget | grid | TPE | TPE − grid | TPE vs grid (wins / ties / losses) |",
                    "|---|---|---|---|---|---|"]
            for m, res in methods.items():
                for b, r in res.items():
                    out.append(f"| {_marked(m)} | {b} | {_pm(r['grid'])} | {_pm(r['tpe'])} | "
                               f"{r['tpe']['mean'] - r['grid']['mean']:+.3f} | {_wtl(r['tpe_vs_grid'])} |")
            out.append("")
    return "\n".join(out).rstrip()


def comments_study(name: str, agg: dict[str, Any]) -> list[str]:
    lines: list[str] = []
    if name == "oracle":
        rows = agg["rows"]
        first = next(iter(rows))
        base = rows[first]["ari_all"]["mean"]
        for m, r in list(rows.items())[1:]:
            lines.append(f"{m}: {r['ari_all']['mean']:.3f} ({r['ari_all']['mean'] - base:+.3f} "
                         f"against the paper's estimate; {_wtl(r['vs_ours'])} per repetition).")
        lam = agg["lambda"]
        best = max(lam, key=lambda v: lam[v]["validation"]["mean"])
        lines.append(f"Ridge lambda: best validation ARI at lambda = {best} "
                     f"({lam[best]['validation']['mean']:.3f}; lambda = 1: "
                     f"{lam['1.0']['validation']['mean']:.3f}); Table III therefore tunes lambda "
                     "with alpha and beta on the training split.")
    elif name == "tuning":
        v = agg["verdict"]
        lines.append(f"At the default budget ({v['budget']} configurations), TPE against grid over "
                     f"every method and repetition: {v['wins']} wins / {v['ties']} ties / "
                     f"{v['losses']} losses, mean test score difference {v['mean_difference']:+.4f}: "
                     f"the better tuner here is {v['better']}.")
        for table, methods in agg["rows"].items():
            for m, res in methods.items():
                parts = [f"{b}: {r['tpe']['mean'] - r['grid']['mean']:+.3f}" for b, r in res.items()]
                lines.append(f"{table}, {m}: TPE − grid by budget " + ", ".join(parts) + ".")
    return lines


def figure_study(name: str, agg: dict[str, Any], ax_factory: Any) -> Any:
    """Draw into a new figure from ``ax_factory(n_panels)``; returns the figure."""
    if name == "oracle":
        fig, axes = ax_factory(1)
        ax = axes[0]
        rows = agg["rows"]
        names = list(rows)
        ax.barh(np.arange(len(names)), [rows[m]["ari_all"]["mean"] for m in names],
                xerr=[rows[m]["ari_all"]["std"] for m in names], capsize=3)
        ax.set_yticks(np.arange(len(names)), names, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel("ARI (online, all routed)")
        return fig
    tables = agg["rows"]
    fig, axes = ax_factory(len(tables))
    for ax, (table, methods) in zip(axes, tables.items()):
        for m, res in methods.items():
            bs = [int(b) for b in res]
            line = ax.plot(bs, [res[b]["grid"]["mean"] for b in res], "o-", label=f"{m} (grid)")
            ax.plot(bs, [res[b]["tpe"]["mean"] for b in res], "s--", color=line[0].get_color(),
                    label=f"{m} (TPE)")
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(bs, [str(b) for b in bs])
        ax.set_xlabel("budget (configurations)")
        ax.set_ylabel("test score")
        ax.set_title(table, fontsize=9)
        ax.legend(fontsize=6)
    return fig
