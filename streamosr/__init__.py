"""streamosr: a streaming dataflow engine over recorded logs and live topics.

The engine knows nothing of haptics: it moves :class:`Message` objects (a
topic, an integer nanosecond log time and a payload, typically a numpy batch)
through a graph of :class:`Operator` steps built from a declarative spec.
Operators are found by name through the ``streamosr.operators`` entry point
group, or by a ``module:Class`` path.

>>> from streamosr import Message
>>> Message("/force", 1_000_000, {"n": 3}).topic
'/force'
"""

from streamosr.errors import ConfigError, SpecError, StepError, UserError
from streamosr.message import DeadLetter, Message
from streamosr.operator import Operator, Param, PushSource, Sink, Source
from streamosr.pipeline import Pipeline, Step
from streamosr.runner import Runner, RunResult

__all__ = [
    "ConfigError",
    "DeadLetter",
    "Message",
    "Operator",
    "Param",
    "Pipeline",
    "PushSource",
    "RunResult",
    "Runner",
    "Sink",
    "Source",
    "SpecError",
    "Step",
    "StepError",
    "UserError",
]

__version__ = "0.1.0"
