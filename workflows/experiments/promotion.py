"""``streamosr experiment promotion``: novel clusters promoted to known classes mid-stream.

The paper's protocol (12 of 20 classes known, 3/4 of their rows train, the rest
plus every novel row streamed in random order), run once without promotion and
once per n in {3, 5, 10} with every cluster promoted as soon as it holds n
samples, named by the majority true label of its samples (the label a user shown
those samples would give; :func:`~streamosr_haptics.operators.recogniser.protocol.run_stream`).
Per repetition, on the same split and stream:

- ``promoted_recognition``: samples of promoted novel objects arriving after the
  object's first promotion that are called known *with the object's name*;
- ``orig_known_before`` / ``orig_known_after``: known accuracy (called known) of the
  original classes' samples after the first promotion, without / with promotion
  (the same samples: forgetting would show as after < before); likewise
  ``orig_recognition_*`` (called known with the right class);
- a last row runs the automatic rule instead (:class:`AutoPromotion` with
  ``min_samples=5``; names ``auto-<id>``, an object counting as recognised under
  any name it was promoted under);
- ``overall``: the share of correct decisions over the stream, where after its
  promotion an object counts as known (so being called novel is then wrong);
  ``curve``: the same per tenth of the stream; ``overall_without`` / ``curve_without``
  score the run without promotion on the same task (it can never name the object);
- ``ideal_recognition``: the ceiling the clusterer cannot beat. Each novel object
  alone is promoted from exactly its first n samples of the stream (a perfect,
  pure cluster) into the trained gate and classifier, and its later samples are
  scored as ``promoted_recognition`` is (:func:`_ideal`);
- ``all_samples_recognition``: an optimistic bound of any promotion from samples of
  the stream: the same, with the class learnt from *all* of the object's stream
  samples, the scored later ones included (``_ideal(..., fit_all=True)``);
- ``joint_recognition``: the ceiling of the task as the run faces it. Every novel
  object is promoted from exactly its first n stream samples, all in one stream: a
  perfect clusterer hands each object over at its n-th sample, and the classes
  promoted so far compete for the later samples (:func:`_joint`). ``ideal_recognition``
  promotes one object at a time, so nothing else promoted competes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr_haptics.operators.recogniser.hierarchical import BayesOpenSet
from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser
from streamosr_haptics.operators.recogniser.promotion import AutoPromotion
from streamosr_haptics.operators.recogniser.protocol import run_stream, splits
from streamosr_haptics.workflows.experiments.methods import BAYES
from streamosr_haptics.workflows.experiments.sections import (
    map_splits,
    pyplot,
    save_figure,
    with_notes,
)

__all__ = ["TITLE", "figure", "markdown", "run"]

TITLE = "Beyond the paper: promoting novel clusters to known classes"
NS = (3, 5, 10)
#: promoted recognition at n = 5 the issue asks for (the bound with all samples is above it)
TARGET = 88
#: the automatic rule's row: AutoPromotion(min_samples=AUTO_MIN) (max_spread 1.0)
AUTO_MIN = 5
_BINS = 10
#: the keys of the hierarchical Bayes method's rows: this prefix, then n (or "auto")
BAYES_PREFIX = "bayes-"


def _correct(res: Any, labels: np.ndarray, names: dict[str, set[str]],
             first: dict[str, int]) -> np.ndarray:
    """Per stream position: the decision is right. An object promoted before position k must
    be called known with one of the names it was promoted under (``names``); an original
    class's sample known with its class; any other novel sample novel."""
    test = labels[res.split.test]
    ok = np.empty(len(test), bool)
    for k, lab in enumerate(test):
        if res.truth_known[k]:
            ok[k] = bool(res.known[k]) and res.label[k] == lab
        elif lab in first and k > first[lab]:
            ok[k] = bool(res.known[k]) and res.label[k] in names[lab]
        else:
            ok[k] = not res.known[k]
    return ok


def _binned(ok: np.ndarray) -> list[float]:
    return [float(b.mean()) if len(b) else float("nan") for b in np.array_split(ok, _BINS)]


def _novel_objects(split: Any, labels: np.ndarray, n: int) -> list[tuple[str, np.ndarray]]:
    """Each novel object of the split's stream with more than ``n`` samples, and their stream
    rows in order."""
    test = np.asarray(split.test)
    objs = sorted(set(labels[test].tolist()) - set(split.known))
    return [(o, r) for o in objs if len(r := test[labels[test] == o]) > n]


def _ideal(split: Any, X: np.ndarray, labels: np.ndarray, n: int, fit_all: bool = False) -> float:
    """Share of the later samples of novel objects called known with their name when each
    object alone is promoted from its first ``n`` stream samples (pooled over objects);
    ``fit_all``: from all of its stream samples, the scored ones included (a bound)."""
    import copy

    rec = OpenSetRecogniser(seed=split.seed).fit(X[split.train], labels[split.train])
    hits = total = 0
    for obj, rows in _novel_objects(split, labels, n):
        gate, clf = copy.deepcopy(rec.gate), copy.deepcopy(rec.classifier)
        Z = rec.scaler.transform(X[rows])
        fit = Z if fit_all else Z[:n]
        gate.promote(fit, obj)
        clf.promote(fit, obj)
        later = Z[n:]
        hits += int((gate.is_known(later) & (clf.predict(later) == obj)).sum())
        total += len(later)
    return hits / total if total else float("nan")


def _ideal_bayes(split: Any, X: np.ndarray, labels: np.ndarray, n: int,
                 fit_all: bool = False) -> float:
    """:func:`_ideal` for the hierarchical Bayes method: each novel object alone becomes a class
    of the trained model from its first ``n`` stream samples (``fit_all``: all of them); its
    later samples are streamed through a copy (the class learns from those it recognises, as
    a promoted class does) and counted when called known with its name."""
    model = BayesOpenSet(seed=split.seed).fit(X[split.train], labels[split.train])
    state = model.to_state()
    hits = total = 0
    for obj, rows in _novel_objects(split, labels, n):
        m = BayesOpenSet.from_state(state)
        m.add_class(X[rows] if fit_all else X[rows[:n]], obj)
        for i in rows[n:]:
            s = m.predict_one(X[i]) if fit_all else m.learn_one(X[i])
            hits += int(s.known and s.label == obj)
            total += 1
    return hits / total if total else float("nan")


def _joint(split: Any, X: np.ndarray, labels: np.ndarray, n: int, bayes: bool) -> float:
    """Share of the later samples of novel objects called known with their name when every
    novel object is promoted from exactly its first ``n`` stream samples, in one stream.

    Stream order is kept. A novel object's first ``n`` samples go to the user, not to the
    recogniser (a perfect cluster of them); at the n-th, the object becomes a class. Every other
    sample is decided as the method decides it: :class:`BayesOpenSet` learns from it
    (``learn_one``, its promoted classes keep learning), the paper's gate and classifier
    decide with the classes promoted so far.
    """
    import copy

    known = set(split.known)
    if bayes:
        model: Any = BayesOpenSet(seed=split.seed).fit(X[split.train], labels[split.train])
    else:
        rec = OpenSetRecogniser(seed=split.seed).fit(X[split.train], labels[split.train])
        gate, clf = copy.deepcopy(rec.gate), copy.deepcopy(rec.classifier)
    held: dict[str, list[int]] = {}
    promoted: set[str] = set()
    hits = total = 0
    for i in split.test:
        lab = str(labels[i])
        if lab not in known and lab not in promoted:
            rows = held.setdefault(lab, [])
            rows.append(int(i))
            if len(rows) == n:
                if bayes:
                    model.add_class(X[rows], lab)
                else:
                    Z = rec.scaler.transform(X[rows])
                    gate.promote(Z, lab)
                    clf.promote(Z, lab)
                promoted.add(lab)
            continue
        if bayes:
            s = model.learn_one(X[i])
            ok = bool(s.known) and s.label == lab
        else:
            z = rec.scaler.transform(X[i : i + 1])
            ok = bool(gate.is_known(z)[0]) and clf.predict(z)[0] == lab
        if lab in promoted:
            hits += int(ok)
            total += 1
    return hits / total if total else float("nan")


def _rep(split: Any, X: np.ndarray, labels: np.ndarray, ns: tuple[int, ...]) -> dict[str, Any]:
    base = run_stream(X, labels, split)
    test = labels[split.test]
    orig = base.truth_known
    none = _correct(base, labels, {}, {})
    out: dict[str, Any] = {"repetition": split.repetition, "seed": split.seed,
                           "n_novel_objects": len(set(test[~orig].tolist())),
                           "base": {"overall": float(none.mean()),
                                    "orig_known": float(base.known[orig].mean()),
                                    "curve": _binned(none)}}
    modes = [(str(n), {"promote_after": n}) for n in ns]
    modes.append(("auto", {"auto_promotion": AutoPromotion(min_samples=AUTO_MIN)}))
    for key, kw in modes:
        out[key] = _score(run_stream(X, labels, split, **kw), base, labels, split)
        if key != "auto":
            out[key]["ideal_recognition"] = _ideal(split, X, labels, int(key))
            out[key]["all_samples_recognition"] = _ideal(split, X, labels, int(key), fit_all=True)
            out[key]["joint_recognition"] = _joint(split, X, labels, int(key), bayes=False)
    # the same for the hierarchical Bayes method (its own recogniser, no promotion and with)
    bayes = lambda: BayesOpenSet(seed=split.seed)  # noqa: E731
    bbase = run_stream(X, labels, split, bayes())
    out["bayes-base"] = {"overall": float(_correct(bbase, labels, {}, {}).mean()),
                         "orig_known": float(bbase.known[orig].mean())}
    for key, kw in modes:
        bkey = f"{BAYES_PREFIX}{key}"
        out[bkey] = _score(run_stream(X, labels, split, bayes(), **kw), bbase, labels, split)
        if key != "auto":
            out[bkey]["ideal_recognition"] = _ideal_bayes(split, X, labels, int(key))
            out[bkey]["all_samples_recognition"] = _ideal_bayes(split, X, labels, int(key),
                                                                fit_all=True)
            out[bkey]["joint_recognition"] = _joint(split, X, labels, int(key), bayes=True)
    return out


def _nan_mean(v: np.ndarray) -> float:
    return float(v.mean()) if len(v) else float("nan")


def _score(res: Any, base: Any, labels: np.ndarray, split: Any) -> dict[str, Any]:
    """The metrics of one promoting run against the run without promotion (same split)."""
    test = labels[split.test]
    orig = base.truth_known
    first: dict[str, int] = {}  # object (the cluster's majority) -> first promotion
    names: dict[str, set[str]] = {}  # object -> the names it was promoted under
    for p in res.promotions:
        first.setdefault(p["majority"], p["after"])
        names.setdefault(p["majority"], set()).add(p["name"])
    novel_first = {k: v for k, v in first.items() if k not in split.known}
    post = np.array([lab in novel_first and k > novel_first[lab] for k, lab in enumerate(test)])
    named = np.array([bool(res.known[k]) and res.label[k] in names.get(lab, ())
                      for k, lab in enumerate(test)])
    # where a promoted object's later samples went when not named: called novel in a cluster
    # whose samples are mostly of the same object (another mode of it, not promoted yet)
    majority: dict[int, str] = {}
    for c in set(res.cluster[~res.known].tolist()):
        labs, counts = np.unique(test[(res.cluster == c) & ~res.known], return_counts=True)
        majority[int(c)] = str(labs[np.argmax(counts)])
    own_cluster = np.array([not res.known[k] and majority.get(int(res.cluster[k])) == lab
                            for k, lab in enumerate(test)])
    hit = res.known & (res.label == test)
    start = min(first.values()) + 1 if first else len(test)
    after = orig & (np.arange(len(test)) >= start)
    base_hit = base.known & (base.label == test)
    ok = _correct(res, labels, names, first)
    without = _correct(base, labels, names, first)
    # novel samples of objects not (yet) promoted, after the first promotion: still novel?
    waiting = ~orig & ~post & (np.arange(len(test)) >= start)
    taus = [p["tau_nov_after"] for p in res.promotions]
    return {
        "promotions": len(res.promotions),
        "merged_into_known": sum(p["majority"] in split.known for p in res.promotions),
        "promoted_objects": len(novel_first),
        "purity": _nan_mean(np.array([p["purity"] for p in res.promotions])),
        "promoted_recognition": _nan_mean(named[post]),
        "promoted_called_known": _nan_mean(res.known[post]),
        "promoted_in_own_cluster": _nan_mean(own_cluster[post]),
        "n_post": int(post.sum()),
        "orig_known_before": _nan_mean(base.known[after]),
        "orig_known_after": _nan_mean(res.known[after]),
        "orig_recognition_before": _nan_mean(base_hit[after]),
        "orig_recognition_after": _nan_mean(hit[after]),
        "orig_known_stream": float(res.known[orig].mean()),
        "unpromoted_novel_before": _nan_mean(~base.known[waiting]),
        "unpromoted_novel_after": _nan_mean(~res.known[waiting]),
        "tau_shift": float(taus[-1] - res.promotions[0]["tau_nov_before"]) if taus else float("nan"),
        "overall": float(ok.mean()),
        "overall_without": float(without.mean()),
        "curve": _binned(ok),
        "curve_without": _binned(without),
    }


def _ms(values: list[float]) -> dict[str, Any]:
    v = np.asarray(values, float)
    ok = v[np.isfinite(v)]
    return {"mean": float(ok.mean()) if len(ok) else float("nan"),
            "std": float(ok.std()) if len(ok) else float("nan"), "n": int(len(ok))}


def run(X: np.ndarray, labels: np.ndarray, *, repetitions: int = 25, seed: int = 0,
        quick: bool = False, jobs: int = 1) -> dict[str, Any]:
    """Every repetition of the protocol, without promotion and with n in ``NS``."""
    n_classes = len(np.unique(labels))
    known = int(round(0.6 * n_classes))
    reps = map_splits(_rep, splits(labels, repetitions=repetitions, known_classes=known, seed=seed),
                      jobs, X=X, labels=labels, ns=NS)
    keys = [k for k in reps[0][str(NS[0])] if not k.startswith("curve")]
    modes = [*map(str, NS), "auto"]
    modes += [f"{BAYES_PREFIX}{m}" for m in modes if f"{BAYES_PREFIX}{m}" in reps[0]]
    agg: dict[str, Any] = {
        "rows": {m: {k: _ms([r[m][k] for r in reps]) for k in keys if k in reps[0][m]}
                 for m in modes},
        "base": {k: _ms([r["base"][k] for r in reps]) for k in ("overall", "orig_known")},
        "bayes_base": ({k: _ms([r["bayes-base"][k] for r in reps]) for k in ("overall", "orig_known")}
                       if "bayes-base" in reps[0] else {}),
        "curves": {m: {k: np.nanmean([r[m][k] for r in reps], axis=0).tolist()
                       for k in ("curve", "curve_without")} for m in modes},
        "n_novel_objects": _ms([r["n_novel_objects"] for r in reps]),
    }
    return {"aggregate": agg, "per_repetition": reps,
            "setup": {"repetitions": repetitions, "seed": seed, "known_classes": known,
                      "ns": list(NS), "quick": quick}}


def _pm(m: dict[str, Any], scale: float = 100.0, digits: int = 1) -> str:
    return f"{scale * m['mean']:.{digits}f} ± {scale * m['std']:.{digits}f}"


def _mode(key: str) -> str:
    if key.startswith(BAYES_PREFIX):
        return f"{BAYES}: {_mode(key[len(BAYES_PREFIX):])}"
    return f"auto (>= {AUTO_MIN} samples, compact)" if key == "auto" else key


def markdown(result: dict[str, Any]) -> str:
    """The table (one row per n, plus no promotion) and computed comments."""
    agg, setup = result["aggregate"], result["setup"]
    rows = agg["rows"]
    lines = [
        f"{setup['known_classes']} known classes, {setup['repetitions']} repetitions, seed "
        f"{setup['seed']}; a cluster is promoted when it holds n samples, named by the majority "
        "true label of its samples. Percentages, mean ± std over repetitions.",
        "",
        "| n | promoted objects (of novel) | purity | promoted recognised after promotion | "
        "same, from a perfect cluster (ceiling) | "
        "same, every novel object from its perfect cluster in one stream (joint ceiling) | "
        "same, the class learnt from all its stream samples (bound) | "
        "original known: before → after | original recognised: before → after | "
        "other novel still novel: before → after | overall: without → with promotion |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n, r in rows.items():
        lines.append(
            f"| {_mode(n)} | {r['promoted_objects']['mean']:.1f} of {agg['n_novel_objects']['mean']:.0f} | "
            f"{_pm(r['purity'])} | {_pm(r['promoted_recognition'])} | "
            f"{_pm(r['ideal_recognition']) if 'ideal_recognition' in r else '—'} | "
            f"{_pm(r['joint_recognition']) if 'joint_recognition' in r else '—'} | "
            f"{_pm(r['all_samples_recognition']) if 'all_samples_recognition' in r else '—'} | "
            f"{_pm(r['orig_known_before'])} → {_pm(r['orig_known_after'])} | "
            f"{_pm(r['orig_recognition_before'])} → {_pm(r['orig_recognition_after'])} | "
            f"{_pm(r['unpromoted_novel_before'])} → {_pm(r['unpromoted_novel_after'])} | "
            f"{_pm(r['overall_without'])} → {_pm(r['overall'])} |")
    r5 = rows.get("5")
    notes = []
    if r5:
        rec = 100 * r5["promoted_recognition"]["mean"]
        d = round(100 * (r5["orig_known_after"]["mean"] - r5["orig_known_before"]["mean"]), 1) + 0.0
        verdict = ("no forgetting: it rises" if d > 1 else "within the 1-point budget" if d >= -1
                   else "outside the 1-point budget: the gate forgets")
        notes.append(f"At n = 5, {rec:.1f} % of the later samples of promoted objects are "
                     f"recognised with their name ({'meets' if rec >= TARGET else 'misses'} the "
                     f"{TARGET} % target); the original classes' known accuracy on the same samples moves by "
                     f"{d:+.1f} points ({verdict}).")
        if "ideal_recognition" in r5:
            ideal = 100 * r5["ideal_recognition"]["mean"]
            notes.append(f"The ceiling column promotes each novel object alone from exactly its "
                         f"first n samples of the stream, as a perfect clusterer would hand them "
                         f"over: at n = 5 the gate and classifier then recognise {ideal:.1f} % of "
                         "its later samples. Five samples fix the class's centre to about "
                         "0.45 of its spread, which in this world (how hard it is: `simulate "
                         f"--difficulty`) is {'enough' if ideal >= TARGET else 'not enough'} for "
                         f"{TARGET} %; {'the clusterer loses ' + format(ideal - rec, '.1f') + ' points to it' if ideal > rec else 'the clusterer is not below it'}.")
        if "joint_recognition" in r5:
            notes.append(_joint_note("the gate and classifier", r5, rec,
                                     agg["n_novel_objects"]["mean"]))
        if "all_samples_recognition" in r5:
            bound = 100 * r5["all_samples_recognition"]["mean"]
            if bound < TARGET:
                verdict = ("above even that bound, so in this world it is out of reach of any "
                           "promotion whose classes are these Gaussians")
            else:
                verdict = (f"below that bound by {bound - TARGET:.1f} points: meeting it takes a "
                           "class learnt from 5 samples about as well as from all of them")
            notes.append(f"The bound column learns each novel object's class from all of its "
                         f"stream samples, the scored ones included (no promotion from the "
                         f"stream can know more): at n = 5 it recognises {bound:.1f} % of the "
                         f"object's later samples. The {TARGET} % target at n = 5 is {verdict}.")
        dn = 100 * (r5["unpromoted_novel_after"]["mean"] - r5["unpromoted_novel_before"]["mean"])
        notes.append(f"The price: tau_nov is re-derived after each promotion (it moves by "
                     f"{r5['tau_shift']['mean']:+.2f} on average over a stream) and the classes "
                     "grow, so samples of novel objects not promoted yet are called novel "
                     f"{abs(dn):.1f} points {'less' if dn < 0 else 'more'} often than without "
                     "promotion (same samples).")
        dr = 100 * (r5["orig_recognition_after"]["mean"] - r5["orig_recognition_before"]["mean"])
        notes.append(f"The original classes' samples named right move by {dr:+.1f} points"
                     + (": a promoted class takes some of its neighbours' samples." if dr < 0
                        else "."))
        merged = r5["merged_into_known"]["mean"]
        if merged >= 0.05:
            notes.append(f"{merged:.1f} promotions per repetition (n = 5) name a cluster after an "
                         "original known class (known samples the gate had called novel): they "
                         "join that class, which is why known accuracy can rise.")
    b5 = rows.get(f"{BAYES_PREFIX}5")
    if b5:
        rec = 100 * b5["promoted_recognition"]["mean"]
        d = round(100 * (b5["orig_known_after"]["mean"] - b5["orig_known_before"]["mean"]), 1) + 0.0
        notes.append(f"{BAYES} (its rows, an extra method; its promoted classes keep learning from "
                     f"the samples they recognise, tau_nov is not re-derived): at n = 5, {rec:.1f} % "
                     "of the later samples of promoted objects are recognised with their name "
                     f"(ceiling from a perfect cluster {100 * b5['ideal_recognition']['mean']:.1f} %, "
                     f"bound {100 * b5['all_samples_recognition']['mean']:.1f} %); the original "
                     f"classes' known accuracy moves by {d:+.1f} points; other novel objects' "
                     f"samples still called novel: {_pm(b5['unpromoted_novel_before'])} → "
                     f"{_pm(b5['unpromoted_novel_after'])}.")
        if "joint_recognition" in b5:
            notes.append(_joint_note(BAYES, b5, rec, agg["n_novel_objects"]["mean"]))
        if "promoted_in_own_cluster" in b5:
            own = 100 * b5["promoted_in_own_cluster"]["mean"]
            notes.append(f"Where the rest of them go ({BAYES}, n = 5): {own:.1f} % of a promoted "
                         "object's later samples are called novel in another cluster of the same "
                         "object (its samples are mostly that object's): a second mode of it (in "
                         "this world many objects have two, e.g. two surfaces), which "
                         "becomes part of the class when it holds n samples and is promoted under "
                         "the same name. A perfect cluster of the object's first n samples spans "
                         "both modes (the ceiling column); a Gaussian cluster does not.")
    ra = rows.get("auto")
    if ra:
        notes.append(f"The automatic rule (a cluster of >= {AUTO_MIN} samples no wider than the widest "
                     f"known class, named auto-<id>) promotes {ra['promotions']['mean']:.1f} clusters "
                     f"per stream, covering {ra['promoted_objects']['mean']:.1f} of the novel "
                     f"objects, purity {100 * ra['purity']['mean']:.1f} %; their objects' later "
                     f"samples get one of their auto names {100 * ra['promoted_recognition']['mean']:.1f}"
                     " % of the time (the recognition of an object counts any name it was promoted "
                     "under).")
    notes.append("Promoted recognition is over the samples of an object after its first "
                 "promotion; an object whose samples were split over several clusters may be "
                 "promoted more than once (the later promotions merge into the class).")
    notes.append("Overall accuracy: the share of right decisions over the stream, where an object "
                 "the user has named (at the time of its first promotion) must from then on be "
                 "called known with its name, which the recogniser without promotion never does; "
                 f"without that task the paper's overall accuracy is {_pm(agg['base']['overall'])} "
                 "(every novel sample right when called novel).")
    return with_notes(lines, notes)


def _joint_note(who: str, row: dict[str, Any], rec: float, n_novel: float) -> str:
    """What the joint ceiling at n = 5 says of the target and of the run from real clusters
    (``rec``, %; ``n_novel``, novel objects per stream)."""
    joint = 100 * row["joint_recognition"]["mean"]
    if joint < TARGET:
        verdict = f"below the {TARGET} % target even from perfect clusters"
    else:
        verdict = (f"{joint - TARGET:.1f} points above the {TARGET} % target: reaching it takes "
                   "clusters about as good as perfect ones")
    if rec <= joint:
        real = f"the promotion from real clusters is {joint - rec:.1f} points below it"
    else:
        real = (f"the promotion from real clusters scores {rec:.1f} %, above it, because it scores "
                "only the objects whose clusters reached n "
                f"({row['promoted_objects']['mean']:.1f} of {n_novel:.0f} novel objects on average): "
                "those that cluster well. The ceiling scores every novel object")
    return (f"The joint-ceiling column promotes every novel object from exactly its first n stream "
            f"samples in the one stream, so the classes promoted so far compete for the later "
            f"samples, as they do in the run. At n = 5, {who} then recognise {joint:.1f} % of "
            f"them, {verdict}; {real}.")


def figure(result: dict[str, Any], path: str) -> None:
    """Overall accuracy per tenth of the stream, without promotion and per n."""
    plt = pyplot()
    curves = result["aggregate"]["curves"]
    fig, ax = plt.subplots(figsize=(6.5, 4))
    x = (np.arange(_BINS) + 0.5) * 100 / _BINS
    for n, c in curves.items():
        if n.startswith(BAYES_PREFIX) and n != f"{BAYES_PREFIX}5":
            continue  # the hierarchical Bayes method: its n = 5 row only (readability)
        what = ("automatic rule" if n == "auto" else f"{_mode(n)}, promoted after n = 5"
                if n.startswith(BAYES_PREFIX) else f"promoted after n = {n}")
        line = ax.plot(x, 100 * np.asarray(c["curve"]), marker="o", label=what)
        ax.plot(x, 100 * np.asarray(c["curve_without"]), "--", color=line[0].get_color(),
                label=f"no promotion (same task as {'auto' if n == 'auto' else f'n = {n}'})")
    ax.set_xlabel("stream position (%)")
    ax.set_ylabel("correct decisions in that tenth (%)")
    ax.legend(fontsize=8)
    save_figure(fig, path, TITLE)
