"""Plain data (as YAML gives it) into the schema's dataclasses, every problem found at once.

Each value is converted to its field's type and held to its field's range, choices and
"must exist"; a problem is recorded under its dotted key path (with a did-you-mean for a
misspelled key or choice) and the walk goes on, so one pass reports everything wrong with a
file. Values set by an override (`overrides`) arrive wrapped in `Override` and are read as
YAML values, with relative paths against the current directory.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from automata.config.problems import Problem


@dataclass(slots=True)
class Context:
    """One conversion's state: where relative paths resolve, and the problems found so far."""

    base_dir: Path
    problems: list[Problem] = field(default_factory=list)

    def report(self, key: str, message: str) -> None:
        self.problems.append(Problem(key, message))


class OverrideSection(dict[str, Any]):
    """A section that exists only because an override named a key inside it."""


@dataclass(frozen=True, slots=True)
class Override:
    """A value set by an override rather than the file (converted with the cwd as base)."""

    value: object


class Invalid(Exception):
    """A leaf value that cannot be used (caught by `build`, which records the key)."""


def _join(prefix: str, name: object) -> str:
    return f"{prefix}.{name}" if prefix else str(name)


def _suggestion(word: str, allowed: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(allowed), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _describe(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, int | float):
        return f"{value!r} (a number)"
    if isinstance(value, str):
        return f"{value!r} (a string)"
    if isinstance(value, list | tuple):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


def schema_fields(cls: type) -> dict[str, dataclasses.Field[Any]]:
    """A section's keys by name (``Config.source`` is not a key)."""
    return {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}


def build(cls: type, raw: object, prefix: str, ctx: Context) -> Any:
    fields = schema_fields(cls)
    allowed = ", ".join(fields)
    if raw is None:
        raw = {}  # a section with every line commented out: all defaults
    if not isinstance(raw, dict):
        where = "must be" if prefix else "the top level must be"
        ctx.report(prefix, f"{where} a mapping of keys ({allowed}), got {_describe(raw)}")
        return cls()
    hints = typing.get_type_hints(cls)
    values = {}
    for name, value in raw.items():
        key = _join(prefix, name)
        if not isinstance(name, str) or name not in fields:
            by_override = isinstance(value, Override | OverrideSection)
            origin = " (set by an override)" if by_override else ""
            ctx.report(
                key,
                f"unknown key{origin}{_suggestion(str(name), fields)} (allowed here: {allowed})",
            )
            continue
        try:
            values[name] = _convert(hints[name], value, key, fields[name].metadata, ctx)
        except Invalid as e:
            ctx.report(key, str(e))
    return cls(**values)


def _is_text_type(tp: Any) -> bool:
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return len(inner) == 1 and _is_text_type(inner[0])
    if typing.get_origin(tp) is Literal:
        return all(isinstance(a, str) for a in args)
    return tp in (str, Path)


def _from_override(tp: Any, value: object) -> object:
    if not isinstance(value, str):
        return value
    optional = typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in (
        typing.get_args(tp)
    )
    if optional and value.strip() in ("null", "~"):
        return None
    if _is_text_type(tp):
        return value
    try:
        return yaml.safe_load(value)
    except yaml.YAMLError as e:
        raise Invalid(f"override value {value!r} is not a valid YAML value: {e}") from e


def _convert(tp: Any, value: object, key: str, meta: Any, ctx: Context) -> Any:
    if isinstance(value, Override):
        if dataclasses.is_dataclass(tp):
            raise Invalid(f"an override must name one key inside the section (e.g. {key}.port)")
        value = _from_override(tp, value.value)
        return _convert(tp, value, key, meta, Context(Path.cwd(), ctx.problems))
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, key, ctx)  # type: ignore[arg-type]
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _convert(inner, value, key, meta, ctx)
    if origin is Literal:
        allowed = ", ".join(repr(a) for a in args)
        if not isinstance(value, str) or value not in args:
            hint = _suggestion(value, map(str, args)) if isinstance(value, str) else ""
            raise Invalid(f"{_describe(value)} is not allowed{hint} (allowed: {allowed})")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise Invalid(f"expected a list, got {_describe(value)}")
        items = []
        for i, v in enumerate(value):
            try:
                items.append(_convert(args[0], v, f"{key}[{i}]", {}, ctx))
            except Invalid as e:
                ctx.report(f"{key}[{i}]", str(e))
        return tuple(items)
    if tp is Path:
        return _convert_path(value, meta, ctx)
    if tp is bool:
        if not isinstance(value, bool):
            raise Invalid(f"expected true or false, got {_describe(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise Invalid(f"expected a string, got {_describe(value)}")
        if meta.get("nonempty") and not value.strip():
            raise Invalid("must not be empty")
        return value
    if tp in (int, float):
        return convert_number(tp, value, meta)
    raise TypeError(f"{key}: config type {tp!r} is not supported by the loader")


def _convert_path(value: object, meta: Any, ctx: Context) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise Invalid(f"expected a path (a non-empty string), got {_describe(value)}")
    p = Path(value).expanduser()
    resolved = p if p.is_absolute() else (ctx.base_dir / p).resolve()
    if meta.get("must_exist") and not resolved.is_file():
        how = "" if p.is_absolute() else f" ({value!r} resolved against {ctx.base_dir})"
        state = "is not a file" if resolved.exists() else "does not exist"
        raise Invalid(f"{resolved} {state}{how}")
    return resolved


def convert_number(tp: type, value: object, meta: Any) -> float | int:
    whole = tp is int
    # bool is an int in Python; `rate_hz: yes` is a mistake, not 1.
    if isinstance(value, bool) or not isinstance(value, int | float):
        wanted = "a whole number" if whole else "a number"
        raise Invalid(f"expected {wanted}, got {_describe(value)}")
    if value != value or value in (float("inf"), float("-inf")):
        raise Invalid(f"must be finite, got {value!r}")
    if whole and not float(value).is_integer():
        raise Invalid(f"expected a whole number, got {value!r}")
    number: float | int = int(value) if whole else float(value)
    choices = meta.get("choices")
    if choices is not None and number not in choices:
        raise Invalid(f"{value!r} is not allowed (allowed: {', '.join(str(c) for c in choices)})")
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and number < lo) or (hi is not None and number > hi):
        if lo is not None and hi is not None:
            rule = f"allowed: {lo:g} to {hi:g}"
        elif lo is not None:
            rule = f"allowed: at least {lo:g}"
        else:
            rule = f"allowed: at most {hi:g}"
        raise Invalid(f"{value!r} is out of range ({rule})")
    return number
