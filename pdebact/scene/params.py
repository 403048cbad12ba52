"""Declarative parameter schemas: one `Param` per scene key, checked before any work starts.

A schema is a ``dict[str, Param]``. `check_table` validates one TOML table against it and returns
a new plain dict with defaults filled in, or raises `SceneError` naming the dotted key.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import SceneError

REQUIRED = object()


@dataclass(frozen=True)
class Param:
    """One scene key.

    Parameters
    ----------
    type : {"float", "int", "bool", "str", "float|auto", "cells"}
        Expected TOML type. ``"float"`` accepts integers too; ``"cells"`` is a list of
        ``[x, y, theta, l]`` rows.
    default : object
        Value used when the key is absent; `REQUIRED` makes the key mandatory.
    bound : {None, "positive", "nonnegative", "fraction"}
        ``"positive"``: > 0; ``"nonnegative"``: >= 0; ``"fraction"``: in (0, 1).
    choices : tuple of str or int, optional
        Allowed values of a string or integer key.
    doc : str
        One line for the documentation, with units.
    """

    type: str
    default: Any = REQUIRED
    bound: str | None = None
    choices: tuple[Any, ...] | None = None
    doc: str = ""


def _type_error(key: str, expected: str, value: Any) -> SceneError:
    return SceneError(key, f"must be {expected}, got {value!r} ({type(value).__name__})")


def _check_number(key: str, p: Param, value: Any) -> float | int:
    if p.type == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise _type_error(key, "an integer", value)
    else:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _type_error(key, "a number", value)
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(key, f"must be a finite number, got {value!r}")
    if p.bound == "positive" and not value > 0:
        raise SceneError(key, f"must be positive, got {value!r}")
    if p.bound == "nonnegative" and not value >= 0:
        raise SceneError(key, f"must be zero or positive, got {value!r}")
    if p.bound == "fraction" and not 0 < value < 1:
        raise SceneError(key, f"must lie strictly between 0 and 1, got {value!r}")
    if p.choices is not None and value not in p.choices:
        options = ", ".join(str(c) for c in p.choices)
        raise SceneError(key, f"must be one of {options}, got {value!r}")
    return value


def check_value(key: str, p: Param, value: Any) -> Any:
    """Validate one value against its `Param`; return it normalised (ints to floats etc.)."""
    if p.type in ("float", "int"):
        return _check_number(key, p, value)
    if p.type == "float|auto":
        if value == "auto":
            return value
        if isinstance(value, str):
            raise SceneError(key, f'must be a positive number or "auto", got {value!r}')
        return _check_number(key, Param("float", bound=p.bound), value)
    if p.type == "bool":
        if not isinstance(value, bool):
            raise _type_error(key, "true or false", value)
        return value
    if p.type == "str":
        if not isinstance(value, str):
            raise _type_error(key, "a string", value)
        if p.choices is not None and value not in p.choices:
            options = ", ".join(f'"{c}"' for c in p.choices)
            raise SceneError(key, f"must be one of {options}, got {value!r}")
        return value
    if p.type == "cells":
        if not isinstance(value, list) or not value:
            raise _type_error(key, "a non-empty list of [x, y, theta, l] rows", value)
        rows = []
        for i, row in enumerate(value):
            if not isinstance(row, list) or len(row) != 4:
                raise SceneError(f"{key}[{i}]", f"must be a list [x, y, theta, l], got {row!r}")
            rows.append([_check_number(f"{key}[{i}]", Param("float"), v) for v in row])
        return rows
    raise AssertionError(f"unknown parameter type {p.type!r}")  # pragma: no cover


def unknown_key(prefix: str, key: str, known: Mapping[str, Any] | list[str]) -> SceneError:
    """A refusal for an unknown key, with a "did you mean" suggestion when one is close."""
    names = list(known)
    full = f"{prefix}.{key}" if prefix else key
    close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
    hint = f'; did you mean "{close[0]}"?' if close else ""
    allowed = ", ".join(names) if names else "none"
    return SceneError(full, f"unknown key (allowed: {allowed}){hint}")


def check_table(prefix: str, table: Any, schema: Mapping[str, Param]) -> dict[str, Any]:
    """Validate a TOML table against a schema; return a new dict with defaults filled in.

    Parameters
    ----------
    prefix : str
        Dotted name of the table, used in error messages (``"domain"``, ``"effects.noise"``).
    table : mapping
        The table as read from TOML (absent table: pass ``{}``).
    schema : mapping of str to Param
        Allowed keys.

    Raises
    ------
    SceneError
        On an unknown key, a missing required key, a wrong type or a value out of bounds.
    """
    if not isinstance(table, Mapping):
        raise SceneError(prefix, f"must be a table, got {table!r}")
    for key in table:
        if key not in schema:
            raise unknown_key(prefix, key, schema)
    out: dict[str, Any] = {}
    for key, p in schema.items():
        full = f"{prefix}.{key}"
        if key in table:
            out[key] = check_value(full, p, table[key])
        elif p.default is REQUIRED:
            raise SceneError(full, "is required but missing")
        else:
            out[key] = p.default
    return out
