#!/usr/bin/env python3
"""The band of drawings: every variant of workflows/band.tsv run on the same beds by workflows/sensitivity.py,
then one table: per variant, each of the study's trends as mean [95% CI] over the beds with its verdict
(workflows/verdict.py's rule), R_p, R_p_inside and R_p_cap of every case, and what the variant cost.

    /usr/bin/python3 workflows/band.py --scale paper --seeds 1 2 3 --runs RUNS --build BUILD --threads 1 \
        --out DIR [--only elements joints_off ...] [--rows-from workflows/validation/band_paper/band_rows.csv]
    /usr/bin/python3 workflows/band.py --scale paper --seeds 1 2 3 --out DIR --tables-only --rows-from CSV

Each variant's runs go to <bed>/sens/<variant>/ (sensitivity.py's layout); its per-bed rows to
DIR/variants/<variant>/sensitivity.csv. Every stage runs with --resume and a finished case is never run again,
so the same command continues a killed band. Rows of beds run elsewhere join with --rows-from (a band_rows.csv);
a bed this run computes takes its rows from the run. --tables-only runs nothing: the tables from the rows.

Writes DIR/band_rows.csv (every variant's per-bed rows), DIR/band.csv (one row per variant and trend) and
DIR/band.md.
"""
import argparse
import csv
import io
import math
import os
import subprocess
import sys

import sensitivity
import verdict

HERE = os.path.dirname(os.path.abspath(__file__))
CASES = ["single_open", "three_open", "three_closed"]


def read_band(path):
    """The variants of a band file, in order; every base and install names an earlier variant. Exits naming the
    file, the line and the field."""
    out = []
    with open(path, newline="") as f:
        lines = [(n, l) for n, l in enumerate(f, start=1) if l.strip() and not l.startswith("#")]
    if not lines:
        sys.exit(f"band: {path}: expected a header line and variants")
    header = lines[0][1].rstrip("\n").split("\t")
    want = ["variant", "base", "install", "cases", "sets", "reading"]
    if header != want:
        sys.exit(f"band: {path}: line {lines[0][0]}: expected the columns {', '.join(want)} (tab-separated)")
    names = set()
    for n, l in lines[1:]:
        cells = l.rstrip("\n").split("\t")
        if len(cells) != len(want):
            sys.exit(f"band: {path}: line {n}: expected {len(want)} tab-separated fields, got {len(cells)}")
        v = dict(zip(want, cells))
        v["cases"] = v["cases"].split()
        for c in v["cases"]:
            if c not in CASES:
                sys.exit(f"band: {path}: line {n}: cases: expected some of {', '.join(CASES)}, got '{c}'")
        for k in ("base", "install"):
            if v[k] != "-" and v[k] not in names:
                sys.exit(f"band: {path}: line {n}: {k}: expected '-' or an earlier variant, got '{v[k]}'")
        if v["base"] == "-" and v["cases"][0] != "single_open":
            sys.exit(f"band: {path}: line {n}: cases: a variant without a base runs single_open first")
        if v["base"] != "-" and "single_open" in v["cases"]:
            sys.exit(f"band: {path}: line {n}: cases: a variant with a base takes its single pile from it")
        if v["variant"] in names:
            sys.exit(f"band: {path}: line {n}: variant: '{v['variant']}' twice")
        names.add(v["variant"])
        out.append(v)
    return out


def read_rows(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["seed"] = int(r["seed"])
        for k in r:
            if k not in sensitivity.TEXT_FIELDS and k != "seed":
                r[k] = float(r[k]) if r[k] not in ("", None) else math.nan
    return rows


def run_variant(a, v):
    cmd = [sys.executable, os.path.join(HERE, "sensitivity.py"), "--scale", a.scale, "--seeds", *map(str, a.seeds),
           "--variant", v["variant"], v["sets"], "--cases", *v["cases"], "--build", a.build, "--runs", a.runs,
           "--threads", str(a.threads), "--out", os.path.join(a.out, "variants", v["variant"])]
    if v["base"] != "-":
        cmd += ["--single-from", v["base"]]
    if v["install"] != "-":
        # The row's installation is the other variant's: linked into this variant's folder before it runs.
        for s in a.seeds:
            src = os.path.abspath(f"{a.runs}/{a.scale}/seed{s}/sens/{v['install']}/three/installed.h5")
            dst = f"{a.runs}/{a.scale}/seed{s}/sens/{v['variant']}/three/installed.h5"
            if not os.path.exists(src):
                sys.exit(f"band: variant {v['variant']}: install: no installation of {v['install']} at {src}")
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            if not os.path.lexists(dst):
                os.symlink(src, dst)
    print(f"band: {v['variant']}: {' '.join(cmd)}", flush=True)
    r = subprocess.run(cmd)
    if r.returncode != 0:
        sys.exit(f"band: variant {v['variant']}: sensitivity.py exited {r.returncode}")


def tables(a, band, rows):
    by = {}
    for r in rows:
        by.setdefault((r["variant"], r["seed"]), {})[r["case"]] = r
    names = {v["variant"]: v for v in band}

    def cases_of(name, seed):
        """A variant's cases on a bed: its own, then its base's (and the base's base's) for what it leaves."""
        got, n = {}, name
        while n != "-":
            for c, r in by.get((n, seed), {}).items():
                got.setdefault(c, r)
            n = names[n]["base"]
        return got

    out_rows = [["variant", "trend", "beds", "mean", "lo", "hi", "half_width", "verdict"]]
    md = [f"# The band of drawings — scale `{a.scale}`\n",
          f"Every variant of `workflows/band.tsv` on the beds of seeds {', '.join(map(str, a.seeds))} "
          "(`workflows/band.py`). Verdicts by one rule (`workflows/verdict.py`): " + verdict.RULE + ". "
          "A variant with a base takes the single pile of its ratios, and the cases it does not run, from the base "
          "on the same bed. Forces kN/m at settlement 0.1 D, of the reported pile (the single one, the row's centre); "
          "cost: the variant's own install + cure + load wall seconds per bed (mean), on a 2-core machine shared "
          "with other work.\n"]
    trend_keys = [t[0] for t in verdict.TRENDS]
    head = ("| variant | beds | " + " | ".join(t[1] for t in verdict.TRENDS) +
            " | beds to decide open − closed | cost (s/bed) |")
    md += ["## The study's trends per variant\n", "Study: " + "; ".join(f"{t[1]} {t[2]}" for t in verdict.TRENDS) + ". "
           "Beds to decide: how many beds the paired difference open − closed needs for its 95% interval to exclude "
           "zero, if these beds' mean and spread were the truth (`verdict.beds_to_decide`).\n",
           head, "|---|---|" + "---|" * len(trend_keys) + "---|---|"]
    detail = ["## The tip's share per variant and case (mean over the beds)\n",
              "| variant | case | beds | R_p | R_p_inside | R_p_cap | R_s | R_p/(R_p + R_s) | group ratio |",
              "|---|---|---|---|---|---|---|---|---|"]
    for v in band:
        name = v["variant"]
        beds = []
        for s in a.seeds:
            cs = cases_of(name, s)
            if not cs:
                continue
            beds.append({c: {"R_p": r["R_p"], "R_s": r["R_s"], "ratio": r["group_ratio"]} for c, r in cs.items()})
        judged = verdict.trends(beds)
        own = [by[(name, s)] for s in a.seeds if (name, s) in by]
        cost = [sum(r["wall_s"] for r in c.values()) for c in own]
        cells = [f"{t['cell']}: **{t['verdict']}**" if t["n"] else "–" for t in judged]
        mc = sum(cost) / len(cost) if cost else math.nan
        decide = verdict.beds_to_decide([b["three_open"]["ratio"] - b["three_closed"]["ratio"] for b in beds
                                         if "three_open" in b and "three_closed" in b])
        dc = "–" if decide is None else str(decide)
        md.append(f"| {name} | {len(own)} | " + " | ".join(cells) + f" | {dc} | {mc:,.0f} |" if cost else
                  f"| {name} | 0 | " + " | ".join(cells) + f" | {dc} | not run |")
        for t in judged:
            out_rows.append([name, t["key"], t["n"]] + [f"{t[k]:.6g}" for k in ("mean", "lo", "hi", "half")] + [t["verdict"]])
        for c in CASES:
            rs = [by[(name, s)][c] for s in a.seeds if c in by.get((name, s), {})]
            if not rs:
                continue
            mean = lambda k, sc=1.0: verdict.text(verdict.interval([sc * r.get(k, math.nan) for r in rs]), 0 if sc < 1 else 2)
            detail.append(f"| {name} | {c} | {len(rs)} | {mean('R_p', 1e-3)} | {mean('R_p_inside', 1e-3)} | "
                          f"{mean('R_p_cap', 1e-3)} | {mean('R_s', 1e-3)} | {mean('R_p_over_R_ps')} | {mean('group_ratio')} |")
    md.append("")
    md += detail + ["", "## The variants\n", "| variant | base | overrides | what in the text allows it |", "|---|---|---|---|"]
    for v in band:
        md.append(f"| {v['variant']} | {v['base']} | `{v['sets']}` | {v['reading']} |")
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(out_rows)
    sensitivity.write_replace(os.path.join(a.out, "band.csv"), buf.getvalue())
    sensitivity.write_replace(os.path.join(a.out, "band.md"), "\n".join(md) + "\n")
    print("\n".join(md))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", default="demo")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--band", default=os.path.join(HERE, "band.tsv"))
    ap.add_argument("--only", nargs="+", default=None, metavar="VARIANT", help="run only these variants (the tables "
                    "still show every variant with rows)")
    ap.add_argument("--build", default="build")
    ap.add_argument("--runs", default="runs")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rows-from", action="append", default=[], metavar="CSV")
    ap.add_argument("--tables-only", action="store_true")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    band = read_band(a.band)
    names = [v["variant"] for v in band]
    for n in a.only or []:
        if n not in names:
            sys.exit(f"band: --only: '{n}' is not a variant of {a.band} ({', '.join(names)})")
    os.makedirs(a.out, exist_ok=True)
    if not a.tables_only:
        for v in band:
            if a.only is None or v["variant"] in a.only:
                run_variant(a, v)
    rows, seen = [], set()
    vdir = os.path.join(a.out, "variants")
    for v in band:
        p = os.path.join(vdir, v["variant"], "sensitivity.csv")
        if os.path.exists(p):
            for r in read_rows(p):
                rows.append(r)
                seen.add((r["variant"], r["case"], r["seed"]))
    for p in a.rows_from:
        for r in read_rows(p):
            if r["variant"] in names and (r["variant"], r["case"], r["seed"]) not in seen:
                rows.append(r)
                seen.add((r["variant"], r["case"], r["seed"]))
    rows = [r for r in rows if r["seed"] in a.seeds]
    rows.sort(key=lambda r: (names.index(r["variant"]), CASES.index(r["case"]), r["seed"]))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=sensitivity.FIELDS, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    sensitivity.write_replace(os.path.join(a.out, "band_rows.csv"), buf.getvalue())
    tables(a, band, rows)


if __name__ == "__main__":
    main()
