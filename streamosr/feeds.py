"""Pulling sources: replay sources merged by log time, live sources through a bounded queue.

The runner (:mod:`streamosr.runner`) takes its input groups from here; the
determinism and backpressure rules are documented there.
"""

from __future__ import annotations

import heapq
import queue
import threading
from collections.abc import Callable, Iterator
from itertools import chain
from typing import Any

from streamosr.message import Message
from streamosr.operator import Source

__all__ = ["live_chunks", "replay_chunks"]

_END = object()


def replay_chunks(sources: dict[str, Source], chunk_size: int) -> Iterator[dict[str, list[Message]]]:
    """Groups of at most ``chunk_size`` messages from replay ``sources``, merged by log time
    (ties by the order of ``sources``), as ``{source name: messages}``."""
    names = list(sources)
    srcs = list(sources.values())
    if len(srcs) == 1:
        name = names[0]
        for chunk in srcs[0].chunks():  # type: ignore[attr-defined]
            if chunk:
                yield {name: chunk}
        return
    streams = [
        ((m.log_time, k, m) for m in chain.from_iterable(s.chunks()))  # type: ignore[attr-defined]
        for k, s in enumerate(srcs)
    ]
    merged = heapq.merge(*streams, key=lambda t: (t[0], t[1]))
    size = chunk_size
    while True:
        group: dict[str, list[Message]] = {}
        n = 0
        for _, k, m in merged:
            group.setdefault(names[k], []).append(m)
            n += 1
            if n >= size:
                break
        if not n:
            return
        yield group

def live_chunks(sources: dict[str, Source], *, chunk_size: int, queue_size: int, backpressure: str,
                dropped: list[int], stopped: Callable[[], bool]) -> Iterator[dict[str, list[Message]]]:
    """Groups of up to ``chunk_size`` messages from live ``sources``, each pulled in a thread
    through one bounded queue of ``queue_size`` chunks (see :mod:`streamosr.runner` for the
    ``backpressure`` policies); ``dropped`` counts [chunks, messages] dropped; the groups stop
    when ``stopped()`` says so. A source's exception is raised here, in the caller's thread."""
    names = list(sources)
    q: queue.Queue = queue.Queue(maxsize=queue_size)
    done = threading.Event()
    errors: list[BaseException] = []
    remaining = [len(names)]
    lock = threading.Lock()

    def put(item: Any) -> None:
        if backpressure == "block":
            while not done.is_set():
                try:
                    q.put(item, timeout=0.1)
                    return
                except queue.Full:
                    continue
        else:
            while True:
                try:
                    q.put_nowait(item)
                    return
                except queue.Full:
                    try:
                        old = q.get_nowait()
                        if old is not _END and isinstance(old, tuple):
                            dropped[0] += 1
                            dropped[1] += len(old[1])
                    except queue.Empty:
                        pass

    def pump(name: str, src: Source) -> None:
        try:
            for chunk in src.chunks():
                if done.is_set():
                    break
                if chunk:
                    put((name, chunk))
        except BaseException as exc:  # reported in the main thread
            errors.append(exc)
        finally:
            with lock:
                remaining[0] -= 1
                last = remaining[0] == 0
            if last:
                try:
                    q.put(_END, timeout=1.0)
                except queue.Full:
                    pass

    threads = [
        threading.Thread(target=pump, args=(n, sources[n]), name=f"source-{n}", daemon=True)
        for n in names
    ]
    for t in threads:
        t.start()
    try:
        while True:
            if stopped():
                return
            try:
                item = q.get(timeout=0.1)
            except queue.Empty:
                if remaining[0] == 0 and q.empty():
                    break
                continue
            if item is _END:
                break
            group: dict[str, list[Message]] = {}
            name, chunk = item
            group.setdefault(name, []).extend(chunk)
            n = len(chunk)
            while n < chunk_size:
                try:
                    item = q.get_nowait()
                except queue.Empty:
                    break
                if item is _END:
                    yield group
                    return
                name, chunk = item
                group.setdefault(name, []).extend(chunk)
                n += len(chunk)
            yield group
    finally:
        done.set()
        for t in threads:
            t.join(timeout=2.0)
        if errors:
            raise errors[0]
