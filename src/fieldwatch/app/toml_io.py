"""A small TOML writer for the documents fieldwatch writes (scenarios).

Reading uses the standard library's ``tomllib``. The writer covers what
scenarios hold: nested tables of strings, booleans, numbers, arrays of those
and inline tables inside arrays or values.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def _bare_key(key: str) -> str:
    # bare keys are ASCII only; a quoted key is a basic string (no surrogate-pair escapes)
    if key and all(ch.isascii() and (ch.isalnum() or ch in "-_") for ch in key):
        return key
    return format_value(key)


def format_value(value: Any) -> str:
    """One TOML value (inline)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(value, str):
        # JSON escapes the controls TOML forbids except DEL (U+007F)
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, Mapping):
        inner = ", ".join(f"{_bare_key(str(k))} = {format_value(v)}" for k, v in value.items())
        return "{ " + inner + " }" if inner else "{}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as TOML: {value!r}")


def dumps(doc: Mapping[str, Any], comments: Mapping[str, str] | None = None) -> str:
    """A TOML document: top-level scalars first, then one ``[table]`` per mapping.

    ``comments`` maps a table name to a comment line written above it.
    """
    comments = comments or {}
    lines: list[str] = []
    tables = [(k, v) for k, v in doc.items() if isinstance(v, Mapping)]
    arrays = [(k, v) for k, v in doc.items() if _table_array(v)]  # [[k]] tables
    for k, v in doc.items():
        if not isinstance(v, Mapping) and not _table_array(v):
            lines.append(f"{_bare_key(k)} = {format_value(v)}")
    for k, table in tables:
        _write_table(lines, [k], table, comments)
    for k, items in arrays:
        lines.append("")
        if k in comments:
            lines.append(f"# {comments[k]}")
        for item in items:
            lines.append(f"[[{_bare_key(k)}]]")
            lines.extend(f"{_bare_key(str(a))} = {format_value(b)}" for a, b in item.items())
    return "\n".join(lines).lstrip("\n") + "\n"


def _table_array(value: Any) -> bool:
    """A non-empty list of flat tables, written as ``[[name]]`` tables."""
    return (
        isinstance(value, list) and bool(value) and all(isinstance(x, Mapping) for x in value)
        and not any(isinstance(y, Mapping) for x in value for y in x.values())
    )


def _write_table(lines: list[str], path: list[str], table: Mapping, comments) -> None:
    name = ".".join(_bare_key(p) for p in path)
    lines.append("")
    if name in comments:
        lines.append(f"# {comments[name]}")
    lines.append(f"[{name}]")
    subtables = []
    for k, v in table.items():
        if isinstance(v, Mapping) and v and all(isinstance(x, Mapping) for x in v.values()):
            subtables.append((k, v))
        else:
            lines.append(f"{_bare_key(str(k))} = {format_value(v)}")
    for k, v in subtables:
        _write_table(lines, path + [str(k)], v, comments)
