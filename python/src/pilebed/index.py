"""The run index (index.sqlite), read-only: its tables and views as pandas DataFrames (results_schema/index.md).
Every table here is one of the index's own views or tables, read as it is; what the index computes in C++
(the ensemble's intervals, the soil's envelopes, the costs) comes from `pilebed-query`, run on the same file.

    ix = pilebed.open_index("runs/tiny/index.sqlite")
    ix.table2()                 # the view table2: R_t = R_p + R_s, R_p, R_s and the ratios, per bed and case
    ix.capacities()             # the view case_capacities: the full decomposition of the reported pile
    ix.ensemble()               # pilebed-query table2 --ensemble: mean, sd, 95% CI over the beds
    ix.lineage(12)              # the run and its ancestors, back to the outlines
    ix.provenance(12)           # program revision, scene digest, seed, parameters of one run
"""
from __future__ import annotations

import csv
import io
import json
import os
import sqlite3
import subprocess
from typing import Any, Dict, List, Optional, Sequence

from .errors import InputError, NotFound, SchemaError

SCHEMA_VERSION = 4  # results_schema/index.sql


def _default_query() -> Optional[str]:
    env = os.environ.get("PILEBED_QUERY")
    if env:
        return env
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "build", "pilebed-query")
    return os.path.normpath(here) if os.path.exists(here) else None


class Index:
    """An open index. Each method is one query; nothing is cached, so a running pipeline's new rows show."""

    def __init__(self, path: str, query: Optional[str] = None, min_version: int = SCHEMA_VERSION) -> None:
        self.path = path
        self.query_program = query
        if not os.path.isfile(path):
            raise NotFound(path, "file", "a pilebed run index (SQLite)", "no such file")
        try:
            self._db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
            self._db.execute("SELECT count(*) FROM sqlite_master").fetchone()
        except sqlite3.DatabaseError as e:
            raise SchemaError(path, "file", "a pilebed run index (SQLite)", str(e)) from None
        try:
            (version,) = self._db.execute("SELECT MAX(version) FROM schema_version").fetchone()
        except sqlite3.DatabaseError:
            raise SchemaError(path, "schema_version", "a pilebed run index (its schema_version table)",
                              "an SQLite file without one") from None
        if not (min_version <= (version or 0) <= SCHEMA_VERSION):
            how = ("bring it to this build's schema with `pilebed-merge --index FILE`" if (version or 0) < SCHEMA_VERSION
                   else "written by a newer pilebed: use that version's package")
            raise SchemaError(path, "schema_version", str(SCHEMA_VERSION) if min_version == SCHEMA_VERSION
                              else f"{min_version} to {SCHEMA_VERSION}", f"{version} ({how})")
        self.schema_version = int(version)

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> "Index":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<pilebed index {self.path}>"

    # ---- plain SQL ----------------------------------------------------------------------------------------

    def sql(self, statement: str, args: Sequence[Any] = ()) -> Any:
        """One read-only statement as a DataFrame (the file is opened read-only: a write is refused)."""
        import pandas as pd
        try:
            cur = self._db.execute(statement, tuple(args))
        except sqlite3.DatabaseError as e:
            raise InputError(self.path, "SQL", "a statement this index can run", f"{e}: {statement}") from None
        cols = [c[0] for c in cur.description] if cur.description else []
        return pd.DataFrame.from_records(cur.fetchall(), columns=cols)

    def rows(self, statement: str, args: Sequence[Any] = ()) -> List[Dict[str, Any]]:
        """The same as a list of dicts (each value exactly as SQLite holds it)."""
        try:
            cur = self._db.execute(statement, tuple(args))
        except sqlite3.DatabaseError as e:
            raise InputError(self.path, "SQL", "a statement this index can run", f"{e}: {statement}") from None
        cols = [c[0] for c in cur.description] if cur.description else []
        return [dict(zip(cols, r)) for r in cur.fetchall()]

    # ---- the tables and views -----------------------------------------------------------------------------

    def runs(self, stage: Optional[str] = None, status: Optional[str] = None) -> Any:
        """Every run, oldest first, with its case and scale (pilebed-query runs)."""
        return self.sql("SELECT r.*, c.name AS case_name, c.scale FROM runs r LEFT JOIN cases c ON c.case_id = r.case_id"
                        " WHERE (?1 IS NULL OR r.stage = ?1) AND (?2 IS NULL OR r.status = ?2) ORDER BY r.run_id",
                        (stage, status))

    def cases(self) -> Any:
        return self.sql("SELECT c.case_id, c.name AS case_name, c.scale, c.description, count(r.run_id) AS runs"
                        " FROM cases c LEFT JOIN runs r ON r.case_id = c.case_id GROUP BY c.case_id ORDER BY c.case_id")

    def table2(self) -> Any:
        """The view table2: one row per bed and case."""
        return self.sql("SELECT * FROM table2 ORDER BY bed_run_id, load_run_id")

    def capacities(self) -> Any:
        """The view case_capacities: the reported pile of the newest ok load of each bed and case, at 0.1 D."""
        return self.sql("SELECT * FROM case_capacities ORDER BY bed_run_id, load_run_id")

    def all_capacities(self) -> Any:
        """The table capacities: every pile of every load run, both kinds (at_0.1D, max)."""
        return self.sql("SELECT * FROM capacities ORDER BY run_id, kind, pile_index")

    def group_ratios(self) -> Any:
        """The view group_ratios: the row's centre pile over the single pile, per bed."""
        return self.sql("SELECT * FROM group_ratios ORDER BY bed_run_id")

    def metrics(self, run_id: Optional[int] = None) -> Any:
        return self.sql("SELECT * FROM metrics WHERE ?1 IS NULL OR run_id = ?1 ORDER BY run_id, name", (run_id,))

    def metrics_of(self, run_id: int) -> Dict[str, Optional[float]]:
        """A run's metrics by name."""
        return {r["name"]: r["value"] for r in self.rows("SELECT name, value FROM metrics WHERE run_id = ?", (run_id,))}

    def parameters(self, run_id: int) -> Dict[str, Any]:
        """A run's parameters by name, each value as the stage wrote it: JSON text decoded, other text as it is
        (as a --set override reads its value)."""
        from .jsonread import MAX_DEPTH, loads, nesting
        self._run(run_id)
        out: Dict[str, Any] = {}
        for r in self.rows("SELECT name, value FROM parameters WHERE run_id = ? ORDER BY name", (run_id,)):
            v = r["value"]
            if isinstance(v, str):
                if nesting(v)[0] > MAX_DEPTH:
                    loads(v, self.path, f"parameters of run {run_id}: {r['name']}")  # refused, naming the parameter
                try:
                    v = json.loads(v)
                except ValueError:
                    pass  # not JSON: the text itself is the value
            out[r["name"]] = v
        return out

    def ledger(self, run_id: Optional[int] = None) -> Any:
        return self.sql("SELECT * FROM ledger WHERE ?1 IS NULL OR run_id = ?1 ORDER BY run_id, step", (run_id,))

    def studies(self, study: Optional[str] = None) -> Any:
        """The view study_variants: one row per study, variant and seed."""
        return self.sql("SELECT * FROM study_variants WHERE ?1 IS NULL OR study = ?1 ORDER BY study, seed, value, variant",
                        (study,))

    # ---- lineage and provenance ---------------------------------------------------------------------------

    def _run(self, run_id: int) -> Dict[str, Any]:
        r = self.rows("SELECT * FROM runs WHERE run_id = ?", (int(run_id),))
        if not r:
            (n,) = self._db.execute("SELECT count(*) FROM runs").fetchone()
            raise NotFound(self.path, f"runs.run_id {run_id}", "a run the index holds", f"none ({n} runs)")
        return r[0]

    def lineage(self, run_id: int) -> Any:
        """The run and its ancestors, back to the root, nearest first (Index::lineage of core/io/index.cpp)."""
        self._run(run_id)
        return self.sql(
            "WITH RECURSIVE chain (run_id, depth) AS ("
            " SELECT run_id, 0 FROM runs WHERE run_id = ?1 UNION ALL"
            " SELECT r.parent_run_id, chain.depth + 1 FROM chain JOIN runs r ON r.run_id = chain.run_id"
            " WHERE r.parent_run_id IS NOT NULL)"
            " SELECT chain.depth, r.*, c.name AS case_name, c.scale FROM chain JOIN runs r ON r.run_id = chain.run_id"
            " LEFT JOIN cases c ON c.case_id = r.case_id ORDER BY chain.depth", (int(run_id),))

    def parent(self, run_id: int) -> Optional[int]:
        p = self._run(run_id)["parent_run_id"]
        return None if p is None else int(p)

    def provenance(self, run_id: int) -> Dict[str, Any]:
        """Where a run's numbers come from: its stage, program version and revision, scene digest, seed, input
        and output digests, and its parameters."""
        r = self._run(run_id)
        keys = ["run_id", "stage", "status", "program_version", "git_revision", "scene_digest", "seed", "threads",
                "input_digest", "output_digest", "output_path", "parent_run_id", "started_at", "ended_at"]
        out = {k: r[k] for k in keys}
        out["parameters"] = self.parameters(run_id)
        return out

    # ---- what pilebed-query computes ----------------------------------------------------------------------

    def query_output(self, *args: str, format: str = "table") -> str:
        """What `pilebed-query --index PATH --format FORMAT ARGS` prints (table: aligned, rounded for reading;
        csv and json: every digit)."""
        program = self.query_program or _default_query()
        if not program or not os.path.exists(program):
            raise NotFound(program or "pilebed-query", "program",
                           "the pilebed-query program (open_index(path, query=...) or PILEBED_QUERY)", "not found")
        r = subprocess.run([program, "--index", self.path, "--format", format, *args], capture_output=True, text=True)
        if r.returncode != 0:
            raise InputError(self.path, f"pilebed-query {' '.join(args)}", "a table",
                             f"exit {r.returncode}: {r.stderr.strip()}")
        return r.stdout

    def query_text(self, *args: str) -> List[Dict[str, str]]:
        """The rows of `pilebed-query … --format csv ARGS` as dicts of their text ("" for none)."""
        return list(csv.DictReader(io.StringIO(self.query_output(*args, format="csv"))))

    def query(self, *args: str) -> Any:
        """`pilebed-query --index PATH --format csv ARGS` as a DataFrame (every digit kept)."""
        import pandas as pd
        text = self.query_output(*args, format="csv")
        if not text.strip():
            return pd.DataFrame()
        return pd.read_csv(io.StringIO(text), float_precision="round_trip", dtype={"seeds": str})

    def ensemble(self) -> Any:
        """Table 2 over the beds: per scale, case and quantity the beds, mean, sd and 95% CI (Student's t)."""
        return self.query("table2", "--ensemble")

    def ensemble_ratios(self) -> Any:
        """The group ratios and the paired open − closed difference over the beds."""
        return self.query("ratios", "--ensemble")

    def soil(self, fit: bool = False) -> Any:
        """The biaxial tests (one row per test), or with fit=True the Mohr–Coulomb envelope of each layer."""
        return self.query("soil", *(["--fit"] if fit else []))

    def costs(self) -> Any:
        """Where the time went: one row per stepping run and one for all."""
        return self.query("costs")


def open_index(path: "os.PathLike[str] | str", query: Optional[str] = None, min_version: int = SCHEMA_VERSION) -> Index:
    """Open a run index read-only; NotFound or SchemaError naming the file. `query`: the pilebed-query program
    for what the index computes in C++ (default: $PILEBED_QUERY, or build/pilebed-query of this checkout).
    `min_version`: an older schema this caller reads knowingly (a record's index kept as it was made); the
    methods then see that version's tables and views."""
    return Index(os.fspath(path), query, min_version)


def lineage(index: "Index | os.PathLike[str] | str", run_id: int) -> Any:
    ix = index if isinstance(index, Index) else open_index(index)
    return ix.lineage(run_id)


def copy_index(src: str, dst: str) -> None:
    """A copy of an index through SQLite's online backup (what the write-ahead log still holds included), landing
    under `dst` only once it is whole."""
    if not os.path.isfile(src):
        raise NotFound(src, "file", "a pilebed run index (SQLite) to copy", "no such file")
    s = sqlite3.connect(f"file:{src}?mode=ro", uri=True)
    d = sqlite3.connect(dst + ".partial")
    try:
        s.backup(d)
    finally:
        d.close()
        s.close()
    os.replace(dst + ".partial", dst)
