#!/usr/bin/env python3
"""Every number a README quotes from a validation record, checked against the record's CSV.

    /usr/bin/python3 workflows/tools/record_numbers.py [FILE.md ...]   (default: README.md and
                                                                       workflows/validation/README.md)

A quoted table sits between `<!-- table2: DIR -->` (or `<!-- trends: DIR -->`) and `<!-- end table2 -->`
(`<!-- end trends -->`), DIR a record folder holding table2.csv (trends.csv). Each number shown must be the
CSV's value rounded to the digits shown; each verdict must be the CSV's. Exit 0 when all agree, 1 naming the
file, the line and what differs, 2 on a malformed block.
"""
import csv
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "workflows"))
from validation import CASES, STUDY  # noqa: E402

NUM = re.compile(r"[+-]?\d[\d,]*(?:\.\d+)?")


def numbers(cell):
    """The numbers of a cell as (value, digits after the point), the typographic minus read as '-'."""
    cell = cell.replace("−", "-")
    out = []
    for m in NUM.finditer(cell):
        t = m.group(0).replace(",", "")
        out.append((float(t), len(t.split(".")[1]) if "." in t else 0))
    return out


def agrees(shown, value):
    v, d = shown
    return abs(v - value) <= 0.5 * 10 ** (-d) + 1e-9 * max(1.0, abs(value))


def blocks(lines, kind):
    for i, line in enumerate(lines):
        m = re.match(rf"<!-- {kind}: (\S+) -->", line.strip())
        if not m:
            continue
        end = next((j for j in range(i + 1, len(lines)) if lines[j].strip() == f"<!-- end {kind} -->"), None)
        if end is None:
            raise ValueError(f"line {i + 1}: <!-- {kind}: {m.group(1)} --> without <!-- end {kind} -->")
        rows = [(j + 1, [c.strip() for c in lines[j].strip().strip("|").split("|")])
                for j in range(i + 1, end) if lines[j].startswith("|") and not lines[j].startswith("|---")]
        yield m.group(1), rows[1:]  # the header row is not data


def check(path):
    errs = []
    lines = open(path, encoding="utf-8").read().splitlines()
    for rec, rows in blocks(lines, "table2"):
        with open(os.path.join(ROOT, rec, "table2.csv"), newline="") as f:
            t2 = {r["case"]: r for r in csv.DictReader(f)}
        for ln, cells in rows:
            label, vals = cells[0], cells[1:]
            if len(vals) != len(CASES):
                raise ValueError(f"{path}: line {ln}: expected {len(CASES)} cases")
            for c, cell in zip(CASES, vals):
                got = numbers(cell)
                if label.endswith(", study"):
                    want = [STUDY[c][0]] if label.startswith("R_p + R_s") else \
                        [STUDY[c][0] / STUDY["single_open"][0]] if label.startswith("group ratio") else None
                elif label.startswith("R_p + R_s"):
                    want = [float(t2[c]["R_t"]) * 1e-3] + ([float(t2[c]["R_t_sd"]) * 1e-3] if t2[c]["R_t_sd"] else [])
                elif label.startswith("group ratio"):
                    want = [float(t2[c]["ratio"])] + ([float(t2[c]["ratio_sd"])] if c != "single_open" and t2[c]["ratio_sd"] else [])
                else:
                    want = None
                if want is None:
                    raise ValueError(f"{path}: line {ln}: a row label the check does not know: '{label}'")
                if len(got) != len(want) or not all(agrees(g, w) for g, w in zip(got, want)):
                    errs.append(f"{path}: line {ln}: {label}, {c}: shows '{cell}', {rec}/table2.csv gives "
                                + " ± ".join(f"{w:.6g}" for w in want))
    for rec, rows in blocks(lines, "trends"):
        with open(os.path.join(ROOT, rec, "trends.csv"), newline="") as f:
            tr = {r["what"]: r for r in csv.DictReader(f)}
        for ln, cells in rows:
            what, cell, verdict = cells[0], cells[2], cells[-1]
            r = tr.get(what)
            if r is None:
                errs.append(f"{path}: line {ln}: trend '{what}' is not in {rec}/trends.csv")
                continue
            want = [float(r["mean"]), float(r["lo"]), float(r["hi"])] + ([float(r["half_width"])] if "±" in cell else [])
            got = numbers(cell)
            if len(got) != len(want) or not all(agrees(g, w) for g, w in zip(got, want)):
                errs.append(f"{path}: line {ln}: {what}: shows '{cell}', {rec}/trends.csv gives mean {want[0]:.6g} "
                            f"[{want[1]:.6g}, {want[2]:.6g}]")
            if verdict.strip("*") != r["verdict"]:
                errs.append(f"{path}: line {ln}: {what}: verdict '{verdict}', {rec}/trends.csv says '{r['verdict']}'")
    return errs


def main():
    files = sys.argv[1:] or [os.path.join(ROOT, "README.md"), os.path.join(ROOT, "workflows", "validation", "README.md")]
    errs = []
    for p in files:
        try:
            errs += check(p)
        except (ValueError, KeyError, OSError) as e:
            print(f"record_numbers: {p}: {e}", file=sys.stderr)
            return 2
    for e in errs:
        print(e, file=sys.stderr)
    return 1 if errs else 0


if __name__ == "__main__":
    sys.exit(main())
