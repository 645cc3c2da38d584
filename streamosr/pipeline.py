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

A spec's ``[params]`` table declares parameters: a name with its default (``seed = 0``), or a
table ``{ default = ..., doc = "..." }`` (no ``default``: the parameter is required). Step
settings name them as ``"${name}"``: a whole value keeps the parameter's type, inside a longer
string it is interpolated (``"$${"`` writes a literal ``${``). Values given when the spec is read
(``--param name=value``, ``Pipeline.from_toml(spec, params={...})``) are the user's, as typed; a
default naming a path is relative to the spec's folder, as every path written in it. A step with
``enabled = false`` (usually ``enabled = "${flag}"``) is left out, and so is its name from other
steps' inputs::

    [params]
    recording = { default = ["recordings/sample.mcap"], doc = "MCAP recordings to read" }
    out = "out.jsonl"

    [steps.source]
    operator = "mcap-source"
    settings = { paths = "${recording}" }

>>> p = Pipeline("demo")
>>> _ = p.add("a", "passthrough", inputs=["b"])
>>> _ = p.add("b", "passthrough", inputs=["a"])
>>> for problem in p.problems():
...     print(problem)
cycle between steps: a -> b -> a
the pipeline has no source step
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from streamosr.errors import ConfigError, SpecError, UserError
from streamosr.operator import Operator, Source
from streamosr.registry import resolve

__all__ = ["BuiltPipeline", "DEAD_LETTER", "Pipeline", "SpecParam", "Step", "parse_override", "parse_param"]

DEAD_LETTER = "dead_letter"
_STEP_KEYS = {"operator", "inputs", "settings", "on_error", "description", "enabled"}
_PARAM_KEYS = {"default", "doc"}
_REF = re.compile(r"\$\$\{|\$\{([^}]*)\}")
_REQUIRED = object()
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

    def operator_class(self) -> type[Operator]:
        """The operator's class (a name or path resolved by the registry; :class:`LookupError`
        for one it does not know)."""
        return self.operator if isinstance(self.operator, type) else resolve(self.operator)


@dataclass(frozen=True)
class SpecParam:
    """One parameter of a spec's ``[params]`` table: its default (none: required) and doc."""

    name: str
    default: Any = _REQUIRED
    doc: str = ""

    @property
    def required(self) -> bool:
        return self.default is _REQUIRED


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
        #: the spec's ``[params]``, as declared (the values given are in the steps' settings)
        self.parameters: dict[str, SpecParam] = {}
        #: what commands changed after the spec was read (:meth:`configure`, :meth:`replace`, ...)
        self.rewrites: list[str] = []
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
    def from_dict(cls, spec: Mapping[str, Any], *, source: str | None = None,
                  params: Mapping[str, Any] | None = None) -> Pipeline:
        """Build from a parsed spec (the TOML document as a dict); ``params`` fill its ``[params]``.

        An unknown or missing parameter is a :class:`UserError` naming the spec and the parameter.
        """
        meta = spec.get("pipeline", {})
        name = meta.get("name", Path(source).stem if source else "pipeline") if isinstance(meta, dict) else "pipeline"
        p = cls(str(name), source=source)
        base = _base(meta, source, p._spec_problems)
        unknown_top = sorted(set(spec) - {"pipeline", "params", "steps"})
        for key in unknown_top:
            p._spec_problems.append(f"unknown top-level table {key!r} (expected 'pipeline', 'params' and 'steps')")
        p.parameters = _declared(spec.get("params", {}), p._spec_problems)
        values = _values(p.parameters, dict(params or {}), source)
        steps = spec.get("steps")
        if not isinstance(steps, dict) or not steps:
            p._spec_problems.append("the spec has no steps (expected [steps.NAME] tables)")
            return p
        disabled: set[str] = set()
        for sname, body in steps.items():
            if not isinstance(body, dict):
                p._spec_problems.append(f"step {sname!r} must be a table, got {type(body).__name__}")
                continue
            for key in sorted(set(body) - _STEP_KEYS):
                p._spec_problems.append(
                    f"step {sname!r}: unknown key {key!r} (expected one of {', '.join(sorted(_STEP_KEYS))};"
                    " operator settings go under 'settings')"
                )
            enabled = _fill(body.get("enabled", True), values, f"step {sname!r}: enabled", source)[0]
            if not isinstance(enabled, bool):
                p._spec_problems.append(f"step {sname!r}: 'enabled' must be true or false, got {enabled!r}")
            elif not enabled:
                disabled.add(sname)
                continue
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
            filled = _settings(base, op, settings, values, sname, source)
            p.steps[sname] = Step(sname, op, filled, list(inputs), body.get("on_error", "fail"))
        for s in p.steps.values():
            s.inputs = [i for i in s.inputs if i not in disabled]
        return p

    @classmethod
    def from_toml(cls, path: str | Path, overrides: list[str] | None = None, *,
                  params: Mapping[str, Any] | None = None) -> Pipeline:
        """Read a TOML spec; ``params`` fill its ``[params]``; ``overrides`` are ``step.setting=value``
        strings, applied after."""
        path = Path(path)
        spec = _read(path)
        p = cls.from_dict(spec, source=str(path), params=params)
        for ov in overrides or []:
            p.set(ov)
        return p

    @staticmethod
    def declared(path: str | Path) -> dict[str, SpecParam]:
        """The ``[params]`` a spec file declares (``streamosr run SPEC --help-params``)."""
        problems: list[str] = []
        out = _declared(_read(Path(path)).get("params", {}), problems)
        if problems:
            raise SpecError(problems, source=str(path))
        return out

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

    # -- rewriting: a command adapting a spec to its inputs ----------------------
    # Each rewrite is a named graph operation, checked here and recorded in ``rewrites``; the
    # pipeline that runs is :meth:`to_dict` / :meth:`to_toml` (``--print-spec`` on the commands),
    # which ``streamosr run`` runs as it is.
    def _step(self, name: str, why: str) -> Step:
        if name not in self.steps:
            raise UserError(f"{self.source + ': ' if self.source else ''}{why}: the pipeline has no step "
                            f"{name!r} (steps: {', '.join(self.steps) or 'none'})")
        return self.steps[name]

    def configure(self, name: str, *, keep: bool = False, **settings: Any) -> None:
        """Set settings of step ``name`` (``keep``: only those it does not have yet).

        >>> p = Pipeline("x").add("s", "passthrough", inputs=["a"], seed=1)
        >>> p.configure("s", seed=7); p.configure("s", keep=True, seed=9, path="p")
        >>> p.steps["s"].settings, p.rewrites
        ({'seed': 7, 'path': 'p'}, ['s: seed = 7', "s: path = 'p'"])
        """
        step = self._step(name, "configure")
        for key, value in settings.items():
            if keep and key in step.settings:
                continue
            step.settings = {**step.settings, key: value}
            self.rewrites.append(f"{name}: {key} = {value!r}")

    def replace(self, name: str, operator: str | type[Operator], **settings: Any) -> None:
        """Step ``name`` becomes ``operator`` with exactly ``settings`` (its inputs and consumers kept).

        >>> p = Pipeline("x").add("source", "zenoh-source", topic_format="/{kind}")
        >>> p.replace("source", "mcap-source", paths=["a.mcap"])
        >>> p.steps["source"].operator, p.steps["source"].settings, p.rewrites
        ('mcap-source', {'paths': ['a.mcap']}, ['source: zenoh-source -> mcap-source'])
        """
        step = self._step(name, f"replace with {operator!r}")
        self.rewrites.append(f"{name}: {step.operator_name} -> "
                             f"{operator if isinstance(operator, str) else operator.__name__}")
        self.steps[name] = Step(name, operator, dict(settings), list(step.inputs), step.on_error)

    def insert_before(self, step: str, name: str, operator: str | type[Operator], *,
                      on_error: str = "fail", **settings: Any) -> None:
        """A new step ``name`` between ``step`` and its inputs: it takes them, ``step`` takes it.

        >>> p = Pipeline("x").add("src", "mcap-source").add("decode", "passthrough", inputs=["src"])
        >>> p.insert_before("decode", "trials", "passthrough")
        >>> p.steps["trials"].inputs, p.steps["decode"].inputs, p.rewrites
        (['src'], ['trials'], ['trials (passthrough) before decode'])
        """
        target = self._step(step, f"insert {name!r} before it")
        self.add(name, operator, inputs=list(target.inputs), on_error=on_error, **settings)
        self.steps[step] = Step(step, target.operator, target.settings, [name], target.on_error)
        self.rewrites.append(f"{name} ({self.steps[name].operator_name}) before {step}")

    def remove(self, *names: str) -> None:
        """Remove steps; the steps reading them no longer do.

        >>> p = Pipeline("x").add("a", "mcap-source").add("b", "passthrough", inputs=["a"])
        >>> _ = p.add("c", "passthrough", inputs=["a", "b"])
        >>> p.remove("b"); list(p.steps), p.steps["c"].inputs
        (['a', 'c'], ['a'])
        """
        for name in names:
            self._step(name, "remove")
        gone = set(names)
        self.steps = {k: s for k, s in self.steps.items() if k not in gone}
        for k, s in self.steps.items():
            if gone & set(s.inputs):
                self.steps[k] = Step(k, s.operator, s.settings, [i for i in s.inputs if i not in gone], s.on_error)
        self.rewrites.extend(f"{name}: removed" for name in names)

    def expand(self, name: str, steps: list[Step], outputs: list[str]) -> None:
        """Step ``name`` becomes the sub-graph ``steps``: the steps that read ``name`` read
        ``outputs`` (steps of it) in its place.

        >>> p = Pipeline("x").add("src", "mcap-source").add("dec", "passthrough", inputs=["src"])
        >>> _ = p.add("out", "passthrough", inputs=["dec"])
        >>> p.expand("dec", [Step("dec-a", "passthrough", inputs=["src"]),
        ...                  Step("dec-b", "passthrough", inputs=["src"])], outputs=["dec-a", "dec-b"])
        >>> list(p.steps), p.steps["out"].inputs
        (['src', 'out', 'dec-a', 'dec-b'], ['dec-a', 'dec-b'])
        """
        self._step(name, "expand")
        new = {s.name for s in steps}
        if not set(outputs) <= new:
            raise ValueError(f"expand {name!r}: outputs {sorted(set(outputs) - new)} are not among its steps")
        del self.steps[name]
        for k, s in self.steps.items():
            if name in s.inputs:
                i = s.inputs.index(name)
                self.steps[k] = Step(k, s.operator, s.settings, s.inputs[:i] + list(outputs) + s.inputs[i + 1:],
                                     s.on_error)
        for s in steps:
            self.add(s.name, s.operator, inputs=list(s.inputs), on_error=s.on_error, **s.settings)
        self.rewrites.append(f"{name}: expanded into {', '.join(s.name for s in steps)}")

    # -- the spec that runs ---------------------------------------------------
    def to_dict(self, *, base: str | Path | None = None) -> dict[str, Any]:
        """The pipeline as a spec document (what :meth:`from_dict` reads): every parameter filled
        in, every rewrite applied. Relative paths in it are relative to ``base`` (the folder
        they were given from: by default this process's working folder), written as ``[pipeline] base``.

        >>> p = Pipeline("x").add("s", "mcap-source", paths=["a.mcap"])
        >>> doc = p.to_dict(base="/data")
        >>> doc["pipeline"], doc["steps"]["s"]
        ({'name': 'x', 'base': '/data'}, {'operator': 'mcap-source', 'settings': {'paths': ['a.mcap']}})
        """
        steps: dict[str, Any] = {}
        for s in self.steps.values():
            op = s.operator if isinstance(s.operator, str) else f"{s.operator.__module__}:{s.operator.__qualname__}"
            body: dict[str, Any] = {"operator": op}
            if s.inputs:
                body["inputs"] = list(s.inputs)
            if s.on_error != "fail":
                body["on_error"] = s.on_error
            settings = {k: _plain(v, f"step {s.name!r}: setting {k!r}") for k, v in s.settings.items() if v is not None}
            if settings:
                body["settings"] = settings
            steps[s.name] = body
        return {"pipeline": {"name": self.name, "base": str(Path(base or Path.cwd()).resolve())}, "steps": steps}

    def to_toml(self, *, base: str | Path | None = None) -> str:
        """:meth:`to_dict` as TOML text, headed by the rewrites that made it from its spec."""
        import tomli_w  # deferred: only --print-spec writes TOML

        head = [f"# the pipeline that runs: {self.source or self.name}" + (", rewritten:" if self.rewrites else "")]
        head += [f"#   {r}" for r in self.rewrites]
        return "\n".join(head) + "\n" + tomli_w.dumps(self.to_dict(base=base))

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
                classes[s.name] = s.operator_class()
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


def _plain(value: Any, what: str) -> Any:
    """A setting as TOML writes it: tuples as lists, paths as strings, numpy scalars and arrays as
    Python numbers and lists; None (a default) is left out of tables."""
    if isinstance(value, dict):
        return {str(k): _plain(v, f"{what}.{k}") for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_plain(v, what) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (str, bool, int, float)):
        return value
    if hasattr(value, "tolist"):
        return _plain(value.tolist(), what)
    raise UserError(f"{what}: {type(value).__name__} {value!r} cannot be written in a spec")


def _read(path: Path) -> dict[str, Any]:
    """A spec file's TOML document; :class:`UserError` when it cannot be read or parsed."""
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
    return spec


def _declared(table: Any, problems: list[str]) -> dict[str, SpecParam]:
    """The ``[params]`` table: ``name = default`` or ``name = { default = ..., doc = "..." }``."""
    if not isinstance(table, dict):
        problems.append(f"[params] must be a table of parameters, got {table!r}")
        return {}
    out: dict[str, SpecParam] = {}
    for name, body in table.items():
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", name):
            problems.append(f"parameter {name!r}: a name is letters, digits, '_' and '-'")
            continue
        if isinstance(body, dict):
            for key in sorted(set(body) - _PARAM_KEYS):
                problems.append(f"parameter {name!r}: unknown key {key!r} (expected default, doc; "
                                "a table default is written default = {{...}})")
            doc = body.get("doc", "")
            if not isinstance(doc, str):
                problems.append(f"parameter {name!r}: 'doc' must be a string, got {doc!r}")
                doc = ""
            out[name] = SpecParam(name, body.get("default", _REQUIRED), doc)
        else:
            out[name] = SpecParam(name, body)
    return out


def _values(declared: Mapping[str, SpecParam], given: dict[str, Any], source: str | None) -> dict[str, tuple[Any, bool]]:
    """Each parameter's value and whether it was given (else its default); one-line errors."""
    where = f"{source}: " if source else ""
    names = ", ".join(declared) or "none"
    for name in given:
        if name not in declared:
            raise UserError(f"{where}parameter {name!r} is not declared (parameters: {names})")
    out: dict[str, tuple[Any, bool]] = {}
    for name, par in declared.items():
        if name in given:
            out[name] = (given[name], True)
        elif par.required:
            raise UserError(f"{where}parameter {name!r} has no default: give it (--param {name}=VALUE)"
                            + (f"; {par.doc}" if par.doc else ""))
        else:
            out[name] = (par.default, False)
    return out


def _fill(value: Any, values: Mapping[str, tuple[Any, bool]], what: str, source: str | None) -> tuple[Any, bool]:
    """``value`` with its ``${name}`` references filled in; and whether a given value went in.

    >>> _fill("${n}", {"n": (3, True)}, "x", None)
    (3, True)
    >>> _fill("run-${n}.csv, $${n}", {"n": (3, False)}, "x", None)
    ('run-3.csv, ${n}', False)
    """
    if isinstance(value, list):
        parts = [_fill(v, values, what, source) for v in value]
        return [v for v, _ in parts], any(g for _, g in parts)
    if isinstance(value, dict):
        items = {k: _fill(v, values, f"{what}.{k}", source) for k, v in value.items()}
        return {k: v for k, (v, _) in items.items()}, any(g for _, g in items.values())
    if not isinstance(value, str) or "${" not in value:
        return value, False
    given = False

    def lookup(name: str) -> Any:
        nonlocal given
        if name not in values:
            where = f"{source}: " if source else ""
            raise UserError(f"{where}{what}: ${{{name}}} names no parameter "
                            f"(parameters: {', '.join(values) or 'none; declare them in [params]'})")
        v, g = values[name]
        given = given or g
        return v

    whole = _REF.fullmatch(value)
    if whole and whole.group(1) is not None:
        return lookup(whole.group(1)), given

    def text(m: re.Match[str]) -> str:
        if m.group(1) is None:
            return "${"
        v = lookup(m.group(1))
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (str, int, float)):
            return str(v)
        raise UserError(f"{f'{source}: ' if source else ''}{what}: ${{{m.group(1)}}} inside a longer string "
                        f"must be a string or number; got {v!r}")

    return _REF.sub(text, value), given


def _settings(base: Path | None, operator: str, settings: dict[str, Any], values: Mapping[str, tuple[Any, bool]],
              step: str, source: str | None) -> dict[str, Any]:
    """A step's settings with parameters filled in and its relative paths (settings declared
    ``Param(path=True)``) joined to ``base``: the spec's own paths and defaults, not given values.

    >>> _settings(Path("/specs"), "mcap-source", {"paths": ["a.mcap", "/abs.mcap", "-"]}, {}, "s", None)["paths"]
    ['/specs/a.mcap', '/abs.mcap', '-']
    >>> _settings(Path("/specs"), "mcap-source", {"paths": "${r}"}, {"r": (["a.mcap"], True)}, "s", None)["paths"]
    ['a.mcap']
    """
    out: dict[str, Any] = {}
    paths = _path_settings(operator) if base is not None else set()
    for key, raw in settings.items():
        what = f"step {step!r}: setting {key!r}"
        if key in paths and isinstance(raw, list):
            parts = [_fill(v, values, what, source) for v in raw]
            out[key] = [v if given else _join(base, v) for v, given in parts]
            continue
        value, given = _fill(raw, values, what, source)
        if key in paths and not given:
            value = [_join(base, v) for v in value] if isinstance(value, list) else _join(base, value)
        out[key] = value
    return out


def _path_settings(operator: str) -> set[str]:
    try:
        params = resolve(operator).params
    except Exception:  # an unknown operator: reported when the pipeline is checked
        return set()
    return {k for k, par in params.items() if getattr(par, "path", False)}


def _join(base: Path | None, v: Any) -> Any:
    if base is not None and isinstance(v, str) and v not in ("", "-") and not Path(v).is_absolute():
        return str(base / v)
    return v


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


def parse_param(text: str) -> tuple[str, Any]:
    """Split ``name=value`` (``--param``); the value is TOML if it parses, else a string.

    >>> parse_param("seed=3"), parse_param("out=r.mcap"), parse_param("paths=['a.mcap']")
    (('seed', 3), ('out', 'r.mcap'), ('paths', ['a.mcap']))
    """
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise UserError(f"--param {text!r}: expected NAME=VALUE")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return name, value
