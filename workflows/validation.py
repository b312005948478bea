#!/usr/bin/env python3
"""A small validation record of a scale run over several beds, for workflows/validation/<scale>/:
the study's Table 2 beside the mean and spread over the beds, the group ratios, the three trends the
study reports (reproduced or not, with the measured numbers), wall times per stage, the git revision
of the program that made every number, and the figures of the first bed. No HDF5 (the pipeline
regenerates everything: `make -f workflows/pipeline.mk SCALE=<scale> SEED=<k>`).

    /usr/bin/python3 workflows/validation.py --beds runs/paper/seed1 runs/paper/seed2 ... \
        --out workflows/validation/paper

A bed folder counts when its index holds all three cases (single_open, three_open, three_closed);
the others are listed as incomplete.

    /usr/bin/python3 workflows/validation.py --variant capsule_tip --beds runs/paper/seed1 ... --out DIR

reads instead the three cases that workflows/sensitivity.py ran on each bed as variant NAME
(<bed>/sens/NAME/: its own index, the single pile at its top, the row's cases beside it); the bed's
deposition comes from the bed's own index.
"""
import argparse
import csv
import io
import math
import os
import re
import shutil
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "python", "src"))
import pilebed  # noqa: E402
from pilebed import atomic, reference, stats  # noqa: E402
from pilebed.scripts import run_main  # noqa: E402

import verdict  # noqa: E402

CASES = ["single_open", "three_open", "three_closed"]
STUDY = {c: (v["R_t"], v["R_p"], v["R_s"]) for c, v in reference.TABLE2.items()}


def q(ix, sql, args=()):
    return ix.rows(sql, args)


def open_index(path):
    """A bed's or a sensitivity variant's index, of whatever schema version it was made with (records are kept)."""
    return pilebed.open_index(path, min_version=1)


def ms(v):
    return stats.mean_sd(v)


def pm(v, d=2, scale=1.0):
    m, s = ms(v)
    if not math.isfinite(m):
        return "–"
    return f"{scale * m:,.{d}f}" + (f" ± {scale * s:,.{d}f}" if math.isfinite(s) else "")


# A sensitivity variant's index holds its pile stages but not the bed they branch from (the bed's own index
# does), so its cases are read from the capacities of its newest successful load run per case, the same
# rows table2 shows for a pipeline bed (the reported pile: the single one or the row's centre, which indexes
# of every schema version name by role), and the ratio is taken against its own single pile.
SENS_CASES = """
SELECT c.name AS case_name, k.R_p_plus_R_s AS R_t, k.R_p, k.R_s, r.run_id AS load_run_id
FROM runs r JOIN cases c ON c.case_id = r.case_id
JOIN capacities k ON k.run_id = r.run_id AND k.kind = 'at_0.1D' AND k.role IN ('single', 'centre')
WHERE r.stage = 'load' AND r.status = 'ok'
  AND r.run_id = (SELECT MAX(r2.run_id) FROM runs r2 WHERE r2.case_id = r.case_id AND r2.stage = 'load' AND r2.status = 'ok')
"""


def variant_figures(folder, variant, figdir):
    """The pipeline's figures of a sensitivity variant's cases: its checkpoints are linked into the
    pipeline's layout (bed.h5, single_open/, three/installed.h5, three_open/, three_closed/) in a
    temporary folder, which the figure script reads as it reads a pipeline bed; PNG only here."""
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "figures"))
    import figures
    d = os.path.join(folder, "sens", variant)
    links = {"bed.h5": os.path.join(folder, "bed.h5"), "three/installed.h5": os.path.join(d, "three", "installed.h5")}
    for stage in ("installed", "cured", "loaded"):
        links[f"single_open/{stage}.h5"] = os.path.join(d, f"{stage}.h5")
    for c in ("three_open", "three_closed"):
        for stage in ("cured", "loaded"):
            links[f"{c}/{stage}.h5"] = os.path.join(d, c, f"{stage}.h5")
    with tempfile.TemporaryDirectory() as tmp:
        for rel, src in links.items():
            os.makedirs(os.path.dirname(os.path.join(tmp, rel)), exist_ok=True)
            os.symlink(os.path.abspath(src), os.path.join(tmp, rel))
        work = os.path.join(tmp, "figures")
        os.makedirs(work)
        made = figures.make_all(tmp, None, work)
        os.makedirs(figdir, exist_ok=True)
        out = []
        for title, png in made:
            if png:
                shutil.copy2(png, os.path.join(figdir, os.path.basename(png)))
            out.append((title, os.path.join(figdir, os.path.basename(png)) if png else None))
        return out


def bed_record(folder, variant=None):
    index = os.path.join(folder, "index.sqlite") if not variant else os.path.join(folder, "sens", variant, "index.sqlite")
    if not os.path.exists(index):
        return None
    db = open_index(index)
    t2 = {r["case_name"]: r for r in q(db, SENS_CASES if variant else "SELECT * FROM table2 ORDER BY bed_run_id DESC")}
    if any(c not in t2 for c in CASES):
        return None
    if variant:
        for c in CASES:
            t2[c]["R_t_ratio"] = t2[c]["R_t"] / t2["single_open"]["R_t"]
    rec = {"folder": folder, "cases": {}, "cost": {}}
    for c in CASES:
        r = t2[c]
        lm = {x["name"]: x["value"] for x in q(db, "SELECT name, value FROM metrics WHERE run_id = ?", (r["load_run_id"],))}
        rec["cases"][c] = {"R_t": r["R_t"], "R_p": r["R_p"], "R_s": r["R_s"], "ratio": r["R_t_ratio"],
                           "R_p_over_R_t": r["R_p"] / r["R_t"] if r["R_t"] else float("nan"),
                           "ring_share": lm.get("ring_share"), "D_over_d50": lm.get("D_over_d50"),
                           "R_p_inside": lm.get("R_p_inside"), "R_p_cap": lm.get("R_p_cap")}
    # Wall time and steps of every stage, and where the engine's time went and the peak resident memory, from
    # the metrics stages record since they account their phases (older runs: blank).
    wall_sql = """SELECT COALESCE(c.name, '(shared)') AS case_name, r.stage, r.wall_time_s, r.steps,
                  (SELECT value FROM metrics m WHERE m.run_id = r.run_id AND m.name = 'peak_rss_mib') AS rss,
                  (SELECT value FROM metrics m WHERE m.run_id = r.run_id AND m.name = 'time_forces_s') AS t_forces,
                  (SELECT value FROM metrics m WHERE m.run_id = r.run_id AND m.name = 'time_integrate_s') AS t_integrate,
                  (SELECT value FROM metrics m WHERE m.run_id = r.run_id AND m.name = 'time_neighbour_s') AS t_neighbour
                  FROM runs r LEFT JOIN cases c ON c.case_id = r.case_id WHERE r.status = 'ok' ORDER BY r.run_id"""
    if variant:  # the bed's own stages first (fit, deposit), from the bed's index
        bed_db = open_index(os.path.join(folder, "index.sqlite"))
        for r in q(bed_db, wall_sql):
            if r["stage"] in ("fit", "deposit"):
                rec["cost"][f"{r['case_name']}/{r['stage']}"] = r
    for r in q(db, wall_sql):
        rec["cost"][f"{r['case_name']}/{r['stage']}"] = r
    single = os.path.join(folder, "sens", variant, "loaded.h5") if variant else os.path.join(folder, "single_open", "loaded.h5")
    ck = pilebed.open_checkpoint(single)
    rec["revision"] = str(ck.provenance.get("git_revision", ck.provenance.get("program_version", "?")))
    rec["wall_model"] = ck.meta.get("piles", {}).get("wall_model", "capsule")
    return rec


def rows_record(path, revision, wall_model):
    """The bed records of an earlier record's beds.csv (and its costs.csv where present): the verdicts and
    tables of a record whose runs are gone are computed again from its own per-bed rows."""
    recs = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            r = recs.setdefault(row["bed"], {"folder": row["bed"], "cases": {}, "cost": {},
                                             "revision": row.get("revision") or revision,
                                             "wall_model": row.get("wall_model") or wall_model})
            num = lambda k: float(row[k]) if row.get(k) not in (None, "") else None
            r["cases"][row["case"]] = {k: num(k) for k in ("R_t", "R_p", "R_s", "R_p_over_R_t", "ratio", "ring_share",
                                                           "D_over_d50", "R_p_inside", "R_p_cap")}
    costs = os.path.join(os.path.dirname(path), "costs.csv")
    if os.path.exists(costs):
        with open(costs, newline="") as f:
            for row in csv.DictReader(f):
                if row["bed"] in recs:
                    recs[row["bed"]]["cost"][row["stage"]] = {
                        "wall_time_s": float(row["wall_time_s"]) if row["wall_time_s"] else None,
                        "steps": int(row["steps"]) if row["steps"] else None}
    for r in recs.values():
        if any(c not in r["cases"] for c in CASES):
            raise SystemExit(f"validation.py: {path}: bed {r['folder']}: expected rows for {', '.join(CASES)}")
        if not r["revision"] or not r["wall_model"]:
            raise SystemExit(f"validation.py: {path}: columns revision and wall_model: expected them, or "
                             "--revision and --wall-model")
    return list(recs.values())


def trend_lines(recs):
    """The study's trends judged by workflows/verdict.py's rule, as table lines and as trends.csv rows."""
    rows = verdict.trends([r["cases"] for r in recs])
    L = ["| trend | study | pilebed: mean [95% CI] (± half-width) | verdict |", "|---|---|---|---|"]
    for t in rows:
        L.append(f"| {t['what']} | {t['study']} | {t['cell']} | {t['verdict']} |")
    return rows, L


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--beds", nargs="+")
    src.add_argument("--rows", help="an earlier record's beds.csv: its tables and verdicts computed again")
    ap.add_argument("--out", required=True)
    ap.add_argument("--scale", default="paper")
    ap.add_argument("--variant", default=None, help="the cases workflows/sensitivity.py ran as this variant")
    ap.add_argument("--revision", default="", help="with --rows: the program revision where beds.csv lacks it")
    ap.add_argument("--wall-model", default="", help="with --rows: the wall model where beds.csv lacks it")
    a = ap.parse_args()
    recs, incomplete = [], []
    if a.rows:
        recs = rows_record(a.rows, a.revision, a.wall_model)
    else:
        for b in a.beds:
            r = bed_record(b, a.variant)
            (recs if r else incomplete).append(r if r else b)
    if not recs:
        sys.exit("validation.py: no bed folder holds all three cases: " + ", ".join(a.beds))
    os.makedirs(a.out, exist_ok=True)
    rows = [["case", "beds", "R_t", "R_t_sd", "R_p", "R_p_sd", "R_s", "R_s_sd", "R_p_over_R_t", "R_p_over_R_t_sd",
             "ratio", "ratio_sd"]]
    for c in CASES:
        row = [c, len(recs)]
        for k in ("R_t", "R_p", "R_s", "R_p_over_R_t", "ratio"):
            m, s = ms([r["cases"][c][k] for r in recs])
            row += [f"{m:.6g}", f"{s:.6g}" if math.isfinite(s) else ""]
        rows.append(row)
    write_csv(os.path.join(a.out, "table2.csv"), rows)
    bed_keys = ("R_t", "R_p", "R_s", "R_p_over_R_t", "ratio", "ring_share", "D_over_d50", "R_p_inside", "R_p_cap")
    rows = [["bed", "case", *bed_keys, "revision", "wall_model"]]
    for r in recs:
        for c in CASES:
            x = r["cases"][c]
            rows.append([r["folder"], c] + [f"{x[k]:.6g}" if x.get(k) is not None else "" for k in bed_keys]
                        + [r["revision"], r["wall_model"]])
    write_csv(os.path.join(a.out, "beds.csv"), rows)
    rows = [["bed", "stage", "wall_time_s", "steps"]]
    for r in recs:
        for k, c in r["cost"].items():
            rows.append([r["folder"], k, "" if c.get("wall_time_s") is None else f"{c['wall_time_s']:.6g}",
                         "" if c.get("steps") is None else c["steps"]])
    if len(rows) > 1:
        write_csv(os.path.join(a.out, "costs.csv"), rows)
    judged, tl = trend_lines(recs)
    rows = [["trend", "what", "study", "kind", "beds", "mean", "lo", "hi", "half_width", "verdict"]]
    for t in judged:
        rows.append([t["key"], t["what"], t["study"], t["kind"], t["n"]] +
                    [f"{t[k]:.6g}" for k in ("mean", "lo", "hi", "half")] + [t["verdict"]])
    write_csv(os.path.join(a.out, "trends.csv"), rows)

    n = len(recs)
    L = [f"# Validation record — scale `{a.scale}`, {n} bed{'s' if n != 1 else ''}\n",
         f"Program revision(s): {', '.join(sorted({r['revision'] for r in recs}))}; wall model: "
         f"{', '.join(sorted({r['wall_model'] for r in recs}))}"
         + (f" (sensitivity variant `{a.variant}`, `<bed>/sens/{a.variant}/`)" if a.variant else "")
         + f". Beds: {', '.join(r['folder'] for r in recs)}"
         + (f"; incomplete (not counted): {', '.join(incomplete)}" if incomplete else "") + ".\n",
         "Means ± sample standard deviation over the beds (no ± with one bed). kN per metre of thickness at "
         "settlement 0.1 D; R_t = R_p + R_s as the study's Table 2 sums it; ratios to the single open pile on the same bed.\n",
         "| | single, open | three-pile centre, open | three-pile centre, closed |", "|---|---|---|---|"]
    for k, lab, i in (("R_t", "R_t = R_p + R_s", 0), ("R_p", "R_p", 1), ("R_s", "R_s", 2)):
        L.append(f"| {lab}, pilebed | " + " | ".join(pm([r["cases"][c][k] for r in recs], 0, 1e-3) for c in CASES) + " |")
        L.append(f"| {lab}, study | " + " | ".join(f"{STUDY[c][i]:,} ({STUDY[c][i] / STUDY['single_open'][i]:.2f})" for c in CASES) + " |")
    L.append("| R_t ratio, pilebed | " + " | ".join(pm([r["cases"][c]["ratio"] for r in recs]) for c in CASES) + " |")
    L.append("| R_p/R_t, pilebed | " + " | ".join(pm([r["cases"][c]["R_p_over_R_t"] for r in recs]) for c in CASES) + " |")
    L.append("| ring share beneath the tip | " + " | ".join(pm([r["cases"][c]["ring_share"] for r in recs]) for c in CASES) + " |")
    if all(r["cases"][c].get("R_p_inside") is not None for r in recs for c in CASES):
        L.append("| R_p_inside (plug on the tip's inner ledge, in R_p) | "
                 + " | ".join(pm([r["cases"][c]["R_p_inside"] for r in recs], 0, 1e-3) for c in CASES) + " |")
        L.append("| R_p_cap (below the tip's lowest point) | "
                 + " | ".join(pm([r["cases"][c]["R_p_cap"] for r in recs], 0, 1e-3) for c in CASES) + " |")
    L.append("")
    L += ["## The study's trends\n",
          f"Judged by one rule (`workflows/verdict.py`, over the {n} bed{'s' if n != 1 else ''}): {verdict.RULE}. "
          "Differences are paired within each bed. The same verdicts are in `trends.csv`.\n"] + tl + [""]
    stages = list(dict.fromkeys(k for r in recs for k in r["cost"]))
    if stages:
        L += ["## Wall time per stage (s; steps in brackets; a 2-core machine shared with other work)\n",
              "| case / stage | " + " | ".join(f"bed {i + 1}" for i in range(n)) + " |", "|---|" + "---|" * n]
        for k in stages:
            cells = []
            for r in recs:
                c = r["cost"].get(k, {})
                ws, st = c.get("wall_time_s"), c.get("steps")
                cells.append("–" if ws is None else f"{ws:,.0f}" + (f" ({st:,})" if st is not None else ""))
            L.append(f"| {k} | " + " | ".join(cells) + " |")
        L.append("")
    costed = [(k, recs[0]["cost"][k]) for k in stages if recs[0]["cost"].get(k, {}).get("rss") is not None]
    if costed:
        L += ["Where the first bed's time went (the engine's phases, share of the stage's wall time) and the peak "
              "resident memory of each stage:\n",
              "| case / stage | forces | gather + kick + drift | neighbour list | peak memory (MiB) |", "|---|---|---|---|---|"]
        for k, c in costed:
            w = c["wall_time_s"] or float("nan")
            share = lambda x: "–" if x is None else f"{x / w:.0%}"
            L.append(f"| {k} | {share(c['t_forces'])} | {share(c['t_integrate'])} | {share(c['t_neighbour'])} | {c['rss']:,.0f} |")
        L.append("")
    fd = os.path.join(a.out, "figures")
    fig_src = os.path.join(recs[0]["folder"], "figures")
    if a.rows:
        # The record's figures stay as they are (their runs are gone), under the titles its README gave them.
        readme = os.path.join(a.out, "README.md")
        titled = re.findall(r"!\[(.*?)\]\(figures/(.*?\.png)\)", open(readme).read()) if os.path.exists(readme) else []
        names = [n for _, n in titled if os.path.exists(os.path.join(fd, n))]
        names += sorted(n for n in (os.listdir(fd) if os.path.isdir(fd) else []) if n.endswith(".png") and n not in names)
        title = {n: t for t, n in titled}
        if names:
            L.append("## Figures (first bed" + (f", variant `{a.variant}`" if a.variant else "") + ")\n")
            for name in names:
                L.append(f"![{title.get(name, name)}](figures/{name})\n")
    elif a.variant:
        made = variant_figures(recs[0]["folder"], a.variant, fd)
        L.append(f"## Figures (first bed, variant `{a.variant}`)\n")
        for title, png in made:
            if png:
                L.append(f"![{title}](figures/{os.path.basename(png)})\n")
    elif os.path.isdir(fig_src):
        os.makedirs(fd, exist_ok=True)
        L.append("## Figures (first bed)\n")
        for name in sorted(os.listdir(fig_src)):
            if name.endswith(".png"):
                shutil.copy2(os.path.join(fig_src, name), os.path.join(fd, name))
                L.append(f"![{name}](figures/{name})\n")
    rep = os.path.join(recs[0]["folder"], "report.md")
    if (os.path.exists(rep) and not a.variant) or (a.rows and os.path.exists(os.path.join(a.out, "report_bed1.md"))):
        if not a.rows:
            shutil.copy2(rep, os.path.join(a.out, "report_bed1.md"))
        L.append("The first bed's full report: [report_bed1.md](report_bed1.md) (its figure links point at the run folder; "
                 "the same figures are in `figures/` here).\n")
    notes = os.path.join(a.out, "NOTES.md")
    if os.path.exists(notes):
        L.append("What the numbers mean, measured: [NOTES.md](NOTES.md).\n")
    write_text(os.path.join(a.out, "README.md"), "\n".join(L) + "\n")
    print("\n".join(L))


def write_csv(path, rows):
    """Written whole under a temporary name, then renamed: a reader never sees half a table."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    write_text(path, buf.getvalue())


write_text = atomic.write_text


if __name__ == "__main__":
    run_main("validation.py", main)
