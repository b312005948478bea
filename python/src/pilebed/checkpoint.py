"""A stage checkpoint (bed.h5, installed.h5, cured.h5, loaded.h5, soil/*.h5), read and checked as the stages
read it: the seal, `file_type`, `schema_version`, the root's content digest, then every object of `/pilebed`
against its digest (results_schema/checkpoint.md). Nothing of a damaged file is returned.

    ck = pilebed.open_checkpoint("runs/tiny/single_open/loaded.h5")
    ck.provenance["git_revision"], ck.stage, ck.meta["piles"]["diameter"]
    ck.bodies["x"], ck.bodies.units["x"]           # numpy arrays by name, with units ("m")
    ck.series["settlement"], ck.series.units["p0_R_t"]
    ck.pile_series(ck.reported)["R_t"]             # the reported pile's records without the p<k>_ prefix
    ck.series.to_xarray()                          # xarray.Dataset (xarray optional)
"""
from __future__ import annotations

import os
import re
from typing import Any, Dict, Iterator, List, Mapping, Optional

import numpy as np

from . import h5seal
from .errors import InputError, MissingDependency, NotFound, SchemaError, SealError
from .jsonread import loads as json_loads

FILE_TYPE = "pilebed checkpoint"
SCHEMA_VERSION = 3  # kCheckpointSchemaVersion of core/io/checkpoint.hpp

# Units of the module's datasets (results_schema/checkpoint.md, "Module /pilebed"); "" for dimensionless
# values, ids and enumerations. tests/test_checkpoint_units.py holds this table equal to the page.
UNITS: Dict[str, Dict[str, str]] = {
    "bodies": {"id": "", "kind": "", "x": "m", "y": "m", "theta": "rad", "cos": "", "sin": "", "vx": "m s-1",
               "vy": "m s-1", "w": "rad s-1", "fx": "N", "fy": "N", "torque": "N m", "mass": "kg",
               "inertia": "kg m+2", "inv_mass": "kg-1", "inv_inertia": "kg-1 m-2", "pile": "", "elem_count": ""},
    "elements": {"id": "", "body": "", "ox": "m", "oy": "m", "radius": "m", "material": "", "xref": "m",
                 "yref": "m"},
    "segments": {"id": "", "body": "", "ax": "m", "ay": "m", "bx": "m", "by": "m", "half_t": "m", "material": "",
                 "pile": "", "tip_at_b": "", "inner_left": "", "role_override": "", "refx": "m", "refy": "m",
                 "line_points": "m", "line_cells": ""},
    "planes": {"id": "", "px": "m", "py": "m", "nx": "", "ny": "", "material": ""},
    "contacts": {"key": "", "fs": "N", "fx": "N", "fy": "N", "ta": "N m", "tb": "N m", "d_visc": "J",
                 "d_fric": "J", "w_bnd": "J", "vis_n": "N", "vis_t": "N", "line_points": "m", "line_cells": "",
                 "line_key": "", "line_kind": "", "line_role": "", "line_force": "N", "line_normal_force": "N"},
}
BODY_KINDS = {0: "dynamic (soil)", 1: "fixed (boundary circle)", 2: "kinematic (pile, joint pipe, frozen plug)"}

# Units of the stage series by name (results_schema/checkpoint.md "The pile stages' records",
# results_schema/biaxial.md "Records"); forces per metre of thickness. None: a name this table does not know.
_SERIES_UNITS = [
    (r"ledger_step|step|cons_step", ""), (r"ledger_time|time|cons_time", "s"), (r"ledger_err_rel", ""),
    (r"ledger_.*", "J"), (r"settlement|depth|tip_y|(p\d+_)?plug_length", "m"), (r"(p\d+_)?(ifr|plr)", ""),
    (r"p\d+_(R_\w+|W|total(_avg)?|ring|core)", "N m-1"), (r"snap_[xy][12]|disp_[xy]0|disp_d[xy]", "m"),
    (r"snap_fn?", "N m-1"), (r"drive_acc", ""),
    (r"eps_a|eps_v|porosity|coordination|unbalanced|inertial_number|servo_err|stress_diff", ""),
    (r"s1|s3|s1_contacts|s3_contacts|s_xy_contacts|s1_now|s3_now|q|p|cons_s_xx|cons_s_yy", "Pa"),
]


def series_unit(name: str) -> Optional[str]:
    for pattern, unit in _SERIES_UNITS:
        if re.fullmatch(pattern, name):
            return unit
    return None


class Table(Mapping[str, np.ndarray]):
    """Named columns (numpy arrays) with their units: a read-only mapping, and .to_dataframe()."""

    def __init__(self, name: str, columns: Dict[str, np.ndarray], units: Dict[str, Optional[str]]) -> None:
        self.name = name
        self._columns = columns
        self.units = units

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self._columns[key]
        except KeyError:
            raise KeyError(f"{self.name}: no column {key!r}; it has {', '.join(self._columns) or 'none'}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._columns)

    def __len__(self) -> int:
        return len(self._columns)

    def __repr__(self) -> str:
        return f"<pilebed table {self.name}: {', '.join(self._columns)}>"

    def to_dataframe(self) -> Any:
        """A pandas DataFrame of the columns that are one value per row (2-D columns left out)."""
        import pandas as pd
        one_d = {k: v for k, v in self._columns.items() if v.ndim == 1}
        return pd.DataFrame(one_d)


class Series(Table):
    """The stage's records over time, by name (their lengths may differ: the ledger has its own rows)."""

    def to_xarray(self) -> Any:
        """An xarray.Dataset: series of one length share a dimension, named by its axis series where there is one
        (settlement, time, depth, eps_a; ledger_step for the ledger), with the units as attributes."""
        try:
            import xarray as xr
        except ImportError:
            raise MissingDependency("xarray", "Series.to_xarray", "python3-xarray") from None
        by_len: Dict[int, List[str]] = {}
        for k, v in self._columns.items():
            by_len.setdefault(len(v), []).append(k)
        dims: Dict[str, str] = {}
        for n, names in by_len.items():
            axis = next((a for a in ("settlement", "time", "depth", "eps_a", "ledger_step", "cons_step") if a in names), None)
            for k in names:
                prefix = k.split("_", 1)[0] if k.startswith(("ledger_", "snap_", "disp_", "cons_")) else None
                dims[k] = f"{prefix}_row" if prefix and axis is None else (f"{axis}_row" if axis else f"{k}_row")
        data = {}
        for k, v in self._columns.items():
            attrs = {"unit": self.units.get(k)} if self.units.get(k) is not None else {}
            data[k] = xr.Variable((dims[k],), v, attrs=attrs)
        return xr.Dataset(data, attrs={"source": self.name})


class Checkpoint:
    """An open, checked checkpoint. Every array is read (and checked) when the file is opened."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.provenance: Dict[str, Any] = {}
        self.meta: Dict[str, Any] = {}
        self.bodies: Table
        self.elements: Table
        self.segments: Table
        self.planes: Table
        self.contacts: Table
        self.series: Series
        self.piles: Table
        self.datasets: Dict[str, np.ndarray] = {}  # every dataset under /pilebed by its path
        self.attrs: Dict[str, Dict[str, Any]] = {}  # the attributes of /pilebed and its groups (params, ledger, ...)
        self.schema_version = 0
        self.stage = ""
        self.partial = False

    def __repr__(self) -> str:
        return f"<pilebed checkpoint {self.path}: stage {self.stage}, {len(self.bodies['id'])} bodies>"

    @property
    def reported(self) -> int:
        """The pile the stage reports (meta.piles.reported: the single or the centre pile); 0 without piles."""
        return int(self.meta.get("piles", {}).get("reported", 0))

    def soil(self) -> np.ndarray:
        """Per body (row = stable id): True for free soil (kind 0, dynamic)."""
        return self.bodies["kind"] == 0

    def pile_series(self, pile: int) -> Series:
        """The series of pile `pile` without their p<k>_ prefix: R_p, R_s, R_t, ..."""
        p = f"p{pile}_"
        cols = {k[len(p):]: v for k, v in self.series.items() if k.startswith(p)}
        if not cols:
            raise NotFound(self.path, f"/pilebed/stage/series/{p}*", f"the records of pile {pile}",
                           f"none (piles recorded: {sorted({k.split('_')[0] for k in self.series if re.match(r'p[0-9]+_', k)}) or 'none'})")
        return Series(f"{self.path}: pile {pile}", cols, {k[len(p):]: u for k, u in self.series.units.items() if k.startswith(p)})


def _attr(path: str, f: Any, name: str) -> Any:
    if name not in f.attrs:
        raise SchemaError(path, f"/@{name}", "a root attribute of a pilebed checkpoint", "no such attribute")
    v = f.attrs[name]
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def open_checkpoint(path: "os.PathLike[str] | str") -> Checkpoint:
    """Open and check a checkpoint; NotFound, SchemaError or SealError (each naming the path and the object)."""
    import h5py
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise NotFound(path, "file", "a pilebed checkpoint (HDF5)", "no such file")
    sealed = h5seal.check_seal(path, "/pilebed")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise SchemaError(path, "file", "an HDF5 file (a pilebed checkpoint)", str(e)) from None
    ck = Checkpoint(path)
    with f:
        file_type = _attr(path, f, "file_type")
        if file_type != FILE_TYPE:
            raise SchemaError(path, "/@file_type", f'"{FILE_TYPE}"', f'"{file_type}"')
        version = int(_attr(path, f, "schema_version"))
        if version > SCHEMA_VERSION:
            raise SchemaError(path, "/@schema_version", f"at most {SCHEMA_VERSION}",
                              f"{version} (written by a newer pilebed: use that version's package to read it)")
        if version < SCHEMA_VERSION:
            raise SchemaError(path, "/@schema_version", str(SCHEMA_VERSION),
                              f"{version} (written by an older pilebed: run the stage that wrote it again)")
        if not sealed:
            raise SealError(path, "file seal", "the seal pilebed writes in the first 4 KiB of every checkpoint",
                            "none: the file was not written by pilebed, or its first bytes were overwritten")
        h5seal.verify_object(path, f)
        if "pilebed" not in f:
            raise SchemaError(path, "/pilebed", "the module group of a checkpoint", "none there")
        h5seal.verify_tree(path, f["pilebed"])
        ck.schema_version = version
        ck.provenance = {k: _attr(path, f, k) for k in sorted(f.attrs.keys()) if k != h5seal.DIGEST_ATTR}
        ck.stage = str(ck.provenance.get("stage", ""))
        ck.partial = bool(ck.provenance.get("partial", 0))
        m = f["pilebed"]

        def collect(o: Any) -> None:
            if isinstance(o, h5py.Dataset):
                ck.datasets[o.name] = np.asarray(o[()])
            else:
                ck.attrs[o.name] = {k: (v.decode() if isinstance(v, bytes) else v.item() if isinstance(v, np.generic) else v)
                                    for k, v in o.attrs.items() if k != h5seal.DIGEST_ATTR}
        h5seal.walk_tree(path, m, collect)

        def table(group: str) -> Table:
            g = f"/pilebed/{group}"
            if g not in ck.attrs:
                raise SchemaError(path, g, "a group of the checkpoint's module", "none there")
            cols = {k[len(g) + 1:]: v for k, v in ck.datasets.items() if k.startswith(g + "/") and "/" not in k[len(g) + 1:]}
            units = {k: UNITS.get(group, {}).get(k) for k in cols}
            return Table(f"{path}: {g}", cols, units)

        ck.bodies = table("bodies")
        ck.elements = table("elements")
        ck.segments = table("segments")
        ck.planes = table("planes")
        ck.contacts = table("contacts")
        if "/pilebed/stage/meta" not in ck.datasets:
            raise SchemaError(path, "/pilebed/stage/meta", "the stage's metadata (JSON)", "none there")
        raw = ck.datasets["/pilebed/stage/meta"][()]
        meta = json_loads(raw, path, "/pilebed/stage/meta")
        if not isinstance(meta, dict):
            raise InputError(path, "/pilebed/stage/meta", "a JSON object", type(meta).__name__)
        ck.meta = meta
        sp = "/pilebed/stage/series/"
        cols = {k[len(sp):]: v for k, v in ck.datasets.items() if k.startswith(sp)}
        ck.series = Series(f"{path}: /pilebed/stage/series", cols, {k: series_unit(k) for k in cols})
    pipes = ck.meta.get("piles", {}).get("pipes", [])
    pile_units = {"pile": "", "x": "m", "diameter": "m", "thickness": "m", "length": "m", "body": "",
                  "elements": "", "elem_radius": "m", "elem_pitch": "m", "tip_elements": "", "role": ""}
    cols = {}
    for key in pile_units:
        if pipes and all(key in p for p in pipes):
            cols[key] = np.asarray([p[key] for p in pipes])
    ck.piles = Table(f"{path}: meta.piles.pipes", cols, {k: pile_units[k] for k in cols})
    return ck


def provenance(path: "os.PathLike[str] | str") -> Dict[str, Any]:
    """The root attributes of a checkpoint (program version, git revision, stage, scene digest, parent digest,
    seed, ...) after the whole file is checked."""
    return dict(open_checkpoint(path).provenance)


__all__ = ["Checkpoint", "Table", "Series", "open_checkpoint", "provenance", "series_unit", "UNITS", "BODY_KINDS",
           "FILE_TYPE", "SCHEMA_VERSION", "SealError"]
