"""pilebed: read the results of pilebed's virtual pile load tests.

    import pilebed
    ix = pilebed.open_index("runs/tiny/index.sqlite")      # tables and views as pandas DataFrames
    ix.table2(); ix.capacities(); ix.ensemble()
    ck = pilebed.open_checkpoint("runs/tiny/single_open/loaded.h5")  # sealed, digests checked
    ck.series["settlement"], ck.pile_series(ck.reported)["R_t"]
    pilebed.lineage(ix, run_id), ix.provenance(run_id)

Errors: pilebed.Error and its kinds NotFound, SchemaError, SealError, InputError (errors.py). The modules
cases, reference, stats, atomic, commands and scene serve the workflow scripts too. Imports are lazy, so that
reading a case table or a scene does not load numpy, h5py or pandas.
"""
from __future__ import annotations

from typing import Any

from .errors import Error, InputError, MissingDependency, NotFound, SchemaError, SealError

__version__ = "0.1.0"

_LAZY = {
    "open_index": ("index", "open_index"), "Index": ("index", "Index"), "lineage": ("index", "lineage"),
    "open_checkpoint": ("checkpoint", "open_checkpoint"), "Checkpoint": ("checkpoint", "Checkpoint"),
    "provenance": ("checkpoint", "provenance"), "read_cases": ("cases", "read_cases"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib
        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(f".{mod}", __name__), attr)
    if name in ("atomic", "cases", "checkpoint", "commands", "h5seal", "index", "jsonread", "reference", "scene",
                "stats", "scripts"):
        import importlib
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'pilebed' has no attribute {name!r}")


__all__ = ["Error", "InputError", "MissingDependency", "NotFound", "SchemaError", "SealError", "open_index",
           "open_checkpoint", "lineage", "provenance", "read_cases", "Index", "Checkpoint"]
