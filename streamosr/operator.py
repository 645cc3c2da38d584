"""The operator contract.

An operator receives a :class:`~streamosr.message.Message` and emits zero or
more messages through the ``emit`` callable; at end of stream ``flush`` emits
what is still pending. All state round-trips through ``snapshot()`` /
``restore()`` as JSON-serialisable values and numpy arrays (saved as npz; never
pickle). Settings are declared in ``params`` and validated when built.

>>> class Scale(Operator):
...     '''Multiply numeric payloads.'''
...     name = "scale"
...     params = {"factor": Param(float, 2.0, interval=(0, None))}
...     def process(self, msg, emit):
...         emit(msg.with_payload(msg.payload * self.factor))
>>> op = Scale(factor=3)
>>> out = []
>>> op.process(Message("/x", 0, 2.0), out.append)
>>> out[0].payload
6.0
>>> Scale(factor=-1)
Traceback (most recent call last):
...
streamosr.errors.ConfigError: setting 'factor' must be a float >= 0; got -1 (int)
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any, ClassVar

from streamosr.errors import ConfigError
from streamosr.message import Message
from streamosr.params import Configurable, Param

__all__ = ["Emit", "Operator", "Param", "PushSource", "Sink", "Source", "collect"]

Emit = Callable[[Message], None]


class Operator(Configurable):
    """Base class of every pipeline step.

    Subclasses set ``name`` (the registry name), ``params`` (settings) and
    implement :meth:`process`. Construction is :class:`~streamosr.params.Configurable`'s:
    settings are checked from ``params`` and then by :meth:`validate` (cross-setting
    checks, nothing else); :meth:`setup` builds the runtime state. Override :meth:`process_batch` for a vectorised
    path, :meth:`flush` to emit pending results at end of stream, and
    :meth:`snapshot` / :meth:`restore` when the operator holds state.
    """

    name: ClassVar[str] = ""
    params: ClassVar[dict[str, Param]] = {}
    owner_in_errors: ClassVar[bool] = False  # the pipeline names the step instead
    #: True when :meth:`snapshot` returns containers and arrays of its own, which later
    #: processing never changes: the runner's rollback checkpoints then keep it as it is instead
    #: of deep-copying it (the contract suite checks the claim)
    snapshot_copies: ClassVar[bool] = False
    #: ``step_name`` is set by the pipeline builder (for messages and counters).
    step_name: str = ""

    def validate(self) -> None:
        """Cross-setting checks only (no state): raise :class:`ConfigError`. Default: nothing.

        The contract suite checks that calling it again changes no attribute."""

    def setup(self) -> None:
        """Allocate the runtime state from the validated settings (called once, after
        :meth:`validate`; :meth:`restore` may then replace it). Default: nothing."""

    @classmethod
    def build(cls, step: str, settings: dict[str, Any]) -> Operator:
        """Build with ``settings``; errors name ``step``."""
        try:
            op = cls(**settings)
        except ConfigError as exc:
            raise exc.in_step(step) from None
        op.step_name = step
        return op

    def warm_up(self) -> None:
        """Do now the one-off work the first message would otherwise pay for (compiling a
        kernel, loading it from a cache), so that a live runner can do it before it subscribes
        and the first data is not held up behind it. It must not change what the operator
        computes: a warmed-up operator gives what a fresh one gives (the contract suite checks
        it). Default: nothing."""

    # -- data path ---------------------------------------------------------
    def process(self, msg: Message, emit: Emit) -> None:  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__}.process")

    @property
    def vectorised(self) -> bool:
        """True when :meth:`process_batch` is more than a loop over :meth:`process`: the runner
        then hands it each batch whole and, under ``on_error="skip"``, rolls a failing batch back
        (else it calls :meth:`process` per message, and an error names the message). Default:
        whether the class overrides :meth:`process_batch`."""
        return type(self).process_batch is not Operator.process_batch

    def process_batch(self, msgs: list[Message], emit: Emit) -> None:
        """Process many messages in order. Override for a vectorised path."""
        process = self.process
        for m in msgs:
            process(m, emit)

    def flush(self, emit: Emit) -> None:
        """End of stream: emit whatever is pending. Default: nothing."""

    def close(self) -> None:
        """Release resources (files, sockets). Called once, after flush."""

    # -- state -------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """All state as JSON values and numpy arrays. Default: stateless."""
        return {}

    def restore(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`snapshot` returned."""
        if state:
            raise ValueError(f"{type(self).__name__} is stateless but got state {sorted(state)}")

    def stats(self) -> dict[str, Any]:
        """Operator-specific counters shown with ``--stats`` (e.g. skipped topics)."""
        return {}

    # -- the contract ---------------------------------------------------------
    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """Settings and messages for the contract suite (:func:`streamosr.testing.check_operator`).

        Return a :class:`streamosr.testing.Case`; ``tmp_path`` is a folder for
        files. ``None`` (the default) means no case: the suite asks for one.
        """
        return None



class Source(Operator):
    """A step with no inputs that produces messages.

    :meth:`chunks` yields lists of messages in non-decreasing log time (the
    runner merges several sources by log time). ``live`` sources are pulled
    through a bounded queue (a class default a source may override per instance in
    :meth:`setup`, as ``zenoh-source`` with ``direct`` does). ``position()`` says where
    the source is, so that a run can resume.
    """

    live: bool = False

    def open(self) -> None:
        """Acquire resources; called once before the first :meth:`chunks`."""

    def chunks(self) -> Iterator[list[Message]]:  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__}.chunks")

    def process(self, msg: Message, emit: Emit) -> None:
        raise TypeError(f"source {self.step_name or self.name!r} takes no inputs")

    def stop(self) -> None:
        """Ask a live source to stop producing (from a signal handler)."""

    def position(self) -> dict[str, Any]:
        return {}


class PushSource(Source):
    """A live source that can be fed from outside instead of pulled.

    A dispatcher that owns the subscriptions (one thread serving many pipelines, e.g. the live
    worker's zenoh hub) drives it: :meth:`attach` once, in place of :meth:`open`; then, for
    what the subscriptions received, :meth:`convert` gives the messages to feed through the
    runner (:meth:`streamosr.runner.Runner.feed`), and :meth:`tick`, called every few tens of
    milliseconds, gives what its timers produce (silences, an item held too long) and whether
    its stream is over. :meth:`chunks` stays the pull path of the same source (``streamosr run``).
    Its state (positions, held items) is in :meth:`snapshot` / :meth:`restore` as any operator's,
    and the contract suite checks the push path: give the case ``items`` (and ``feed``, what
    :meth:`attach` gets).
    """

    def attach(self, feed: Any) -> None:
        """Be fed by ``feed``'s owner (:meth:`convert`, :meth:`tick`) instead of opening
        subscriptions of one's own. Default: nothing to attach to."""

    def convert(self, items: Sequence[Any]) -> list[Message]:  # pragma: no cover - abstract
        """The messages for ``items`` received by the dispatcher, in the order to feed them."""
        raise NotImplementedError(f"{type(self).__name__}.convert")

    def tick(self) -> tuple[list[Message], bool]:
        """Timers: (the messages they produce now, whether the stream is over). Default: none."""
        return [], False


class Sink(Operator):
    """A step that writes its inputs somewhere and emits nothing by default."""


def collect(op: Operator, msgs: list[Message], *, flush: bool = True) -> list[Message]:
    """Run ``op`` over ``msgs`` (then flush) and return what it emitted.

    >>> class Double(Operator):
    ...     name = "double"
    ...     def process(self, msg, emit):
    ...         emit(msg); emit(msg)
    >>> len(collect(Double(), [Message("/a", 0, 1)]))
    2
    """
    out: list[Message] = []
    op.process_batch(list(msgs), out.append)
    if flush:
        op.flush(out.append)
    return out
