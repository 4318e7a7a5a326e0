"""The generic configuration loader: dataclass sections built from plain mappings with one-line
errors, attribute docstrings, ``--set`` parsing and the resolved sections an artifact records.

A library below the stages (it imports nothing of the package but the error types): each stage
uses :func:`stage_config`, :mod:`e2eplan.config` (the ``Params`` aggregate on top) builds its
sections with :func:`build`. Moved here from :mod:`e2eplan.config`, which re-exports every name.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
import textwrap
import types
import typing
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from e2eplan.errors import ConfigError


# --------------------------------------------------------------------------- docs


@lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass: field name → the string literal after it."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            src = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(src).body[0].body  # type: ignore[attr-defined]
        for node, nxt in zip(body, body[1:]):
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant):
                    if isinstance(nxt.value.value, str):
                        docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def describe(obj: Any, prefix: str = "") -> list[tuple[str, Any, str]]:
    """(key, value, doc) for every leaf field of a config object."""
    rows: list[tuple[str, Any, str]] = []
    docs = field_docs(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            rows += describe(value, key + ".")
        else:
            rows.append((key, value, docs.get(f.name, "")))
    return rows


# --------------------------------------------------------------------------- building


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def _coerce(key: str, tp: Any, value: Any) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(key, arg, value)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{key}: invalid value {value!r}")
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{key}: must be one of {list(typing.get_args(tp))}, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
            return tuple(_coerce(f"{key}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value)))
        inner = args[0] if args else Any
        out = [_coerce(f"{key}[{i}]", inner, v) for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if tp is Any:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{key}: expected an integer, got {value!r}")
        if not -(2**63) <= value < 2**63:  # seeds and counts are stored as int64
            raise ConfigError(f"{key}: {value} does not fit a 64-bit integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a section (mapping), got {value!r}")
        return build(tp, value, key + ".")
    raise ConfigError(f"{key}: unsupported field type {_type_name(tp)}")


def _check_range(key: str, value: Any, checks: dict[str, Any]) -> None:
    if value is None:
        return
    if "choices" in checks and value not in checks["choices"]:
        raise ConfigError(f"{key}: must be one of {list(checks['choices'])}, got {value!r}")
    for name, op, word in (("ge", "__ge__", ">="), ("gt", "__gt__", ">"), ("le", "__le__", "<="), ("lt", "__lt__", "<")):
        if name in checks and not getattr(value, op)(checks[name]):
            raise ConfigError(f"{key}: must be {word} {checks[name]}, got {value!r}")


def build(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a (partial) mapping, checking keys, types and ranges."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in fields]
    if unknown:
        known = ", ".join(sorted(fields))
        raise ConfigError(f"unknown key '{prefix}{unknown[0]}' (known in this section: {known})")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}{name}"
        tp = hints[name]
        if dataclasses.is_dataclass(tp) and isinstance(value, dict):
            # a partial section starts from this field's own default (its default_factory may
            # differ from the class defaults), then takes the given keys
            base = getattr_default(fields[name])
            unknown_nested = [k for k in value if base is not None and k not in {f.name for f in dataclasses.fields(base)}]
            if unknown_nested:
                raise ConfigError(f"unknown key '{key}.{unknown_nested[0]}' (known in this section: {', '.join(sorted(f.name for f in dataclasses.fields(base)))})")
            merged = deep_merge(_as_plain(base), value) if base is not None else value
            kwargs[name] = build(type(base) if base is not None else tp, merged, key + ".")
            continue
        coerced = _coerce(key, tp, value)
        _check_range(key, coerced, dict(fields[name].metadata))
        kwargs[name] = coerced
    for name, f in fields.items():
        if name not in kwargs and f.metadata:
            default = getattr_default(f)
            _check_range(f"{prefix}{name}", default, dict(f.metadata))
    try:
        obj = cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{prefix.rstrip('.') or cls.__name__}: {exc}") from None
    validate = getattr(obj, "validate", None)
    if callable(validate):
        try:
            validate()
        except ConfigError:  # names its key already
            raise
        except ValueError as exc:
            raise ConfigError(f"{prefix.rstrip('.') or cls.__name__}: {exc}") from None
    return obj


def _as_plain(obj: Any) -> dict[str, Any]:
    """A dataclass instance as nested dicts of its field values (no deep copies of leaves)."""
    return {f.name: (_as_plain(v) if dataclasses.is_dataclass(v := getattr(obj, f.name)) else v) for f in dataclasses.fields(obj)}


def getattr_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def deep_merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """Merge nested mappings key by key; ``update`` wins."""
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a params file; one-line errors for a missing file or bad YAML."""
    if not path.exists():
        raise ConfigError(f"{path}: no such params file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: invalid YAML{where}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections, got {type(data).__name__}")
    return data


_YAML12_FLOAT = re.compile(r"[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?")
"""A YAML 1.2 float such as ``1e9`` or ``5E-3``, which YAML 1.1 (PyYAML) reads as a string (it wants ``1.0e9``)."""


def parse_set(item: str) -> tuple[list[str], Any]:
    """``section.key=value`` → (["section", "key"], value parsed as YAML; a number written as
    ``1e9`` or ``5E-3`` is a float, as in YAML 1.2)."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected section.key=value")
    key, raw = item.split("=", 1)
    parts = [p for p in key.strip().split(".")]
    if len(parts) < 2 or not all(parts):
        raise ConfigError(f"--set {item!r}: expected section.key=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    if isinstance(value, str) and value == raw.strip() and _YAML12_FLOAT.fullmatch(value):
        value = float(value)
    return parts, value


def _nest(data: dict[str, Any]) -> dict[str, Any]:
    """Turn dotted keys inside a section (``limits.v_max: 5``) into nested mappings."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            value = _nest(value)
        if isinstance(key, str) and "." in key:
            head, rest = key.split(".", 1)
            out = deep_merge(out, {head: _nest({rest: value})})
        else:
            out = deep_merge(out, {key: value}) if isinstance(value, dict) else {**out, key: value}
    return out


def to_dict(obj: Any) -> dict[str, Any]:
    """A config object as plain JSON-able data (tuples become lists)."""
    return _jsonable(dataclasses.asdict(obj))


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def stage_config(params: Any, *sections: str) -> dict[str, Any]:
    """The resolved sections a stage depends on, for its artifact's ``config`` attribute."""
    return {name: to_dict(getattr(params, name)) for name in sections}
