"""The user's case end to end: what its scene changed reached the stages, the report covers its own cases, and
the package reads every result of it; each number checked against another record of the same quantity."""
import os
import re
import shutil
import sqlite3
import struct
import subprocess

import numpy as np
import pytest

from paths import BUILD, PYTHON, ROOT
import pilebed
from pilebed import h5seal


def test_the_scene_and_the_cases_reached_the_stages(user_run):
    bed = user_run["bed"]
    ix = pilebed.open_index(bed / "index.sqlite")
    runs = ix.runs(status="ok")
    assert sorted(runs.stage.tolist()) == ["cure", "cure", "deposit", "fit", "install", "install", "load", "load"]
    assert set(runs.scale.dropna()) == {"wide"}
    assert sorted(ix.cases().case_name) == ["single_open", "three_open"]
    for rid in runs[runs.stage.isin(["install", "cure", "load"])].run_id:
        p = ix.parameters(int(rid))
        assert p["pile.diameter"] == 0.6 and p["pile.gap"] == 0.3, p
        assert p["chamber.width"] == 8.0  # tiny's, inherited
    ck = pilebed.open_checkpoint(bed / "three_open" / "loaded.h5")
    assert ck.meta["piles"]["diameter"] == 0.6 and ck.meta["piles"]["gap"] == 0.3
    main = ck.piles["role"] != "joint"
    x = sorted(ck.piles["x"][main])
    assert len(x) == 3 and np.allclose(np.diff(x), 0.6 + 0.3), x  # centre to centre: D + gap
    assert np.all(ck.piles["diameter"][main] == 0.6)
    joints = sorted(ck.piles["x"][~main])  # a joint pipe in the middle of each gap
    assert np.allclose(joints, [(x[0] + x[1]) / 2, (x[1] + x[2]) / 2]), joints
    assert (bed / "report.md").exists()
    report = (bed / "report.md").read_text()
    assert "| | single, open | three, open |" in report
    print(f"user case: {' '.join(user_run['command'])}: {user_run['seconds']:.0f} s")


def test_the_index_tables_are_the_stages_records(user_run):
    bed = user_run["bed"]
    ix = pilebed.open_index(bed / "index.sqlite")
    caps = ix.capacities().set_index("case_name")
    t2 = ix.table2().set_index("case_name")
    for case in ("single_open", "three_open"):
        ck = pilebed.open_checkpoint(bed / case / "loaded.h5")
        at = ck.meta["load"]["summary"]["piles"][ck.reported]["at_0.1D"]  # the stage's own record, in the file
        c = caps.loc[case]
        for k in ("R_p", "R_fi", "W", "R_s_direct", "R_fe"):
            assert c[k] == at[k], (case, k)
        assert t2.loc[case, "R_t"] == c["R_p_plus_R_s"] == c["R_p"] + (c["R_fi"] + c["W"])
        assert int(c["load_run_id"]) == int(t2.loc[case, "load_run_id"])
    assert t2.loc["three_open", "R_t_ratio"] == t2.loc["three_open", "R_t"] / t2.loc["single_open", "R_t"]
    g = ix.group_ratios().iloc[0]
    assert g["three_open_R_p_plus_R_s_ratio"] == t2.loc["three_open", "R_t_ratio"]
    assert g["three_closed_R_t_ratio"] is None  # no closed case in this user's table


def test_lineage_and_provenance(user_run):
    bed = user_run["bed"]
    ix = pilebed.open_index(bed / "index.sqlite")
    load = int(ix.table2().set_index("case_name").loc["three_open", "load_run_id"])
    chain = pilebed.lineage(ix, load)
    assert chain.stage.tolist() == ["load", "cure", "install", "deposit", "fit"]
    assert chain.depth.tolist() == [0, 1, 2, 3, 4]
    prov = ix.provenance(load)
    ck = pilebed.open_checkpoint(bed / "three_open" / "loaded.h5")
    for k in ("git_revision", "program_version", "scene_digest", "seed"):
        assert prov[k] == ck.provenance[k], k  # the index's row and the file's root attributes
    assert prov["output_digest"] == h5seal.digest_file(str(bed / "three_open" / "loaded.h5"))
    cured = pilebed.open_checkpoint(bed / "three_open" / "cured.h5")
    assert ck.provenance["parent_digest"] == h5seal.digest_file(cured.path)
    assert prov["parameters"]["pile.layout"] == "three"
    with pytest.raises(pilebed.NotFound) as e:
        ix.lineage(10 ** 6)
    assert e.value.path == str(bed / "index.sqlite") and "1000000" in e.value.field


def test_the_query_programs_tables(user_run):
    ix = pilebed.open_index(user_run["bed"] / "index.sqlite", query=os.path.join(BUILD, "pilebed-query"))
    ens = ix.ensemble().set_index(["case_name", "quantity"])
    t2 = ix.table2().set_index("case_name")
    assert ens.loc[("three_open", "R_t"), "mean"] == t2.loc["three_open", "R_t"]  # one bed: its value
    assert int(ens.loc[("three_open", "R_t"), "beds"]) == 1 and np.isnan(ens.loc[("three_open", "R_t"), "ci95_low"])
    costs = ix.costs()
    assert set(costs.stage) >= {"deposit", "install", "cure", "load", "(all)"}


def test_bad_index_input(user_run, tmp_path):
    with pytest.raises(pilebed.NotFound) as e:
        pilebed.open_index(tmp_path / "none.sqlite")
    assert e.value.path == str(tmp_path / "none.sqlite")
    old = tmp_path / "old.sqlite"
    shutil.copy(user_run["bed"] / "index.sqlite", old)
    with sqlite3.connect(old) as db:
        db.execute("DELETE FROM schema_version WHERE version = 4")
        db.execute("INSERT OR IGNORE INTO schema_version (version) VALUES (3)")
    with pytest.raises(pilebed.SchemaError) as e:
        pilebed.open_index(old)
    assert e.value.field == "schema_version" and e.value.got.startswith("3 (") and "pilebed-merge" in str(e.value)
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database" * 100)
    with pytest.raises(pilebed.SchemaError):
        pilebed.open_index(junk)


def test_checkpoint_tables_units_and_xarray(user_run):
    ck = pilebed.open_checkpoint(user_run["bed"] / "single_open" / "loaded.h5")
    b, e = ck.bodies, ck.elements
    assert len(e["id"]) == int(b["elem_count"].sum()) and np.array_equal(b["id"], np.arange(len(b["id"])))
    assert b.units["x"] == "m" and b.units["mass"] == "kg" and ck.contacts.units["d_visc"] == "J"
    assert ck.stage == "load" and not ck.partial
    assert int(ck.soil().sum()) == int((b["kind"] == 0).sum()) > 100
    assert ck.series.units["settlement"] == "m" and ck.series.units["p0_R_t"] == "N m-1"
    ds = ck.series.to_xarray()
    assert ds["p0_R_t"].dims == ("settlement_row",) and ds["p0_R_t"].attrs["unit"] == "N m-1"
    assert np.array_equal(ds["settlement"].values, ck.series["settlement"])
    df = b.to_dataframe()
    assert list(df.x) == list(b["x"])
    # The pile's records at 0.1 D are the load summary's.
    pile = ck.pile_series(ck.reported)
    assert pile["R_t"].max() >= ck.meta["load"]["summary"]["piles"][ck.reported]["at_0.1D"]["R_p"]


def test_to_xarray_without_xarray_says_so(user_run, monkeypatch):
    import sys
    ck = pilebed.open_checkpoint(user_run["bed"] / "single_open" / "cured.h5")
    monkeypatch.setitem(sys.modules, "xarray", None)
    with pytest.raises(pilebed.MissingDependency) as e:
        ck.series.to_xarray()
    assert isinstance(e.value, ImportError) and "python3-xarray" in str(e.value)


def _dataset_offset(path, name):
    import h5py
    with h5py.File(path, "r") as f:
        d = f[name]
        return d.id.get_offset(), d[()].tobytes()


def test_a_damaged_checkpoint_names_the_object_as_the_stages_do(user_run, tmp_path):
    src = user_run["bed"] / "single_open" / "cured.h5"
    bad = tmp_path / "cured.h5"
    shutil.copy(src, bad)
    off, data = _dataset_offset(str(src), "/pilebed/bodies/vx")
    raw = bytearray(bad.read_bytes())
    at = next(o for o in (off, off + h5seal.SEAL_BYTES) if raw[o:o + len(data)] == data)
    raw[at + 3] ^= 0x10
    bad.write_bytes(bytes(raw))
    with pytest.raises(pilebed.SealError) as e:
        pilebed.open_checkpoint(bad)
    assert e.value.path == str(bad) and e.value.field == "/pilebed/bodies/vx", str(e.value)
    # The stages' reader names the same object.
    r = subprocess.run([os.path.join(BUILD, "pilebed-load"), "--in", str(bad), "--out", str(tmp_path / "l.h5"),
                        "--scene", os.path.join(ROOT, "workflows", "scales", "tiny.json"),
                        "--index", str(tmp_path / "i.sqlite")], capture_output=True, text=True)
    assert r.returncode == 2 and f"{bad}: /pilebed/bodies/vx: expected" in r.stderr, r.stderr
    # Resealed (the bytes match a new seal), the content digest still finds it.
    reseal(bad)
    with pytest.raises(pilebed.SealError) as e:
        pilebed.open_checkpoint(bad)
    assert e.value.field == "/pilebed/bodies/vx" and "content with the digest stored beside it" in str(e.value)


def reseal(path):
    raw = bytearray(open(path, "rb").read())
    text = f"pilebed file seal 1\nsize {len(raw)}\ndigest {h5seal.digest_bytes(bytes(raw[4096:]))}\n".encode()
    raw[:4096] = text + b"\0" * (4096 - len(text))
    open(path, "wb").write(bytes(raw))


def test_an_older_checkpoint_schema_is_refused(user_run, tmp_path):
    import h5py
    old = tmp_path / "bed.h5"
    shutil.copy(user_run["bed"] / "bed.h5", old)
    with h5py.File(old, "r+") as f:
        f.attrs.modify("schema_version", np.int32(2))
    reseal(old)
    with pytest.raises(pilebed.SchemaError) as e:
        pilebed.open_checkpoint(old)
    assert e.value.field == "/@schema_version" and e.value.expected == "3" and e.value.got.startswith("2 (")
    with pytest.raises(pilebed.NotFound):
        pilebed.open_checkpoint(tmp_path / "none.h5")


def test_the_example_plots_the_load_settlement_curve(user_run, tmp_path):
    png = tmp_path / "ls.png"
    r = subprocess.run([PYTHON, os.path.join(ROOT, "python", "examples", "load_settlement.py"), str(user_run["bed"]),
                        str(png)], capture_output=True, text=True, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    head = png.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    w, h = struct.unpack(">II", head[16:24])
    assert w >= 600 and h >= 400
    assert re.search(r"load \d+ <- cure \d+ <- install \d+ <- deposit \d+ <- fit \d+", r.stdout), r.stdout
