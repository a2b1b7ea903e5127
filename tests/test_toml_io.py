"""The small TOML writer: what it writes reads back through tomllib."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldwatch.app import toml_io


def test_format_value():
    assert toml_io.format_value(True) == "true"
    assert toml_io.format_value(np.bool_(False)) == "false"
    assert toml_io.format_value(np.int64(3)) == "3"
    assert toml_io.format_value(0.1) == "0.1"
    assert toml_io.format_value(float("nan")) == "nan"
    assert toml_io.format_value(-math.inf) == "-inf"
    assert toml_io.format_value(np.array([[1.0, 2.0]])) == "[[1.0, 2.0]]"
    assert toml_io.format_value({"a b": 1, "c": [True]}) == '{ "a b" = 1, c = [true] }'
    assert toml_io.format_value({}) == "{}"
    assert toml_io.format_value('say "hi"\n') == r'"say \"hi\"\n"'
    with pytest.raises(TypeError, match="cannot write NoneType as TOML"):
        toml_io.format_value(None)


def test_dumps_layout_and_comments():
    doc = {"t": {"x": 1.5}, "name": "n", "u": {"v": {"w": {"k": 2}}, "z": [1, 2]}}
    text = toml_io.dumps(doc, comments={"t": "a comment", "u.v": "nested"})
    lines = text.splitlines()
    assert lines[0] == 'name = "n"'  # top-level scalars come before the tables
    assert "# a comment" in lines and "# nested" in lines
    assert lines.index("# nested") + 1 == lines.index("[u.v]")
    assert tomllib.loads(text) == doc


def test_nan_reads_back_as_nan():
    assert math.isnan(tomllib.loads(toml_io.dumps({"a": float("nan")}))["a"])


def test_strings_with_control_characters_read_back():
    s = "tab\there, del\x7f, nul\x00, bell\x07, é, 日本"
    doc = {"s": s, "t": {s: s, "¹": 1, "\U00010d3a": {"x": {"y": 1}}}}
    assert tomllib.loads(toml_io.dumps(doc)) == doc


_scalars = (
    st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=False)
    | st.text(max_size=8)
)
_values = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=8,
)
_docs = st.dictionaries(
    st.text(max_size=5),
    _values | st.dictionaries(st.text(max_size=4), _values, max_size=4),
    max_size=5,
)


@settings(max_examples=200, deadline=None)
@given(_docs)
def test_dumps_round_trips_through_tomllib(doc):
    assert tomllib.loads(toml_io.dumps(doc)) == doc
