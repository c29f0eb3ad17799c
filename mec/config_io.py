"""Frozen dataclasses <-> JSON, and dotted overrides such as ``channel.csi_error_rel=0.1``.

One mechanism for every config in the project, so that what a run folder's ``config.json`` holds is the
dataclass it ran with, whole, and reads back into the same dataclass. Unknown keys are refused by name.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

from uavflight.atomic import write_bytes_atomic

T = TypeVar("T")


def to_jsonable(obj: Any) -> Any:
    """A dataclass (nested, with Enums, tuples, paths) as plain JSON values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, tuple | list):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    return obj


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(tp: Any, value: Any, where: str) -> Any:
    """value (from JSON or a command line string) as type tp."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None or (isinstance(value, str) and value.lower() == "none" and type(None) in args):
            if type(None) in args:
                return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(arg, value, where)
            except (TypeError, ValueError) as exc:
                errors.append(str(exc))
        raise ValueError(f"{where}: {value!r} fits none of {tp} ({'; '.join(errors)})")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ValueError(f"{where}: expected an object for {tp.__name__}, got {value!r}")
        return from_jsonable(tp, value, where)
    if isinstance(tp, type) and issubclass(tp, Enum):
        if isinstance(value, tp):
            return value
        for member in tp:
            if value == member.value or value == member.name:
                return member
        choices = ", ".join(str(m.value) for m in tp)
        raise ValueError(f"{where}: {value!r} is not one of {choices}")
    if origin is tuple:
        args = typing.get_args(tp)
        if isinstance(value, str):
            value = [v for v in value.split(",") if v]
        if not isinstance(value, list | tuple):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        inner = args[0] if args else Any
        return tuple(_coerce(inner, v, where) for v in value)
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "1", "yes", "false", "0", "no"):
            return value.lower() in ("true", "1", "yes")
        raise ValueError(f"{where}: {value!r} is not a boolean")
    if tp is int:
        if isinstance(value, bool):
            raise ValueError(f"{where}: {value!r} is not an integer")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
        raise ValueError(f"{where}: {value!r} is not an integer")
    if tp is float:
        if isinstance(value, bool):
            raise ValueError(f"{where}: {value!r} is not a number")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: {value!r} is not a number") from None
    if tp is str:
        return str(value)
    if tp is Path:
        return Path(value)
    return value


def from_jsonable(cls: type[T], data: dict, where: str | None = None) -> T:
    """Rebuild dataclass cls from to_jsonable's output; unknown keys raise, missing keys take defaults."""
    where = where or cls.__name__
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected an object, got {data!r}")
    hints = _field_types(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; known: {sorted(names)}")
    kwargs = {name: _coerce(hints[name], value, f"{where}.{name}") for name, value in data.items()}
    return cls(**kwargs)


def with_overrides(obj: T, overrides: dict[str, Any]) -> T:
    """A copy of obj with dotted-path fields replaced, e.g. {"channel.csi_error_rel": "0.1"}."""
    for path, value in overrides.items():
        obj = _replace_path(obj, path.split("."), value, path)
    return obj


def _replace_path(obj: Any, parts: list[str], value: Any, path: str) -> Any:
    if not (dataclasses.is_dataclass(obj) and not isinstance(obj, type)):
        raise ValueError(f"override {path!r}: {type(obj).__name__} has no fields")
    names = {f.name for f in dataclasses.fields(obj)}
    head = parts[0]
    if head not in names:
        raise ValueError(f"override {path!r}: {type(obj).__name__} has no field {head!r}; known: {sorted(names)}")
    if len(parts) == 1:
        new = _coerce(_field_types(type(obj))[head], value, path)
    else:
        new = _replace_path(getattr(obj, head), parts[1:], value, path)
    return dataclasses.replace(obj, **{head: new})


def parse_override(text: str) -> tuple[str, str]:
    """'a.b=value' -> ('a.b', 'value')."""
    if "=" not in text:
        raise ValueError(f"override {text!r}: expected FIELD.PATH=VALUE, e.g. channel.csi_error_rel=0.1")
    key, value = text.split("=", 1)
    return key.strip(), value.strip()


def read_json_file(path: Path, what: str) -> Any:
    """The JSON document in a file the user named; ValueError "{what} {path}: ..." when it cannot be read or
    is not JSON (what names where the path came from: "--config", "config file")."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ValueError(f"{what} {path}: cannot read it ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ValueError(f"{what} {path}: not JSON (not UTF-8 text)") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} {path}: not JSON ({exc})") from None


def write_json_atomic(path: Path, payload: Any) -> None:
    """Write JSON so that a crash leaves either the old file or the new one, never half of one."""
    write_bytes_atomic(Path(path), (json.dumps(payload, indent=2, sort_keys=False) + "\n").encode())
