"""Every JSON document the workflow scripts read, read with the stages' bound on nesting.

The stages refuse arrays and objects nested more than 64 levels deep (core/model/json_read.hpp); these
readers refuse the same, with the same message, and exit 2, before Python's decoder (which recurses once
per level) sees the text. load(path) reads a file, loads(text, source) a string that came from `source`
(a checkpoint's dataset, a query's output).
"""
import json
import re
import sys

MAX_DEPTH = 64

# Outside strings: a bracket, a brace or the quote that opens a string; inside: the rest of the string.
_STRUCTURE = re.compile(r'[\[\]{}"]')
_STRING_REST = re.compile(r'[^"\\]*(?:\\.[^"\\]*)*"', re.S)


def nesting(text):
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


def loads(text, source, field="JSON"):
    if isinstance(text, bytes):
        text = text.decode()
    deepest, at = nesting(text)
    if deepest > MAX_DEPTH:
        line, byte = 1 + text.count("\n", 0, at), len(text[:at].encode()) + 1
        sys.stderr.write(f"{source}: {field} at line {line}, byte {byte}: expected arrays and objects nested at most "
                         f"{MAX_DEPTH} levels deep, got {deepest} levels\n")
        sys.exit(2)
    return json.loads(text)


def load(path):
    with open(path, encoding="utf-8") as f:
        return loads(f.read(), path)


if __name__ == "__main__":  # a check of one file: exit 0 and its top-level type, or the readers' refusal
    print(type(load(sys.argv[1])).__name__)
