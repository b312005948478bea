"""The package's small modules against values worked out independently of them."""
import math
import os
import re

import pytest

from paths import ROOT
from pilebed import InputError, atomic, checkpoint, jsonread, reference, stats


def test_student_t_interval_against_hand_values():
    assert stats.t975(1) == pytest.approx(math.tan(math.pi * 0.475), rel=1e-9)  # Cauchy: one degree of freedom
    assert stats.t975(4) == pytest.approx(2.7764451051977987, rel=1e-12)
    s = stats.summarize([1.0, 2.0, 3.0, None, 6.0])
    # mean 3, sample sd sqrt(((-2)^2 + 1 + 0 + 9) / 3) = sqrt(14/3)
    assert s.n == 4 and s.mean == 3.0 and s.sd == pytest.approx(math.sqrt(14 / 3), rel=1e-15)
    h = 3.182446305284263 * math.sqrt(14 / 3) / 2  # t(0.975, 3)
    assert s.ci_low == pytest.approx(3 - h, rel=1e-12) and s.ci_high == pytest.approx(3 + h, rel=1e-12)
    assert stats.summarize([5.0]) == stats.Summary(1, 5.0, None, None, None)
    assert stats.summarize([]).mean is None


def test_reference_numbers_are_the_studys_table():
    # The group ratios the study quotes are its Table 2's R_t over the single pile's.
    assert round(reference.ratio("three_open"), 2) == 0.81 and round(reference.ratio("three_closed"), 2) == 0.68


def test_unit_table_is_the_checkpoint_page():
    """Every dataset unit of pilebed.checkpoint.UNITS is the one results_schema/checkpoint.md gives."""
    page = open(os.path.join(ROOT, "results_schema", "checkpoint.md"), encoding="utf-8").read()
    page_units = {}
    for line in page.splitlines():
        cells = [c.strip() for c in line.split("|")]
        m = re.fullmatch(r"`/pilebed/(\w+)/(\w+)`", cells[1]) if len(cells) > 6 else None
        if m and cells[2] == "dataset":
            page_units[m.groups()] = cells[5]
    assert len(page_units) > 60
    for g, cols in checkpoint.UNITS.items():
        for k, u in cols.items():
            assert (g, k) in page_units, f"/pilebed/{g}/{k} is not on the page"
            assert page_units[(g, k)] == u, f"/pilebed/{g}/{k}: page {page_units[(g, k)]!r}, package {u!r}"
    for (g, k) in page_units:
        if g in checkpoint.UNITS:
            assert k in checkpoint.UNITS[g], f"/pilebed/{g}/{k}: on the page, not in the package's table"


def test_json_depth_bound_and_atomic_write(tmp_path):
    with pytest.raises(InputError) as e:
        jsonread.loads("[" * 65 + "]" * 65, "doc")
    assert str(e.value) == "doc: JSON at line 1, byte 65: expected arrays and objects nested at most 64 levels deep, got 65 levels"
    assert jsonread.loads('{"a": "[[[["}', "doc") == {"a": "[[[["}
    p = tmp_path / "x.md"
    atomic.write_text(str(p), "one")
    atomic.write_text(str(p), "two")
    assert p.read_text() == "two" and not (tmp_path / "x.md.tmp").exists()
