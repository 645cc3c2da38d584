"""Exceptions. Every user-facing error names what was wrong, where, what was
expected and what came.

A :class:`UserError` is a mistake a user can fix (a missing file, a bad spec, a
bad value): the CLI prints it as one line and exits with code 2.
"""

from __future__ import annotations

__all__ = ["ConfigError", "DamagedInput", "DataError", "Interrupted", "SpecError", "StepError", "NotFittedError", "UserError", "ignore_interrupts", "signal_name"]


class UserError(Exception):
    """A mistake the user can fix; shown as one line, exit code 2."""

    exit_code = 2


class ConfigError(UserError, ValueError):
    """An operator setting is invalid.

    >>> str(ConfigError("alpha", "a float in [0, 1]", -1, step="cluster"))
    "step 'cluster': setting 'alpha' must be a float in [0, 1]; got -1 (int)"
    """

    def __init__(self, setting: str, expected: str, got: object, *, step: str | None = None):
        self.setting, self.expected, self.got, self.step = setting, expected, got, step
        where = f"step {step!r}: " if step else ""
        super().__init__(
            f"{where}setting {setting!r} must be {expected}; got {got!r} ({type(got).__name__})"
        )

    def in_step(self, step: str) -> ConfigError:
        """The same error, naming ``step``."""
        return ConfigError(self.setting, self.expected, self.got, step=step)


class SpecError(UserError):
    """A pipeline spec is invalid; ``problems`` lists one message per problem."""

    def __init__(self, problems: list[str], source: str | None = None):
        self.problems = list(problems)
        self.source = source
        head = f"{source}: " if source else ""
        if len(self.problems) == 1:
            msg = head + self.problems[0]
        else:
            msg = head + f"{len(self.problems)} problems in the pipeline spec:\n" + "\n".join(
                f"  - {p}" for p in self.problems
            )
        super().__init__(msg)


class DataError(UserError):
    """Input data (a file, a topic) is damaged or not what was expected."""


class DamagedInput(DataError):
    """A source met damaged input (its ``on_damage`` is ``"error"``) after emitting everything
    readable: what was computed from it is flushed, and the sinks keep their ``.partial`` files.
    A command adds what it wrote and how to keep it (``on_damage = "warn"``), then ``hint`` (the
    source's own way to mend the input, if any: ``convert --repair`` for a bag); ``report`` is the
    damage alone, without that account (what a dataset's per-input task reports)."""

    report: str = ""
    hint: str = ""


class NotFittedError(ValueError, AttributeError):
    """A model used before it was fitted: a programmer's mistake, not the user's (as
    scikit-learn's); the CLI does not report it as bad input (exit 1, a bug, if it escapes)."""


class StepError(RuntimeError):
    """An operator raised while processing a message under the ``fail`` policy."""

    def __init__(self, step: str, message_topic: str, log_time: int, cause: BaseException):
        self.step, self.topic, self.log_time, self.cause = step, message_topic, log_time, cause
        super().__init__(
            f"step {step!r} failed on a message of topic {message_topic!r} at log time "
            f"{log_time} ns: {type(cause).__name__}: {cause}"
        )


def signal_name(signum: int) -> str:
    """``SIGINT`` for 2, ``SIGTERM`` for 15.

    >>> signal_name(2), signal_name(15)
    ('SIGINT', 'SIGTERM')
    """
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Interrupted(BaseException):
    """A command was stopped by SIGINT or SIGTERM.

    ``account`` says where it stopped and what it wrote; the CLI prints it as
    one line on stderr and exits with ``128 + signum`` (130 for SIGINT, 143 for
    SIGTERM). An interrupted command never reports itself finished. Like
    :class:`KeyboardInterrupt` it is not an :class:`Exception`, so no
    ``except Exception`` on the way swallows it.

    >>> e = Interrupted(2, "at log time 5 ns; wrote f.csv.partial (3 rows)")
    >>> str(e), e.exit_code
    ('interrupted by SIGINT at log time 5 ns; wrote f.csv.partial (3 rows)', 130)
    """

    def __init__(self, signum: int, account: str = "", *, details: dict | None = None,
                 json_emitted: bool = False):
        self.signum = int(signum)
        self.json_emitted = json_emitted  # the command already printed its (partial) JSON result
        self.account = account
        self.details = dict(details or {})
        self.exit_code = 128 + self.signum
        sep = "" if account.startswith((";", ",")) else " "
        super().__init__(f"interrupted by {signal_name(self.signum)}" + (f"{sep}{account}" if account else ""))


def ignore_interrupts() -> None:
    """Initializer of worker processes: SIGINT / SIGTERM are the parent's to handle.

    A Ctrl-C reaches every process of the terminal's group; workers that ignore
    it print no traceback, and the parent stops the pool and reports.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
