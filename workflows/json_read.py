"""Every JSON document the workflow scripts read, read with the stages' bound on nesting: the package's reader
(python/src/pilebed/jsonread.py), here for a check of one file from the shell.

The stages refuse arrays and objects nested more than 64 levels deep (core/model/json_read.hpp); the package
refuses the same, with the same message, before Python's decoder (which recurses once per level) sees the
text. `json_read.py FILE`: exit 0 and the document's top-level type, or the refusal and exit 2.
"""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "python", "src"))
from pilebed.errors import Error  # noqa: E402
from pilebed.jsonread import MAX_DEPTH, load, loads, nesting  # noqa: E402,F401

if __name__ == "__main__":
    try:
        print(type(load(sys.argv[1])).__name__)
    except Error as e:
        sys.stderr.write(f"{e}\n")
        sys.exit(2)
