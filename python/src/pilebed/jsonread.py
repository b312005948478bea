"""JSON read with the stages' bound on nesting (core/model/json_read.hpp): arrays and objects nested more than
64 levels deep are refused, with the stages' message, before Python's decoder (which recurses once per level)
sees the text. load(path) reads a file, loads(text, source) a string that came from `source` (a checkpoint's
dataset, a query's output)."""
from __future__ import annotations

import json
import re
from typing import Any, Optional, Tuple, Union

from .errors import InputError, NotFound

MAX_DEPTH = 64

# Outside strings: a bracket, a brace or the quote that opens a string; inside: the rest of the string.
_STRUCTURE = re.compile(r'[\[\]{}"]')
_STRING_REST = re.compile(r'[^"\\]*(?:\\.[^"\\]*)*"', re.S)


def nesting(text: str) -> Tuple[int, Optional[int]]:
    """(deepest level, offset of the first bracket or brace past MAX_DEPTH or None), brackets in strings
    not counted."""
    depth = deepest = 0
    first_over = None
    pos = 0
    while True:
        m = _STRUCTURE.search(text, pos)
        if not m:
            break
        c, pos = m.group(), m.end()
        if c == '"':
            s = _STRING_REST.match(text, pos)
            if not s:  # an unterminated string: a parser stops here
                break
            pos = s.end()
        elif c in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
            if depth > MAX_DEPTH and first_over is None:
                first_over = m.start()
        elif depth > 0:
            depth -= 1
    return deepest, first_over


def loads(text: Union[str, bytes], source: str, field: str = "JSON") -> Any:
    if isinstance(text, bytes):
        text = text.decode()
    deepest, at = nesting(text)
    if deepest > MAX_DEPTH:
        assert at is not None
        line, byte = 1 + text.count("\n", 0, at), len(text[:at].encode()) + 1
        raise InputError(source, f"{field} at line {line}, byte {byte}",
                         f"arrays and objects nested at most {MAX_DEPTH} levels deep", f"{deepest} levels")
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(source, f"{field} at line {e.lineno}, column {e.colno}", "well-formed JSON", e.msg) from None


def load(path: str) -> Any:
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except FileNotFoundError:
        raise NotFound(path, "file", "a JSON file", "no such file") from None
    return loads(text, path)
