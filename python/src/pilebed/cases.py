"""The case list (workflows/cases.tsv, or a user's own table): one row per branch of the bed, the one table that
workflows/pipeline.mk and workflows/Snakefile read too.

    case     the folder under the bed, and the --case of its cure and load runs
    install  the folder of the installation it branches from (cases naming the same one share it)
    layout   pile.layout of its installation, cure and load
    cure     --set overrides of its cure only, separated by spaces (- for none)
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from typing import Dict, List, Optional

from .errors import InputError, NotFound

COLUMNS = ["case", "install", "layout", "cure"]
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
_LAYOUT = re.compile(r"single|three|row[1-9][0-9]?")


@dataclass(frozen=True)
class Case:
    name: str
    install: str
    layout: str
    cure: List[str] = field(default_factory=list)
    label: str = ""

    def file(self, bed: str, stage: str) -> str:
        """The checkpoint of this case's `stage` (installed, cured, loaded) under the bed folder `bed`."""
        return os.path.join(bed, self.install if stage == "installed" else self.name, f"{stage}.h5")


# How the reports name the study's cases; another case is named by its row.
LABELS = {"single_open": "single, open", "three_open": "three-pile centre, open",
          "three_closed": "three-pile centre, closed (frozen plug)"}


def default_path() -> str:
    """workflows/cases.tsv of the checkout this package lies in."""
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "workflows", "cases.tsv")


def read_cases(path: Optional[str] = None) -> Dict[str, Case]:
    """The cases of a table, in table order; InputError naming the file, the line and the column."""
    path = os.path.normpath(path or default_path())
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().split("\n")
    except FileNotFoundError:
        raise NotFound(path, "file", "a case table (tab-separated: case, install, layout, cure)", "no such file") from None
    except IsADirectoryError:
        raise InputError(path, "file", "a case table (tab-separated: case, install, layout, cure)", "a folder") from None
    header: Optional[List[str]] = None
    out: Dict[str, Case] = {}
    installs: Dict[str, Case] = {}
    for no, line in enumerate(lines, 1):
        if not line.strip() or line.startswith("#"):
            continue
        cols = line.split("\t")
        if header is None:
            header = cols
            if header != COLUMNS:
                raise InputError(path, f"line {no}", "the header line " + "\\t".join(COLUMNS), repr(line))
            continue
        if len(cols) != len(COLUMNS) or any(c.strip() == "" for c in cols):
            raise InputError(path, f"line {no}", f"{len(COLUMNS)} tab-separated columns ({', '.join(COLUMNS)}), none empty",
                             repr(line))
        name, install, layout, cure = cols
        for col, v in (("case", name), ("install", install)):
            if not _NAME.fullmatch(v):
                raise InputError(path, f"line {no}, column {col}", "a folder name (letters, digits, _ . -)", repr(v))
        if not _LAYOUT.fullmatch(layout):
            raise InputError(path, f"line {no}, column layout", "single, three or row<N> (N from 1 to 99)", repr(layout))
        sets = [] if cure == "-" else cure.split()
        for s in sets:
            if "=" not in s:
                raise InputError(path, f"line {no}, column cure", "key=value overrides separated by spaces, or -", repr(s))
        if name in out:
            raise InputError(path, f"line {no}, column case", "each case once", f"{name} again")
        c = Case(name, install, layout, sets, LABELS.get(name, name.replace("_", ", ")))
        first = installs.setdefault(install, c)
        if first.layout != layout:
            raise InputError(path, f"line {no}, column layout",
                             f"layout {first.layout}, the layout of installation {install}", layout)
        out[name] = c
    if not out:
        raise InputError(path, "rows", "at least one case row (case, install, layout, cure)", "none")
    return out


def installs(cases: Dict[str, Case]) -> Dict[str, Case]:
    """Each installation folder with the first case that names it (the one it runs and is indexed as)."""
    out: Dict[str, Case] = {}
    for c in cases.values():
        out.setdefault(c.install, c)
    return out
