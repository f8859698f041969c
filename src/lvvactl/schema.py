"""Parameter records as data: frozen dataclasses loaded from YAML with strict checks.

Both sides of the bus use this (the plant's parameter sets, the controller's gains), which is
why it lives beside the protocol and not in either side. A value in a file is either a plain
number (from the source the file names) or a mapping ``{value: ..., source: ...}`` or
``{value: ..., assumed: ...}`` that says where a number not from the paper comes from. The
loader refuses unknown keys with the closest valid name, missing keys, wrong types and values
outside the bounds a field declares, each with one line naming file, key and reason.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from lvvactl.errors import ConfigError

T = TypeVar("T")


def bounded(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with physical bounds the loader enforces."""
    meta = {"gt": gt, "ge": ge, "le": le, "lt": lt, "doc": doc}
    if isinstance(default, list | dict):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclasses.dataclass(frozen=True)
class Provenance:
    """Where each value of a loaded file came from: key path -> ('source'|'assumed', text)."""

    entries: dict[str, tuple[str, str]] = dataclasses.field(default_factory=dict)

    def assumed(self) -> dict[str, str]:
        return {k: t for k, (kind, t) in self.entries.items() if kind == "assumed"}


def named_file(name_or_path: str | Path, folder: Path) -> Path:
    """A shipped file by name (`intake` -> folder/intake.yaml) unless a path by that name
    exists; anything else is taken as a path."""
    p = Path(name_or_path)
    if not p.exists():
        for candidate in (folder / f"{p.name}.yaml", folder / p.name):
            if p.parent == Path(".") and candidate.exists():
                return candidate
    return p


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, turning every failure into a one-line ConfigError."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(str(p), f"cannot read file ({exc.strerror})") from None
    try:
        # libyaml's loader where the wheel has it: 10x faster (a scenario's five files were
        # 60 ms of every bus command's start), same documents and errors
        data = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}" if mark is not None else "?"
        problem = getattr(exc, "problem", exc)
        raise ConfigError(f"{p}:{line}", f"not valid YAML ({problem})") from None
    if not isinstance(data, dict):
        raise ConfigError(str(p), "expected a mapping of keys at the top level")
    return data


def load_record(
    cls: type[T],
    data: Mapping[str, Any],
    where: str,
    provenance: Provenance | None = None,
    prefix: str = "",
) -> T:
    """Build dataclass ``cls`` from ``data`` with strict key, type and bound checks."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: {prefix or '<top>'}", "expected a mapping")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1, cutoff=0.5)
            valid = ", ".join(fields)
            hint = f"; did you mean '{close[0]}'?" if close else f"; valid keys: {valid}"
            raise ConfigError(f"{where}: {prefix}{key}", f"unknown key{hint}")
    values: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{prefix}{name}"
        if name not in data:
            no_default = f.default is dataclasses.MISSING
            if no_default and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{where}: {key}", "missing key")
            continue
        values[name] = _convert(hints[name], data[name], f, where, key, provenance)
    return cls(**values)


def _convert(tp: Any, raw: Any, f: dataclasses.Field, where: str, key: str,
             prov: Provenance | None) -> Any:
    if isinstance(raw, Mapping) and "value" in raw and not _is_record(tp):
        extra = set(raw) - {"value", "source", "assumed"}
        if extra:
            raise ConfigError(f"{where}: {key}", f"unexpected '{sorted(extra)[0]}' beside value "
                              "(allowed: value, source, assumed)")
        if prov is not None:
            kind = "assumed" if "assumed" in raw else "source"
            prov.entries[key] = (kind, str(raw.get(kind, "")))
        raw = raw["value"]
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if raw is None:
            return None
        errors = []
        for arg in args:  # the first type the value converts to
            try:
                return _convert(arg, raw, f, where, key, prov)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0]
    if _is_record(tp):
        return load_record(tp, raw, where, prov, prefix=f"{key}.")
    if origin is dict:
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{where}: {key}", f"expected a mapping, got {type(raw).__name__}")
        if typing.get_args(tp)[1:] == (Any,):  # a free-form mapping: its own loader checks it
            return {str(k): v for k, v in raw.items()}
        return {str(k): str(v) for k, v in raw.items()}
    if origin in (list, tuple):
        (item_tp, *_) = typing.get_args(tp) or (Any,)
        if not isinstance(raw, list):
            raise ConfigError(f"{where}: {key}", f"expected a list, got {type(raw).__name__}")
        items = [_convert(item_tp, v, f, where, f"{key}[{n}]", prov) for n, v in enumerate(raw)]
        return tuple(items) if origin is tuple else items
    if tp is float:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise ConfigError(f"{where}: {key}", f"expected a number, got {raw!r}")
        value = float(raw)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {key}", f"must be finite, got {raw!r}")
        _check_bounds(value, f, where, key)
        return value
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ConfigError(f"{where}: {key}", f"expected a whole number, got {raw!r}")
        _check_bounds(raw, f, where, key)
        return raw
    if tp is bool:
        if not isinstance(raw, bool):
            raise ConfigError(f"{where}: {key}", f"expected true or false, got {raw!r}")
        return raw
    if tp is str:
        if not isinstance(raw, str):
            raise ConfigError(f"{where}: {key}", f"expected text, got {raw!r}")
        return raw
    if typing.get_origin(tp) is typing.Literal:
        choices = typing.get_args(tp)
        if raw not in choices:
            close = difflib.get_close_matches(str(raw), [str(c) for c in choices], n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ConfigError(f"{where}: {key}", f"'{raw}' is not one of {list(choices)}{hint}")
        return raw
    return raw


def _is_record(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _check_bounds(value: float, f: dataclasses.Field, where: str, key: str) -> None:
    m = f.metadata
    checks = (("gt", lambda b: value > b, "> "), ("ge", lambda b: value >= b, ">= "),
              ("lt", lambda b: value < b, "< "), ("le", lambda b: value <= b, "<= "))
    for name, ok, text in checks:
        bound = m.get(name)
        if bound is not None and not ok(bound):
            doc = f" ({m['doc']})" if m.get("doc") else ""
            raise ConfigError(f"{where}: {key}", f"must be {text}{bound:g}, got {value:g}{doc}")

