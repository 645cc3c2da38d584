"""Pipeline graphs: built from a TOML spec or in Python, validated before anything runs.

A spec names steps, their operator, their settings and their inputs::

    [pipeline]
    name = "example"

    [steps.source]
    operator = "mcap-source"
    settings = { paths = ["recordings/sample.mcap"] }

    [steps.out]
    operator = "jsonl-sink"
    inputs = ["source"]
    on_error = "skip"
    settings = { path = "out.jsonl" }

``inputs`` may name the virtual step ``dead_letter``: it carries every message a
step under ``on_error = "skip"`` could not process. Relative file paths written in a spec
(settings declared as paths: sources' ``paths``, sinks' ``path``, ``train_features``, ...) are
relative to the spec's folder, or to ``base = "FOLDER"`` in its ``[pipeline]`` table (itself
relative to the spec's folder); paths given in overrides (``--set``) are the user's, as typed.

>>> p = Pipeline("demo")
>>> _ = p.add("a", "passthrough", inputs=["b"])
>>> _ = p.add("b", "passthrough", inputs=["a"])
>>> for problem in p.problems():
...     print(problem)
cycle between steps: a -> b -> a
the pipeline has no source step
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from streamosr.errors import ConfigError, SpecError, UserError
from streamosr.operator import Operator, Source
from streamosr.registry import resolve

__all__ = ["BuiltPipeline", "DEAD_LETTER", "Pipeline", "Step", "parse_override"]

DEAD_LETTER = "dead_letter"
_STEP_KEYS = {"operator", "inputs", "settings", "on_error", "description"}
_POLICIES = ("fail", "skip")


@dataclass
class Step:
    """One node: a name, an operator (name, path or class), settings, inputs, error policy."""

    name: str
    operator: str | type[Operator]
    settings: dict[str, Any] = field(default_factory=dict)
    inputs: list[str] = field(default_factory=list)
    on_error: str = "fail"

    @property
    def operator_name(self) -> str:
        return self.operator if isinstance(self.operator, str) else self.operator.__name__


@dataclass
class BuiltPipeline:
    """Validated steps with their operator instances, in topological order."""

    name: str
    steps: dict[str, Step]
    operators: dict[str, Operator]
    order: list[str]

    @property
    def sources(self) -> list[str]:
        return [s for s in self.order if isinstance(self.operators[s], Source)]

    def children(self, name: str) -> list[str]:
        return [s for s in self.order if name in self.steps[s].inputs]


class Pipeline:
    """A mutable pipeline description; :meth:`build` validates and instantiates it."""

    def __init__(self, name: str = "pipeline", *, source: str | None = None):
        self.name = name
        self.source = source
        self.steps: dict[str, Step] = {}
        self._spec_problems: list[str] = []

    # -- construction -------------------------------------------------------
    def add(
        self,
        name: str,
        operator: str | type[Operator],
        *,
        inputs: list[str] | tuple[str, ...] = (),
        on_error: str = "fail",
        **settings: Any,
    ) -> Pipeline:
        """Add a step; returns ``self`` for chaining."""
        if name in self.steps:
            self._spec_problems.append(f"step {name!r} is defined twice")
        self.steps[name] = Step(name, operator, dict(settings), list(inputs), on_error)
        return self

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any], *, source: str | None = None) -> Pipeline:
        """Build from a parsed spec (the TOML document as a dict)."""
        meta = spec.get("pipeline", {})
        name = meta.get("name", Path(source).stem if source else "pipeline") if isinstance(meta, dict) else "pipeline"
        p = cls(str(name), source=source)
        base = _base(meta, source, p._spec_problems)
        unknown_top = sorted(set(spec) - {"pipeline", "steps"})
        for key in unknown_top:
            p._spec_problems.append(f"unknown top-level table {key!r} (expected 'pipeline' and 'steps')")
        steps = spec.get("steps")
        if not isinstance(steps, dict) or not steps:
            p._spec_problems.append("the spec has no steps (expected [steps.NAME] tables)")
            return p
        for sname, body in steps.items():
            if not isinstance(body, dict):
                p._spec_problems.append(f"step {sname!r} must be a table, got {type(body).__name__}")
                continue
            for key in sorted(set(body) - _STEP_KEYS):
                p._spec_problems.append(
                    f"step {sname!r}: unknown key {key!r} (expected one of {', '.join(sorted(_STEP_KEYS))};"
                    " operator settings go under 'settings')"
                )
            op = body.get("operator")
            if not isinstance(op, str) or not op:
                p._spec_problems.append(f"step {sname!r}: 'operator' must be a name or module:Class path, got {op!r}")
                continue
            inputs = body.get("inputs", [])
            if isinstance(inputs, str):
                inputs = [inputs]
            if not isinstance(inputs, list) or not all(isinstance(i, str) for i in inputs):
                p._spec_problems.append(f"step {sname!r}: 'inputs' must be a list of step names, got {inputs!r}")
                inputs = []
            settings = body.get("settings", {})
            if not isinstance(settings, dict):
                p._spec_problems.append(f"step {sname!r}: 'settings' must be a table, got {settings!r}")
                settings = {}
            p.steps[sname] = Step(sname, op, _relative_to(base, op, dict(settings)), list(inputs),
                                  body.get("on_error", "fail"))
        return p

    @classmethod
    def from_toml(cls, path: str | Path, overrides: list[str] | None = None) -> Pipeline:
        """Read a TOML spec; ``overrides`` are ``step.setting=value`` strings."""
        path = Path(path)
        try:
            text = path.read_text()
        except FileNotFoundError:
            raise UserError(f"{path}: pipeline spec not found") from None
        except OSError as exc:
            raise UserError(f"{path}: cannot read pipeline spec ({exc.strerror or exc})") from None
        try:
            spec = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SpecError([f"invalid TOML: {exc}"], source=str(path)) from None
        p = cls.from_dict(spec, source=str(path))
        for ov in overrides or []:
            p.set(ov)
        return p

    def set(self, override: str) -> None:
        """Apply one ``step.setting=value`` override (value parsed as TOML, else a string).

        A dotted setting sets a key inside a table setting (``step.table.key=value``; the
        tables on the way are made if missing):

        >>> p = Pipeline("x")
        >>> _ = p.add("rec", "open-set-recogniser", inputs=["x"])
        >>> p.set("rec.settings.clusterer_settings.alpha=1.0")
        >>> p.steps["rec"].settings
        {'settings': {'clusterer_settings': {'alpha': 1.0}}}
        """
        step, setting, value = parse_override(override)
        if step not in self.steps:
            raise UserError(
                f"--set {override!r}: no step {step!r} (steps: {', '.join(self.steps) or 'none'})"
            )
        *tables, key = setting.split(".")
        where = self.steps[step].settings
        for i, name in enumerate(tables):
            inner = where.setdefault(name, {})
            if not isinstance(inner, dict):
                raise UserError(f"--set {override!r}: {step}.{'.'.join(tables[:i + 1])} is not a table "
                                f"(it is {inner!r})")
            where[name] = inner = dict(inner)  # a copy: the spec's own table is not changed in place
            where = inner
        where[key] = value

    # -- validation -----------------------------------------------------------
    def problems(self) -> list[str]:
        """Every problem, one message each (empty when the pipeline is valid)."""
        return self._check()[0]

    def _check(self) -> tuple[list[str], dict[str, Operator], list[str]]:
        problems = list(self._spec_problems)
        classes: dict[str, type[Operator]] = {}
        for s in self.steps.values():
            if s.name == DEAD_LETTER:
                problems.append(f"step name {DEAD_LETTER!r} is reserved for the dead-letter output")
                continue
            try:
                classes[s.name] = s.operator if isinstance(s.operator, type) else resolve(s.operator)
            except LookupError as exc:
                problems.append(f"step {s.name!r}: {exc}")
            if s.on_error not in _POLICIES:
                problems.append(f"step {s.name!r}: on_error must be one of {', '.join(_POLICIES)}; got {s.on_error!r}")
        for s in self.steps.values():
            cls = classes.get(s.name)
            for i in s.inputs:
                if i != DEAD_LETTER and i not in self.steps:
                    problems.append(f"step {s.name!r}: input {i!r} is not a step (dangling input)")
            if cls is None:
                continue
            if issubclass(cls, Source) and s.inputs:
                problems.append(f"step {s.name!r} ({s.operator_name}) is a source and takes no inputs; got {s.inputs}")
            if not issubclass(cls, Source) and not s.inputs:
                problems.append(f"step {s.name!r} ({s.operator_name}) is not a source and has no inputs (missing input)")
        order, cyclic = _toposort(self.steps)
        if cyclic:
            problems.append("cycle between steps: " + " -> ".join(cyclic))
        if self.steps and classes and not any(issubclass(c, Source) for c in classes.values()):
            problems.append("the pipeline has no source step")
        ops: dict[str, Operator] = {}
        for name, cls in classes.items():
            try:
                ops[name] = cls.build(name, self.steps[name].settings)
            except ConfigError as exc:
                problems.append(str(exc))
            except UserError as exc:
                problems.append(f"step {name!r}: {exc}")
        return problems, ops, order

    def build(self) -> BuiltPipeline:
        """Validate and instantiate; raises :class:`SpecError` listing every problem."""
        problems, ops, order = self._check()
        if problems:
            raise SpecError(problems, source=self.source)
        return BuiltPipeline(self.name, dict(self.steps), ops, order)


def _base(meta: Any, source: str | None, problems: list[str]) -> Path | None:
    """The folder a spec's relative paths start from: ``[pipeline] base`` (relative to the spec's
    folder), else the spec's folder; None for a spec that is no file (nothing is resolved)."""
    if source is None:
        return None
    here = Path(source).resolve().parent
    base = meta.get("base") if isinstance(meta, dict) else None
    if base is None:
        return here
    if not isinstance(base, str) or not base:
        problems.append(f"[pipeline] base must be a folder (relative to the spec's folder); got {base!r}")
        return here
    return (here / base).resolve()


def _relative_to(base: Path | None, operator: str, settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` with their relative paths (settings declared ``Param(path=True)``) joined to ``base``.

    >>> import os
    >>> _relative_to(Path("/specs"), "mcap-source", {"paths": ["a.mcap", "/abs.mcap", "-"]})["paths"]
    ['/specs/a.mcap', '/abs.mcap', '-']
    """
    if base is None:
        return settings
    try:
        params = resolve(operator).params
    except Exception:  # an unknown operator: reported when the pipeline is checked
        return settings

    def join(v: Any) -> Any:
        if isinstance(v, str) and v not in ("", "-") and not Path(v).is_absolute():
            return str(base / v)
        return v

    for key, value in settings.items():
        par = params.get(key)
        if par is not None and getattr(par, "path", False):
            settings[key] = [join(v) for v in value] if isinstance(value, list) else join(value)
    return settings


def _toposort(steps: Mapping[str, Step]) -> tuple[list[str], list[str]]:
    """Kahn's algorithm in declaration order; returns (order, a cycle or [])."""
    indeg = {n: sum(1 for i in s.inputs if i in steps) for n, s in steps.items()}
    children: dict[str, list[str]] = {n: [] for n in steps}
    for n, s in steps.items():
        for i in s.inputs:
            if i in steps:
                children[i].append(n)
    ready = [n for n in steps if indeg[n] == 0]
    order: list[str] = []
    while ready:
        n = ready.pop(0)
        order.append(n)
        for c in children[n]:
            indeg[c] -= 1
            if indeg[c] == 0:
                ready.append(c)
    if len(order) == len(steps):
        return order, []
    # find one cycle among the remaining nodes
    remaining = {n for n in steps if n not in order}
    start = next(n for n in steps if n in remaining)
    path, seen = [start], {start}
    while True:
        nxt = next(i for i in steps[path[-1]].inputs if i in remaining)
        if nxt in seen:
            cyc = path[path.index(nxt):] + [nxt]
            return order, list(reversed(cyc))
        path.append(nxt)
        seen.add(nxt)


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split ``step.setting=value``; the value is TOML if it parses, else a string.

    >>> parse_override("cluster.alpha=0.5")
    ('cluster', 'alpha', 0.5)
    >>> parse_override("src.paths=['a.mcap']")
    ('src', 'paths', ['a.mcap'])
    >>> parse_override("out.path=results.mcap")
    ('out', 'path', 'results.mcap')
    """
    key, sep, raw = text.partition("=")
    step, dot, setting = key.strip().partition(".")
    if not sep or not dot or not step or not setting:
        raise UserError(f"--set {text!r}: expected STEP.SETTING=VALUE")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return step, setting, value
