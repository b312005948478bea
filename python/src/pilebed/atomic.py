"""Files written whole or not at all: the text goes to `<path>.tmp` beside it, then is renamed over `path`, so a
reader never meets half a file and a killed writer leaves the previous one."""
from __future__ import annotations

import json
import os
from typing import Any, Callable, IO


def write_text(path: str, text: str, newline: "str | None" = None) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w", newline=newline) as f:
        f.write(text)
    os.replace(tmp, path)


def write_json(path: str, value: Any, indent: int = 1) -> None:
    write_text(path, json.dumps(value, indent=indent) + "\n")


def write_with(path: str, write: Callable[[IO[str]], None], newline: "str | None" = None) -> None:
    """`write(f)` fills the file; it lands under `path` only once it returns."""
    tmp = f"{path}.tmp"
    with open(tmp, "w", newline=newline) as f:
        write(f)
    os.replace(tmp, path)


def save_figure(fig: Any, path_png: str, dpi: int = 130, pdf: bool = True) -> str:
    """A matplotlib figure as PNG (and PDF beside it), each written to a temporary name and renamed."""
    root, _ = os.path.splitext(path_png)
    outs = [(path_png, {"dpi": dpi})] + ([(root + ".pdf", {})] if pdf else [])
    for out, kw in outs:
        ext = os.path.splitext(out)[1]
        tmp = f"{root}.tmp{ext}"
        fig.savefig(tmp, **kw)
        os.replace(tmp, out)
    return path_png
