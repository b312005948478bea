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
import math
import os
import shutil
import sqlite3
import sys
import tempfile

import h5py
from scipy.stats import t as student_t

import json_read

CASES = ["single_open", "three_open", "three_closed"]
STUDY = {"single_open": (28412, 25504, 2870), "three_open": (23054, 21360, 1503), "three_closed": (19185, 15400, 3785)}


def q(db, sql, args=()):
    cur = db.execute(sql, args)
    cols = [c[0] for c in cur.description]
    return [dict(zip(cols, r)) for r in cur.fetchall()]


def ms(v):
    v = [x for x in v if x is not None and math.isfinite(x)]
    if not v:
        return float("nan"), float("nan")
    m = sum(v) / len(v)
    return m, (math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else float("nan"))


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
    db = sqlite3.connect(f"file:{index}?mode=ro", uri=True)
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
                           "ring_share": lm.get("ring_share"), "D_over_d50": lm.get("D_over_d50")}
    # Wall time and steps of every stage, and where the engine's time went and the peak resident memory, from
    # the metrics stages record since they account their phases (older runs: blank).
    wall_sql = """SELECT COALESCE(c.name, '(shared)') AS case_name, r.stage, r.wall_time_s, r.steps,
                  (SELECT value FROM metrics m WHERE m.run_id = r.run_id AND m.name = 'peak_rss_mib') AS rss,
                  (SELECT value FROM metrics m WHERE m.run_id = r.run_id AND m.name = 'time_forces_s') AS t_forces,
                  (SELECT value FROM metrics m WHERE m.run_id = r.run_id AND m.name = 'time_integrate_s') AS t_integrate,
                  (SELECT value FROM metrics m WHERE m.run_id = r.run_id AND m.name = 'time_neighbour_s') AS t_neighbour
                  FROM runs r LEFT JOIN cases c ON c.case_id = r.case_id WHERE r.status = 'ok' ORDER BY r.run_id"""
    if variant:  # the bed's own stages first (fit, deposit), from the bed's index
        bed_db = sqlite3.connect(f"file:{os.path.join(folder, 'index.sqlite')}?mode=ro", uri=True)
        for r in q(bed_db, wall_sql):
            if r["stage"] in ("fit", "deposit"):
                rec["cost"][f"{r['case_name']}/{r['stage']}"] = r
    for r in q(db, wall_sql):
        rec["cost"][f"{r['case_name']}/{r['stage']}"] = r
    single = os.path.join(folder, "sens", variant, "loaded.h5") if variant else os.path.join(folder, "single_open", "loaded.h5")
    with h5py.File(single, "r") as f:
        rec["revision"] = f.attrs.get("git_revision", f.attrs.get("program_version", b"?"))
        rec["revision"] = rec["revision"].decode() if isinstance(rec["revision"], bytes) else str(rec["revision"])
        raw = f["/pilebed/stage/meta"][()]
        meta = json_read.loads(raw, single, "/pilebed/stage/meta")
        rec["wall_model"] = meta.get("piles", {}).get("wall_model", "capsule")
    return rec


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--beds", nargs="+", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--scale", default="paper")
    ap.add_argument("--variant", default=None, help="the cases workflows/sensitivity.py ran as this variant")
    a = ap.parse_args()
    recs, incomplete = [], []
    for b in a.beds:
        r = bed_record(b, a.variant)
        (recs if r else incomplete).append(r if r else b)
    if not recs:
        sys.exit("validation.py: no bed folder holds all three cases: " + ", ".join(a.beds))
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "table2.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["case", "beds", "R_t", "R_t_sd", "R_p", "R_p_sd", "R_s", "R_s_sd", "R_p_over_R_t", "R_p_over_R_t_sd",
                    "ratio", "ratio_sd"])
        for c in CASES:
            row = [c, len(recs)]
            for k in ("R_t", "R_p", "R_s", "R_p_over_R_t", "ratio"):
                m, s = ms([r["cases"][c][k] for r in recs])
                row += [f"{m:.6g}", f"{s:.6g}" if math.isfinite(s) else ""]
            w.writerow(row)
    with open(os.path.join(a.out, "beds.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["bed", "case", "R_t", "R_p", "R_s", "R_p_over_R_t", "ratio", "ring_share", "D_over_d50"])
        for r in recs:
            for c in CASES:
                x = r["cases"][c]
                w.writerow([r["folder"], c] + [f"{x[k]:.6g}" if x[k] is not None else "" for k in
                                               ("R_t", "R_p", "R_s", "R_p_over_R_t", "ratio", "ring_share", "D_over_d50")])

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
    L.append("")
    sp = ms([r["cases"]["single_open"]["R_p_over_R_t"] for r in recs])[0]
    ro = ms([r["cases"]["three_open"]["ratio"] for r in recs])[0]
    rc = ms([r["cases"]["three_closed"]["ratio"] for r in recs])[0]
    so = ms([r["cases"]["three_open"]["R_s"] for r in recs])[0]
    sc = ms([r["cases"]["three_closed"]["R_s"] for r in recs])[0]
    def ci(v, scale=1.0, d=2):
        """95% confidence interval of the mean, Student's t with n − 1 degrees of freedom."""
        v = [x for x in v if x is not None and math.isfinite(x)]
        if len(v) < 2:
            return "–"
        m, sd = ms(v)
        h = student_t.ppf(0.975, len(v) - 1) * sd / math.sqrt(len(v))
        return f"[{scale * (m - h):,.{d}f}, {scale * (m + h):,.{d}f}]"

    def paired(a_case, b_case, key):
        return [r["cases"][a_case][key] - r["cases"][b_case][key] for r in recs]

    L += ["## The study's trends\n",
          f"Reproduced: judged on the mean over the {n} bed{'s' if n != 1 else ''}. 95% CI: the confidence interval of "
          "the mean (Student's t over the beds); for a comparison, of the difference paired within each bed — "
          "where it contains zero the beds cannot tell the two apart.\n",
          "| trend | study | pilebed (mean) | 95% CI | reproduced |", "|---|---|---|---|---|",
          f"| R_p/R_t of the single open pile in 0.80–0.95 | 0.85–0.90 | {sp:.2f} | "
          f"{ci([r['cases']['single_open']['R_p_over_R_t'] for r in recs])} | {'yes' if 0.80 <= sp <= 0.95 else 'no'} |",
          f"| open group ratio ≈ 0.8 (0.7–0.9) | 0.81 | {ro:.2f} | {ci([r['cases']['three_open']['ratio'] for r in recs])} | "
          f"{'yes' if 0.7 <= ro <= 0.9 else 'no'} |",
          f"| closed group ratio below open (open − closed > 0) | 0.81 − 0.68 = 0.13 | {ro - rc:+.2f} | "
          f"{ci(paired('three_open', 'three_closed', 'ratio'))} | {'yes' if rc < ro else 'no'} |",
          f"| R_s of the closed centre pile above the open one (closed − open, kN/m) | 3,785 − 1,503 = 2,282 | "
          f"{1e-3 * (sc - so):+,.0f} | {ci(paired('three_closed', 'three_open', 'R_s'), 1e-3, 0)} | {'yes' if sc > so else 'no'} |", ""]
    stages = list(dict.fromkeys(k for r in recs for k in r["cost"]))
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
    if a.variant:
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
    if os.path.exists(rep) and not a.variant:
        shutil.copy2(rep, os.path.join(a.out, "report_bed1.md"))
        L.append("The first bed's full report: [report_bed1.md](report_bed1.md) (its figure links point at the run folder; "
                 "the same figures are in `figures/` here).\n")
    with open(os.path.join(a.out, "README.md"), "w") as f:
        f.write("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
