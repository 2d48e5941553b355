"""Typed configs: the one home of the dataclass <-> dict <-> YAML plumbing.

Every group of settings in the project is a dataclass whose fields have a default and a
docstring each: the simulator's :class:`~crowdnav_dsrnn.sim.config.SimConfig`, the learners'
``TrainConfig`` and ``DVLConfig``, the nodes' parameter dataclasses. This module holds what they
share:

- :func:`from_dict` / :func:`to_dict`: a (nested) dataclass from a plain mapping and back, each
  value converted by its field's type hint, unknown keys rejected;
- :func:`replace_path`, :func:`set_dotted`, :func:`flatten`: the dotted ``a.b.c`` paths of
  overrides and config comparisons;
- :func:`load_config`: a YAML file plus ``key.sub=value`` overrides into a dataclass;
- :func:`config_differences`: which dotted keys of two config dicts differ (resume checks);
- :func:`field_docs`: the field docstrings (the nodes' parameter descriptions).

Errors are ``KeyError`` / ``TypeError`` / ``ValueError`` with one line that names the dotted key
and, from :func:`load_config`, the file or override. The module imports nothing of the project,
so every layer can build on it.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import os
import re
import textwrap
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

import yaml

T = TypeVar("T")

_KINDS = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}
"""How a conversion error names each scalar type."""


# ---------------------------------------------------------------------------------------------
# Dataclass <-> dict


def convert(tp: Any, value: Any, where: str) -> Any:
    """``value`` as the type ``tp`` of a config field.

    Dataclasses are built from mappings, tuples from lists, an int is accepted for a float (YAML
    writes ``1`` for ``1.0``); bool, int, float and str are otherwise checked exactly (a bool is
    not an int here); other types (``dict[str, Any]``, ``Literal``, ...) pass unchanged.

    Parameters
    ----------
    tp : the field's type hint (resolved, as :func:`typing.get_type_hints` gives it).
    value : the plain-python value (from YAML, an override or a ROS parameter).
    where : the dotted key, for the error message.

    Raises
    ------
    TypeError, ValueError
        Naming ``where`` when the value does not fit the type.
    """
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise TypeError(f"{where}: expected a mapping for {tp.__name__}, got {type(value).__name__}")
        return from_dict(tp, value, where)
    if origin is tuple:
        args = [a for a in get_args(tp) if a is not Ellipsis]
        if not isinstance(value, (list, tuple)):
            raise TypeError(f"{where} must be a list, got {value!r}")
        if len(args) == 1:
            return tuple(convert(args[0], v, where) for v in value)
        if len(value) != len(args):
            raise ValueError(f"{where}: expected {len(args)} values, got {value!r}")
        return tuple(convert(a, v, where) for a, v in zip(args, value))
    if origin is not None and type(None) in get_args(tp):  # Optional[...]
        if value is None:
            return None
        inner = [a for a in get_args(tp) if a is not type(None)][0]
        return convert(inner, value, where)
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if tp is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if tp in (bool, str) and isinstance(value, tp):
        return value
    if tp in _KINDS:
        raise TypeError(f"{where} must be {_KINDS[tp]}, got {value!r}")
    return value


def convert_fields(cls: type, data: Mapping[str, Any], where: str = "") -> dict[str, Any]:
    """The values of ``data`` converted to the types of ``cls``'s fields (:func:`convert`).

    Raises
    ------
    KeyError
        For keys that are no field of ``cls``, listing the valid ones.
    """
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise KeyError(f"{where or cls.__name__}: unknown key(s) {sorted(unknown)}; valid keys: {sorted(names)}")
    return {k: convert(hints[k], v, f"{where}.{k}" if where else k) for k, v in data.items()}


def from_dict(cls: type[T], data: Mapping[str, Any], where: str = "") -> T:
    """A (nested) dataclass ``cls`` from a mapping; missing keys keep their defaults.

    ``where`` prefixes the dotted keys in error messages (the enclosing field's path).
    """
    return cls(**convert_fields(cls, data, where))


def to_dict(obj: Any) -> Any:
    """The plain-python (YAML-safe) form of a dataclass tree: dicts, lists for tuples."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def replace_path(obj: T, dotted: str, value: Any) -> T:
    """A copy of the dataclass tree ``obj`` with the field at ``a.b.c`` set to ``value``
    (converted to the field's type)."""
    return _replace(obj, dotted.split("."), value, dotted)


def _replace(obj: T, keys: list[str], value: Any, dotted: str) -> T:
    # ``dotted`` is the whole path, so an error names it and not just the failing tail.
    head, rest = keys[0], keys[1:]
    names = {f.name for f in dataclasses.fields(obj)} if dataclasses.is_dataclass(obj) else set()
    if head not in names:
        raise KeyError(f"unknown config key {dotted!r} (valid here: {sorted(names)})")
    if rest:
        return dataclasses.replace(obj, **{head: _replace(getattr(obj, head), rest, value, dotted)})
    hints = get_type_hints(type(obj))
    return dataclasses.replace(obj, **{head: convert(hints[head], value, dotted)})


def field_docs(cls: type) -> dict[str, str]:
    """The docstrings under a dataclass's fields (``x: float = 1.0`` then ``\"\"\"doc\"\"\"``),
    whitespace collapsed to one line each."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


# ---------------------------------------------------------------------------------------------
# Dotted paths


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``data[a][b][c] = value`` for ``dotted = "a.b.c"``, making (or replacing non-dict)
    intermediate levels as needed."""
    keys = dotted.split(".")
    node = data
    for key in keys[:-1]:
        if not isinstance(node.get(key), dict):
            node[key] = {}
        node = node[key]
    node[keys[-1]] = value


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` as ``{"a.b": 1}``: the leaves of nested dicts by dotted key."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def config_differences(first: Mapping[str, Any], second: Mapping[str, Any],
                       ignore: Iterable[str] = ()) -> list[tuple[str, Any, Any]]:
    """``(dotted key, first's value, second's value)`` for each leaf that differs between two
    config dicts (as :func:`to_dict` writes them), sorted by key; a leaf missing on one side is
    None there. Keys under the top-level fields ``ignore`` are skipped."""
    ignore = set(ignore)
    first, second = flatten(first), flatten(second)
    return [(k, first.get(k), second.get(k)) for k in sorted(set(first) | set(second))
            if k.split(".")[0] not in ignore and first.get(k) != second.get(k)]


# ---------------------------------------------------------------------------------------------
# YAML with overrides


_SCI_FLOAT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


def parse_scalars(value: Any) -> Any:
    """``value`` with strings that spell a number in exponent notation made floats, recursively.

    YAML 1.1 (PyYAML) reads ``1e-4`` (no dot) as a string; users mean a float.
    """
    if isinstance(value, str) and _SCI_FLOAT.match(value.strip()):
        return float(value)
    if isinstance(value, dict):
        return {k: parse_scalars(v) for k, v in value.items()}
    if isinstance(value, list):
        return [parse_scalars(v) for v in value]
    return value


def read_yaml_mapping(path: str | os.PathLike, what: str) -> dict[str, Any]:
    """The mapping at the top of a YAML file (an empty file: ``{}``).

    Raises
    ------
    ValueError
        Naming the file when it holds something else than a mapping (``what`` says of what).
    OSError, yaml.YAMLError
        As ``open`` and ``yaml.safe_load`` raise them (the CLI turns both into one line).
    """
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of {what}")
    return data


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Set each ``key.sub=value`` of ``overrides`` in ``data`` (in place, also returned); the
    value is read as YAML (``true``, ``1e-4``, ``[1, 2]``), an empty one is None."""
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"override {item!r} must look like key.sub=value")
        set_dotted(data, key.strip(), yaml.safe_load(raw) if raw.strip() else None)
    return data


def error_line(exc: BaseException) -> str:
    """An exception's message as one line (a KeyError's without the quotes ``str`` adds)."""
    message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
    return " ".join(str(message).split())


def non_finite_values(data: Any, prefix: str = ""):
    """(dotted key, value) of every NaN or infinite float in the nested mapping / list ``data``."""
    if isinstance(data, float) and not math.isfinite(data):
        yield prefix or "(value)", data
    elif isinstance(data, Mapping):
        for key, value in data.items():
            yield from non_finite_values(value, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(data, (list, tuple)):
        for k, value in enumerate(data):
            yield from non_finite_values(value, f"{prefix}[{k}]")


def load_config(cls: type[T], path: str | os.PathLike | None = None, overrides: Sequence[str] = (), *,
                what: str = "config", section: str | None = None,
                check: Callable[[T], Any] | None = None) -> T:
    """A dataclass ``cls`` from a YAML file (or the defaults if ``path`` is None) with
    ``key.sub=value`` overrides applied.

    Parameters
    ----------
    cls : the config dataclass.
    path : the YAML file: a mapping of ``cls``'s fields, nested for nested dataclasses.
    overrides : ``key.sub=value`` items (:func:`apply_overrides`), applied after the file.
    what : what the file is, for the error message ("training config", "experiment config").
    section : if the file's mapping holds this key, the fields are read from under it.
    check : called with the built config; a KeyError, TypeError, ValueError or
        FileNotFoundError it raises is reported like an invalid field (so a config that cannot
        be used fails at load time, not after minutes of set-up).

    Raises
    ------
    ValueError
        One line: ``invalid <what> <file>: <the dotted key and the problem>``.
    """
    data = read_yaml_mapping(path, f"{cls.__name__} fields") if path is not None else {}
    if section is not None:
        data = data.get(section, data)
    apply_overrides(data, overrides)
    where = str(path) if path is not None else "(defaults and overrides)"
    try:
        data = parse_scalars(data)
        bad = next(non_finite_values(data), None)
        if bad is not None:
            raise ValueError(f"{bad[0]}: a non-finite number ({bad[1]}); every number must be finite")
        cfg = from_dict(cls, data)
        if check is not None:
            check(cfg)
    except (KeyError, TypeError, ValueError, FileNotFoundError) as exc:
        raise ValueError(f"invalid {what} {where}: {error_line(exc)}") from exc
    return cfg


__all__ = [
    "convert", "convert_fields", "from_dict", "to_dict", "replace_path", "field_docs", "set_dotted", "flatten",
    "config_differences", "parse_scalars", "read_yaml_mapping", "apply_overrides", "error_line", "load_config",
]
