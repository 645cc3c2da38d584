"""Batch work over a dataset of inputs: one task per input, here or as tasks on ``dask.distributed``.

A command that turns every input (a recording, a bag) into rows of one table runs its per-input
function through :func:`run_batch`. With ``jobs=1`` and no scheduler the inputs are processed one
after another in this process (Dask is not loaded); with ``jobs=N`` they are tasks on a
:class:`distributed.LocalCluster` of ``N`` worker processes bound to 127.0.0.1; with
``scheduler="tcp://HOST:8786"`` they are tasks on an existing cluster. The table is the same,
byte for byte, whatever ran it: its rows are ordered by input (the inputs sorted by name), and each
input's rows in the order its own run wrote them.

Beside the table, ``TABLE.manifest.json`` (:data:`MANIFEST_SUFFIX`) lists the inputs with their
sha256 digests, the rows each gave and the configuration that made them (the pipeline spec and its
digest, the settings changed, the robot profile, the streamosr version). A later run with the same
configuration reuses the rows of every input whose digest is unchanged and processes only the new
and changed ones (and those that failed). A damaged input does not stop the others: its task returns
the reason, and the caller's ``flag`` turns it into a row saying so. After SIGINT / SIGTERM the
work still queued or running is cancelled and the inputs done so far are written to
``TABLE.partial`` (with ``TABLE.partial.manifest.json``, also rewritten every
:data:`SAVE_EVERY_S` while the run goes on); ``resume=True`` continues from there.

Besides a table, a run may write a folder of files, each input's own (``layout="files"``: ``replay``'s
results files, in ``OUT.partial/`` until the run ends), or nothing (``layout="none"``: ``inspect``'s
reports, returned). An input may be a URL fsspec reads (:mod:`streamosr.io.remote`): the tasks read it.

Tasks travel between our own processes (Dask pickles a task's function and arguments and its
result); nothing a user gives is unpickled: inputs are read by the workers as files, the manifest is
JSON and the table CSV.

>>> import tempfile, os
>>> d = tempfile.mkdtemp()
>>> for name in ("b.txt", "a.txt"):
...     _ = open(os.path.join(d, name), "w").write(name)
>>> def task(path, _cfg):
...     return TaskResult(path, rows=[[path, open(path).read().upper()]])
>>> out = os.path.join(d, "t.csv")
>>> ins = [os.path.join(d, n) for n in ("b.txt", "a.txt")]
>>> s = run_batch(ins, out, task=task, columns=["input", "text"], config={"v": 1}, quiet=True)
>>> print(open(out).read().replace(d + os.sep, ""), end="")
input,text
a.txt,A.TXT
b.txt,B.TXT
>>> s.processed, s.reused
(2, 0)
>>> run_batch(ins, out, task=task, columns=["input", "text"], config={"v": 1}, quiet=True).reused
2
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from streamosr.errors import Interrupted, UserError
from streamosr.io.outfile import write_text
from streamosr.io.remote import is_url, url_digest

__all__ = ["MANIFEST_SUFFIX", "BatchSummary", "TaskResult", "broadcast", "dask_cluster", "digest", "manifest_path", "record_table",
           "run_batch"]

MANIFEST_SUFFIX = ".manifest.json"
PARTIAL_SUFFIX = ".partial"
#: the partial table is rewritten after an input completes, at most this often (and at a stop)
SAVE_EVERY_S = 2.0
FORMAT = "streamosr-dataset/1"


@dataclass
class TaskResult:
    """What one input's task gives back: its rows (strings, in the table's columns), or why it failed."""

    input: str
    rows: list[list[str]] = field(default_factory=list)
    error: str | None = None  #: the input could not be processed (damaged, unreadable): the reason
    warning: str | None = None  #: processed, with a warning (e.g. a damaged tail was skipped)
    info: dict[str, Any] = field(default_factory=dict)  #: per-input figures (samples, ...) for the summary
    files: dict[str, bytes] = field(default_factory=dict)  #: files layout: the input's output files, by name


@dataclass
class BatchSummary:
    """What :func:`run_batch` did: inputs processed here and reused, failures, figures per input."""

    out: str
    manifest: str
    inputs: list[str]
    processed: int
    reused: int
    failed: dict[str, str]
    warnings: dict[str, str]
    info: dict[str, dict[str, Any]]
    wall_s: float
    workers: int
    dashboard: str | None = None
    reused_inputs: list[str] = field(default_factory=list)  #: the inputs whose outputs were kept
    files: dict[str, dict[str, str]] = field(default_factory=dict)  #: files layout: input -> {name: sha256}

    def figures(self) -> dict[str, Any]:
        """What every batch command's summary reports of the run (its ``--json`` keys)."""
        return {"manifest": self.manifest, "inputs": len(self.inputs), "processed": self.processed,
                "reused": self.reused, "failed": self.failed, "workers": self.workers,
                "dashboard": self.dashboard}


def _ours(name: str) -> bool:
    """A file a run may leave in an input folder (a table, a manifest, a temporary): not the input."""
    return name.startswith(".") or name.endswith((".csv", ".partial", MANIFEST_SUFFIX, ".md", ".npz"))


def digest(path: str) -> str:
    """sha256 of a file's bytes, or of a folder's files (their relative names and digests, sorted;
    tables, manifests and hidden files left there are not part of it). A URL's digest is
    :func:`streamosr.io.remote.url_digest`'s (its content's sha256, or the file system's checksum).

    >>> import tempfile
    >>> p = os.path.join(tempfile.mkdtemp(), "x")
    >>> _ = open(p, "wb").write(b"abc")
    >>> digest(p)[:16]
    'ba7816bf8f01cfea'
    """
    if is_url(path):
        return url_digest(path, skip=_ours)
    p = Path(path)
    try:
        if p.is_dir():
            h = hashlib.sha256()
            for f in sorted(q for q in p.rglob("*") if q.is_file() and not _ours(q.name)):
                h.update(f"{f.relative_to(p).as_posix()}\0{digest(str(f))}\n".encode())
            return h.hexdigest()
        h = hashlib.sha256()
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    except OSError as exc:
        raise UserError(f"{path}: cannot read input ({exc.strerror or exc})") from None


def manifest_path(table: str) -> str:
    """The manifest beside a table: ``features.csv`` -> ``features.csv.manifest.json``."""
    return table + MANIFEST_SUFFIX


def _load_previous(table: str, columns: list[str], config: dict[str, Any], key: str) -> dict[str, tuple[str, list[list[str]]]]:
    """{input: (digest, rows)} of a previous run's table and manifest made with the same config."""
    man_path = manifest_path(table)
    if not (os.path.isfile(table) and os.path.isfile(man_path)):
        return {}
    try:
        with open(man_path) as f:
            man = json.load(f)
        if man.get("format") != FORMAT or man.get("config") != config or man.get("columns") != columns:
            return {}
        with open(table, newline="") as f:
            reader = csv.reader(f)
            if next(reader, None) != columns:
                return {}
            col = columns.index(key)
            grouped: dict[str, list[list[str]]] = {}
            for row in reader:
                if len(row) == len(columns):
                    grouped.setdefault(row[col], []).append(row)
    except (OSError, ValueError, csv.Error, AttributeError):
        return {}  # unreadable or not ours: everything is processed again
    out = {}
    for entry in man.get("inputs", []):
        name = entry.get("input")
        rows = grouped.get(name, [])
        if entry.get("status") == "ok" and len(rows) == entry.get("rows"):
            out[name] = (str(entry.get("sha256") or entry.get("checksum")), rows)
    return out


def _is_sha256(d: str) -> bool:
    return len(d) == 64 and all(c in "0123456789abcdef" for c in d)


def _json_safe(obj: Any) -> Any:
    """``obj`` with what JSON cannot hold (NaN, numpy numbers, tuples) made plain."""
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str | int):
        return obj
    try:
        v = float(obj)
    except (TypeError, ValueError):
        return str(obj)
    return None if math.isnan(v) or math.isinf(v) else v


def _write_csv(path: str, columns: list[str], rows: Sequence[list[str]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    w.writerows(rows)
    write_text(path, buf.getvalue())


class _Board:
    """Inputs done / failed / left and the throughput, on the progress bar (if any)."""

    def __init__(self, progress: Any, total: int):
        self.progress, self.total, self.done, self.failed, self.t0 = progress, total, 0, 0, time.perf_counter()
        self._show()

    def add(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        self._show()

    def _show(self) -> None:
        if self.progress is None:
            return
        dt = time.perf_counter() - self.t0
        rate = f", {self.done / dt:.2f} inputs/s" if self.done and dt > 0 else ""
        self.progress.update(self.done, self.total)
        self.progress.describe(f"{self.done - self.failed} done, {self.failed} failed, "
                               f"{self.total - self.done} left{rate}")


#: run in each local worker process as it starts (Dask's preload: the text of a module)
_IGNORE_SIGINT = "import signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"


def _dask_client(jobs: int, scheduler: str | None) -> tuple[Any, Any]:
    # deferred: dask.distributed is loaded only by a run with --jobs N > 1 or --scheduler
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({exc})") from None
    # loopback only, on free ports (the scheduler's HTTP routes included: the dashboard's pages need bokeh)
    # the workers ignore SIGINT: a Ctrl-C reaches the whole process group, and this process cancels
    # the work and stops the cluster (no traceback from every worker)
    cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                           preload=[_IGNORE_SIGINT])
    return Client(cluster), cluster


@contextlib.contextmanager
def dask_cluster(jobs: int, scheduler: str | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: of a LocalCluster of ``jobs`` processes on 127.0.0.1 (closed on
    leaving), or of the cluster at ``scheduler``; None when ``jobs`` is 1 and no scheduler is given."""
    if jobs <= 1 and not scheduler:
        yield None
        return
    client, cluster = _dask_client(jobs, scheduler)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def broadcast(client: Any, values: list[Any]) -> list[Any]:
    """``values`` on every worker of ``client``, as futures under keys of their own.

    ``client.scatter`` names data by a hash of its content by default. Scattering the same arrays
    again while the futures of an earlier scatter are being released (one batch of tasks after
    another over the same data) gives the new futures the old keys, whose release then reaches the
    scheduler after the new scatter: the workers drop the data and the new tasks are cancelled for
    "lost dependencies". Fresh keys (``hash=False``) keep each batch's data its own.
    """
    return client.scatter(values, broadcast=True, hash=False)


def _dashboard(client: Any, local: bool) -> str | None:
    """The dashboard's address, if one is served (a local cluster's only with bokeh installed)."""
    # deferred: a lookup only where a cluster runs
    import importlib.util

    if local and importlib.util.find_spec("bokeh") is None:
        return None
    try:
        services = client.scheduler_info().get("services", {})
    except Exception:  # the address is a courtesy: never fail a run over it
        return None
    return client.dashboard_link if "dashboard" in services else None


#: where a run's outputs go: one table (``out``, CSV), one folder of files per input (``out``), none
LAYOUTS = ("table", "files", "none")


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _write_bytes(path: str, data: bytes) -> None:
    """``data`` to ``path`` through a temporary name (never a half file under the final name)."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(data)
        os.replace(tmp, p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"{p}: cannot write ({exc.strerror or exc})") from None


def _file_sha(path: Path) -> str | None:
    try:
        return _sha256(path.read_bytes())
    except OSError:
        return None


def _load_previous_files(folder: str, config: dict[str, Any], where: Sequence[str]) -> dict[str, tuple[str, dict[str, Any]]]:
    """{input: (digest, its manifest entry)} of a previous files-layout run made with the same config
    whose files are all still there, unchanged (looked for in the folders ``where``, in order)."""
    try:
        with open(manifest_path(folder)) as f:
            man = json.load(f)
        if man.get("format") != FORMAT or man.get("config") != config or man.get("layout") != "files":
            return {}
        entries = list(man.get("inputs", []))
    except (OSError, ValueError, AttributeError):
        return {}  # unreadable or not ours: everything is processed again
    out = {}
    for entry in entries:
        if not isinstance(entry, dict) or entry.get("status") != "ok" or not isinstance(entry.get("files"), dict):
            continue
        found = {}
        for name, sha in entry["files"].items():
            loc = next((d for d in where if _file_sha(Path(d) / name) == sha), None)
            if loc is None:
                break
            found[name] = loc
        else:
            out[str(entry.get("input"))] = (str(entry.get("sha256") or entry.get("checksum")), {**entry, "_at": found})
    return out


def run_batch(inputs: Sequence[str], out: str | None, *, task: Callable[[str, Any], TaskResult],
              columns: list[str] | None = None, config: dict[str, Any] | None = None, task_args: Any = None,
              key: str | None = None, flag: Callable[[str, str], list[str]] | None = None, jobs: int = 1,
              scheduler: str | None = None, resume: bool = False, label: str = "batch", progress: Any = None,
              quiet: bool = False, layout: str = "table",
              names_of: Callable[[str], Sequence[str]] | None = None) -> BatchSummary:
    """Run ``task(input, task_args)`` for every input not already done and write the outputs.

    ``layout`` says what is written (:data:`LAYOUTS`):

    - ``"table"``: one CSV table ``out``; ``columns`` is its header, ``key`` the column naming each
      row's input (default: the first), ``flag(input, reason)`` the row of an input whose task failed
      (default: none);
    - ``"files"``: ``out`` is a folder; each task's :attr:`TaskResult.files` (names in that folder,
      unique over the inputs) are written there and its :attr:`TaskResult.info` (JSON) is kept in the
      manifest, so that the summary of an input reused later is at hand; while the run goes on the
      files are written to ``out.partial/`` and moved into ``out`` when it ends; ``names_of(input)``
      (optional) names the files an input's task writes: a kept input's must be those;
    - ``"none"``: nothing is written (no manifest, nothing reused): the results are the summary's.

    ``config`` is whatever besides an input's bytes decides its outputs (a manifest made with another
    one reuses nothing). Raises :class:`~streamosr.errors.Interrupted` after SIGINT / SIGTERM, having
    written ``out.partial`` and its manifest with the inputs done (``"none"``: nothing); the
    exception's ``batch`` attribute is the :class:`BatchSummary` of the inputs done.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}; got {layout!r}")
    config = dict(config or {})
    columns = list(columns or [])
    if layout == "table":
        if not out or not columns:
            raise ValueError("layout 'table' needs out and columns")
        key = key or columns[0]
    elif layout == "files" and not out:
        raise ValueError("layout 'files' needs out (a folder)")
    names = sorted(dict.fromkeys(str(i) for i in inputs))
    digests = {name: digest(name) for name in names} if layout != "none" else {n: "" for n in names}
    partial = (out or "") + PARTIAL_SUFFIX
    previous: dict[str, tuple[str, Any]] = {}
    old_files: dict[str, Any] = {}  # files layout: the finished run's entries (their files are ours)
    if layout == "table":
        assert out is not None and key is not None
        if resume:
            if not os.path.isfile(manifest_path(partial)) and not os.path.isfile(manifest_path(out)):
                raise UserError(f"--resume: no interrupted run to continue ({manifest_path(partial)} not found)")
            previous.update(_load_previous(out, columns, config, key))
            previous.update(_load_previous(partial, columns, config, key))
        else:
            previous.update(_load_previous(out, columns, config, key))
    elif layout == "files":
        assert out is not None
        if resume and not os.path.isfile(manifest_path(partial)) and not os.path.isfile(manifest_path(out)):
            raise UserError(f"--resume: no interrupted run to continue ({manifest_path(partial)} not found)")
        old_files = _load_previous_files(out, config, [out])
        previous.update(old_files)
        if resume:
            previous.update(_load_previous_files(partial, config, [partial, out]))
    rows: dict[str, list[list[str]]] = {}
    results: dict[str, TaskResult] = {}
    files_of: dict[str, dict[str, str]] = {}  # files layout: input -> {file name: sha256}
    at: dict[str, dict[str, str]] = {}  # files layout: input -> {file name: the folder it is in now}
    kept_info: dict[str, dict[str, Any]] = {}
    for name in names:
        if name in previous and previous[name][0] == digests[name]:
            if layout == "files" and names_of is not None and \
                    sorted(previous[name][1]["files"]) != sorted(names_of(name)):
                continue  # its output's name changed (another input of the same name came): made again
            if layout == "table":
                rows[name] = previous[name][1]
            else:
                entry = previous[name][1]
                rows[name] = []
                files_of[name], at[name] = dict(entry["files"]), dict(entry["_at"])
                kept_info[name] = dict(entry.get("summary") or {})
    todo = [n for n in names if n not in rows]
    reused_names = [n for n in names if n in rows]
    t0 = time.perf_counter()
    board = _Board(progress, len(todo))
    workers, dashboard = 1, None
    last_saved = [-math.inf]

    def write_manifest(path: str, done: list[str], complete: bool) -> None:
        if layout == "table":
            _write_manifest(path, names=done, digests=digests, rows=rows, results=results, columns=columns,
                            config=config, complete=complete)
        else:
            _write_manifest(path, names=done, digests=digests, rows=rows, results=results, columns=columns,
                            config=config, complete=complete, files=files_of,
                            summaries={n: results[n].info if n in results else kept_info.get(n, {}) for n in done})

    def save_partial() -> list[str]:
        done = [n for n in names if n in rows]
        if layout == "table":
            _write_csv(partial, columns, [r for n in done for r in rows[n]])
        if layout != "none":
            write_manifest(partial, done, complete=False)
        last_saved[0] = time.perf_counter()
        return done

    def take(res: TaskResult) -> None:
        results[res.input] = res
        if layout == "files":
            files_of[res.input], at[res.input] = {}, {}
            if res.error is None:
                for fname, data in res.files.items():
                    _write_bytes(os.path.join(partial, fname), data)
                    files_of[res.input][fname], at[res.input][fname] = _sha256(data), partial
            res.files = {}  # written: not kept in memory
            res.info = _json_safe(res.info)  # as the manifest keeps it for a later run
            rows[res.input] = []
        elif res.error is None or res.rows:  # a failed input's own rows are flagged by its task
            rows[res.input] = res.rows
        else:
            rows[res.input] = [flag(res.input, res.error)] if flag else []
        board.add(res.error is not None)
        if layout != "none" and time.perf_counter() - last_saved[0] >= SAVE_EVERY_S:
            save_partial()  # what a crash of this process would lose

    def summary() -> BatchSummary:
        info = {n: kept_info[n] for n in names if n in kept_info}
        info.update({n: r.info for n, r in results.items()})
        return BatchSummary(
            out=out or "", manifest=manifest_path(out) if out and layout != "none" else "", inputs=names,
            processed=len(results), reused=len(reused_names),
            failed={n: r.error for n, r in results.items() if r.error is not None},
            warnings={n: r.warning for n, r in results.items() if r.warning},
            info={n: info[n] for n in names if n in info}, wall_s=time.perf_counter() - t0,
            workers=workers, dashboard=dashboard, reused_inputs=reused_names, files=files_of)

    client = cluster = futures = None
    try:
        if todo and (jobs > 1 or scheduler):
            client, cluster = _dask_client(jobs, scheduler)
            workers = len(client.scheduler_info().get("workers", {})) or jobs
            dashboard = _dashboard(client, local=cluster is not None)
            if not quiet:
                where = f"Dask scheduler {client.scheduler.address}" + (f", dashboard {dashboard}" if dashboard else "")
                print(f"streamosr: {label}: {len(todo)} input(s) as tasks on {where} ({workers} worker(s))",
                      file=sys.stderr)
            # deferred: as above (only with Dask)
            from distributed import as_completed
            from distributed.scheduler import KilledWorker

            futures = {client.submit(task, name, task_args, key=f"{label}-{digests[name][:16]}-{i}", pure=False): name
                       for i, name in enumerate(todo)}
            for fut in as_completed(list(futures)):
                try:
                    take(fut.result())
                except KilledWorker as exc:  # the input took down every worker it was given to
                    take(TaskResult(futures[fut], error=f"its task killed the workers that ran it ({exc})"))
        else:
            for name in todo:
                take(task(name, task_args))
    except (KeyboardInterrupt, Interrupted) as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else 2
        if client is not None and futures:
            client.cancel(list(futures))
        done = save_partial()
        if layout == "none":
            account = f"with {len(done)} of {len(names)} input(s) done"
        else:
            account = (f"with {len(done)} of {len(names)} input(s) done; wrote {partial} and "
                       f"{manifest_path(partial)} (continue with --resume)")
        stop = Interrupted(signum, account)
        stop.batch = summary()  # type: ignore[attr-defined]
        raise stop from None
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    if layout == "table":
        assert out is not None
        _write_csv(out, columns, [r for n in names for r in rows[n]])
        write_manifest(out, names, complete=True)
    elif layout == "files":
        assert out is not None
        _finish_folder(out, partial, names=names, at=at, files_of=files_of, old=old_files)
        write_manifest(out, names, complete=True)
    if layout != "none":
        for stale in (partial, manifest_path(partial)):
            if os.path.isdir(stale):
                shutil.rmtree(stale, ignore_errors=True)
            else:
                Path(stale).unlink(missing_ok=True)
    return summary()


def _finish_folder(out: str, partial: str, *, names: list[str], at: dict[str, dict[str, str]],
                   files_of: dict[str, dict[str, str]], old: dict[str, Any]) -> None:
    """Move a files-layout run's new files from ``partial`` into ``out``; remove the files of the
    previous run (``old``: its manifest's entries) that no input of this one has any more."""
    Path(out).mkdir(parents=True, exist_ok=True)
    Path(manifest_path(out)).unlink(missing_ok=True)  # out is changing: it is not a finished run's until the end
    for name in names:
        for fname, where in at.get(name, {}).items():
            if where != out:
                os.replace(os.path.join(where, fname), os.path.join(out, fname))
    keep = {f for n in names for f in files_of.get(n, {})}
    for entry in old.values():
        for fname in entry[1].get("files", {}):
            if fname not in keep:
                Path(out, fname).unlink(missing_ok=True)


def record_table(table: str, inputs: Sequence[str], *, columns: list[str], config: dict[str, Any],
                 key: str | None = None) -> None:
    """Write the manifest of a table made otherwise (one input run in this process), so that a
    later :func:`run_batch` over a dataset holding these inputs reuses their rows."""
    key = key or columns[0]
    names = sorted(dict.fromkeys(str(i) for i in inputs))
    with open(table, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header != columns:
            raise ValueError(f"{table}: header {header} is not {columns}")
        rows: dict[str, list[list[str]]] = {n: [] for n in names}
        for row in reader:
            rows.setdefault(row[columns.index(key)], []).append(row)
    _write_manifest(table, names=names, digests={n: digest(n) for n in names}, rows=rows, results={},
                    columns=columns, config=config, complete=True)


def _write_manifest(table: str, *, names: list[str], digests: dict[str, str], rows: dict[str, list[list[str]]],
                    results: dict[str, TaskResult], columns: list[str], config: dict[str, Any],
                    complete: bool, files: dict[str, dict[str, str]] | None = None,
                    summaries: dict[str, dict[str, Any]] | None = None) -> None:
    entries = []
    for name in names:
        res = results.get(name)
        d = digests[name]
        entry: dict[str, Any] = {"input": name, **({"sha256": d} if _is_sha256(d) else {"checksum": d})}
        if files is None:
            entry["rows"] = len(rows[name])
        entry["status"] = "failed" if res is not None and res.error is not None else "ok"
        if res is not None and res.error is not None:
            entry["reason"] = res.error
        if res is not None and res.warning:
            entry["warning"] = res.warning
        if files is not None:
            entry["files"] = dict(files.get(name, {}))
            entry["summary"] = _json_safe((summaries or {}).get(name, {}))
        entries.append(entry)
    man: dict[str, Any] = {"format": FORMAT}
    if files is None:
        man.update({"table": os.path.basename(table), "complete": complete, "config": config, "columns": columns})
    else:
        man.update({"folder": os.path.basename(table), "layout": "files", "complete": complete, "config": config})
    man["inputs"] = entries
    write_text(manifest_path(table), json.dumps(man, indent=1, sort_keys=False) + "\n")
