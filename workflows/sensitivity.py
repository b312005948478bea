#!/usr/bin/env python3
"""What decides R_p/R_t: the single open pile over several beds, one row per variant (issue: the
study reproduced). A plain loop: for each seed the bed of that seed (workflows/pipeline.mk SEED=k),
then for each variant install -> cure -> load of the single open pile with the variant's --set
overrides, each in its own folder, then one table of means and spreads over the beds.

    /usr/bin/python3 workflows/sensitivity.py --scale demo --seeds 1 2 3 \
        --variant capsule_t022 'pile.wall_model=capsule' \
        --variant elements 'pile.wall_model=elements' --out runs/demo/sensitivity

A variant whose loaded.h5 exists is not run again (delete its folder to redo it); every stage runs
with --resume, so a killed study continues where it stopped. Variants that change the bed (particle
size, chamber width) take --bed-set overrides: they get their own beds (SEED folder + variant name).

Writes <out>/sensitivity.csv (one row per variant and bed) and <out>/sensitivity.md (mean ± sample
standard deviation over the beds; n beds stated).

A study whose beds were run on different machines (a bed's runs gone, its row kept) goes on with
--rows-from: the per-bed rows of an earlier sensitivity.csv join the tables (those of this study's variants
and cases, run with the same overrides); a bed this run computes takes its row from the run.

    /usr/bin/python3 workflows/sensitivity.py --scale fine --seeds 3 --variant … \
        --rows-from workflows/validation/fine/sensitivity.csv --out DIR
"""
import argparse
import csv
import io
import math
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "python", "src"))
import pilebed  # noqa: E402
from pilebed import atomic, commands, jsonread  # noqa: E402
from pilebed import stats as pstats  # noqa: E402
from pilebed.scripts import run_main  # noqa: E402

# case: (pile layout, frozen plug while curing), as workflows/pipeline.mk runs them.
CASES = {"single_open": ("single", False), "three_open": ("three", False), "three_closed": ("three", True)}


def run(cmd, log):
    t0 = time.monotonic()
    with open(log, "a") as f:
        f.write("$ " + " ".join(cmd) + "\n")
        f.flush()
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        sys.exit(f"sensitivity: command failed (exit {r.returncode}), see {log}: {' '.join(cmd)}")
    return time.monotonic() - t0


def meta(path):
    return pilebed.open_checkpoint(path).meta


def reported_at_01D(lm):
    """A loaded state's reported pile (the layout's reported pipe, by position in its pipes) and its forces at
    settlement 0.1 D."""
    k = int(lm["piles"]["reported"])
    return k, lm["load"]["summary"]["piles"][k]["at_0.1D"]


def overburden(path, tip_y, width):
    """Vertical stress of the free soil above the tip level, Σ m g / chamber width (N/m² per metre of
    thickness): what a bearing-capacity factor is measured against."""
    b = pilebed.open_checkpoint(path).bodies
    kind, y, m = b["kind"], b["y"], b["mass"]
    return float(((kind == 0) & (y > tip_y)).astype(float) @ m) * 9.81 / width


def metrics(index, stage):
    ix = pilebed.open_index(index)
    rid = ix.rows("SELECT MAX(run_id) AS run_id FROM runs WHERE stage = ? AND status = 'ok'", (stage,))[0]["run_id"]
    out = ix.metrics_of(rid)
    ix.close()
    return out


def stats(v):
    return pstats.mean_sd(v, sd_of_one=0.0)


# One row of sensitivity.csv, in its column order; every other column is a number.
FIELDS = ["variant", "case", "seed", "R_p", "R_s", "R_t", "R_p_inside", "R_p_cap", "R_p_over_R_t", "R_p_cap_over_R_t", "R_p_over_R_ps",
          "group_ratio", "ring_share", "ifr_last_D", "plug_mode", "plr", "D_over_d50", "sigma_v", "N_q", "wall_s",
          "overrides"]
TEXT_FIELDS = {"variant", "case", "plug_mode", "overrides"}
# The columns of tables written before R_p_inside and R_p_cap were kept (read with those two unknown).
OLD_FIELDS = [f for f in FIELDS if f not in ("R_p_inside", "R_p_cap")]


def earlier_rows(path, variants, cases):
    """The per-bed rows of an earlier sensitivity.csv that belong to this study: those of its variants and
    cases (the others are left out, and counted in the second value returned). A row of one of its variants
    must have been run with the same overrides. variants: name -> overrides as the rows spell them. Raises
    ValueError naming the file, the row and the field."""
    try:
        f = open(path, newline="")
    except OSError as e:
        raise ValueError(f"{path}: cannot be read ({e.strerror})")
    with f:
        r = csv.DictReader(f)
        if r.fieldnames not in (FIELDS, OLD_FIELDS):
            raise ValueError(f"{path}: header: expected the columns {','.join(FIELDS)}")
        out, other = [], 0
        for n, row in enumerate(r, start=2):
            where = f"{path}: line {n}"
            if row["variant"] not in variants or row["case"] not in cases:
                other += 1
                continue
            if row["overrides"] != variants[row["variant"]]:
                raise ValueError(f"{where}: overrides: expected '{variants[row['variant']]}' (variant "
                                 f"{row['variant']} of this study), got '{row['overrides']}'")
            try:
                row["seed"] = int(row["seed"])
            except ValueError:
                raise ValueError(f"{where}: seed: expected an integer, got '{row['seed']}'")
            for k in FIELDS:
                if k in TEXT_FIELDS or k == "seed":
                    continue
                if k not in row:
                    row[k] = float("nan")
                    continue
                try:
                    row[k] = float(row[k])
                except ValueError:
                    raise ValueError(f"{where}: {k}: expected a number, got '{row[k]}'")
            out.append(row)
    return out, other


def write_replace(path, text):
    """The file under its name only once it is whole (written beside it, then renamed over it)."""
    atomic.write_text(path, text, newline="")


def write_tables(a, rows, final):
    """sensitivity.csv and .md over the rows so far (rewritten after every case, so a study that runs for
    days shows its finished beds; the last call, final, prints the table)."""
    if not rows:
        return
    order = {n: i for i, (n, _) in enumerate(a.variant)}
    rows = sorted(rows, key=lambda r: (order[r["variant"]], a.cases.index(r["case"]), r["seed"]))
    seeds = sorted({r["seed"] for r in rows})
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=FIELDS)
    w.writeheader()
    w.writerows(rows)
    write_replace(f"{a.out}/sensitivity.csv", buf.getvalue())
    cols = [("R_p", 1e-3, "%.0f"), ("R_s", 1e-3, "%.0f"), ("R_t", 1e-3, "%.0f"), ("R_p_over_R_ps", 1, "%.2f"),
            ("group_ratio", 1, "%.2f"),
            ("R_p_over_R_t", 1, "%.2f"),
            ("R_p_cap_over_R_t", 1, "%.2f"), ("ring_share", 1, "%.2f"), ("ifr_last_D", 1, "%.2f"),
            ("D_over_d50", 1, "%.1f"), ("sigma_v", 1e-3, "%.0f"), ("N_q", 1, "%.1f"), ("wall_s", 1, "%.0f")]
    lines = [f"Cases {', '.join(a.cases)}, reported pile (single or centre of the row), {a.scale} scale, mean ± sample standard deviation over the beds (seeds "
             f"{', '.join(map(str, seeds))}); forces kN/m at settlement 0.1 D; R_t = R_p + R_s + R_fe (eq. 6), R_p_over_R_ps = R_p / (R_p + R_s) as the study's Table 2 sums it (0.90 there, 85–90% in the text); group_ratio = (R_p + R_s) over the single pile's of the same variant and bed (study: open 0.81, closed 0.68); IFR over the last diameter of driving; "
             "wall time of install + cure + load in seconds; sigma_v (kPa) is the weight of the free soil above the tip level "
             "per chamber width, N_q = (R_p + R_s) / (D sigma_v) the bearing factor the run realised (the study: "
             "28,412 kN/m / (1 m · 378 kPa) = 75, with 5 m at 68 kN/m³ over 2 m at 19 kN/m³).", "",
             "| variant | case | beds | " + " | ".join(c for c, _, _ in cols) + " | plug modes | overrides |",
             "|---|---|---|" + "---|" * len(cols) + "---|---|"]
    for name, _ in a.variant:
        for case in a.cases:
            rs = [r for r in rows if r["variant"] == name and r["case"] == case]
            if not rs:
                continue
            cells = []
            for c, sc, fm in cols:
                m, s = stats([r[c] for r in rs])
                cells.append((fm % (sc * m)) + " ± " + (fm % (sc * s)))
            modes = ", ".join(r["plug_mode"] for r in rs)
            lines.append(f"| {name} | {case} | {len(rs)} | " + " | ".join(cells) + f" | {modes} | `{rs[0]['overrides']}` |")
    write_replace(f"{a.out}/sensitivity.md", "\n".join(lines) + "\n")
    if final:
        print("\n".join(lines))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", default="demo")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--variant", nargs=2, action="append", metavar=("NAME", "SETS"), required=True,
                    help="name and ';'-separated scene overrides for install, cure and load")
    ap.add_argument("--bed-set", nargs=2, action="append", default=[], metavar=("NAME", "SETS"),
                    help="overrides that also change the bed of variant NAME (its own beds)")
    ap.add_argument("--build", default="build")
    ap.add_argument("--runs", default="runs")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cases", nargs="+", default=["single_open"], choices=list(CASES),
                    help="cases per variant (default: the single open pile); the row's cases give group ratios "
                         "(centre pile's R_p + R_s over the single pile's of the same variant and bed: list single_open first)")
    ap.add_argument("--single-from", default=None, metavar="NAME",
                    help="the ratios' single pile is that of variant NAME on the same bed (<bed>/sens/NAME/), for a "
                         "variant that changes only what a single pile lacks (the joints): its own single is not run")
    ap.add_argument("--rows-from", action="append", default=[], metavar="CSV",
                    help="per-bed rows of an earlier sensitivity.csv of the same variants (beds run elsewhere); "
                         "a bed this run computes takes its row from the run")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    if a.single_from and "single_open" in a.cases:
        ap.error("--single-from: the single pile comes from the other variant, so leave single_open out of --cases")
    if not a.single_from and any(c != "single_open" for c in a.cases) and a.cases[0] != "single_open":
        ap.error("--cases: single_open must come first when the row's cases are asked for (the ratio's denominator)")
    scene = f"workflows/scales/{a.scale}.json"
    b = a.build
    bed_sets = {n: [x for x in s.split(";") if x] for n, s in a.bed_set}
    # Each variant's overrides as its rows spell them (bed overrides first).
    spelled = {n: ";".join(bed_sets.get(n, []) + [x for x in sets.split(";") if x]) for n, sets in a.variant}
    kept, seen = [], {}
    for path in a.rows_from:
        try:
            rs, other = earlier_rows(path, spelled, a.cases)
        except ValueError as e:
            sys.exit(f"sensitivity: --rows-from {e}")
        print(f"sensitivity: --rows-from {path}: {len(rs)} rows of this study's variants and cases"
              + (f" ({other} of others left out)" if other else ""), flush=True)
        for r in rs:
            key = (r["variant"], r["case"], r["seed"])
            if key in seen:
                sys.exit(f"sensitivity: --rows-from {path}: variant {key[0]}, case {key[1]}, seed {key[2]}: "
                         f"expected one row for each bed, and {seen[key]} has it already")
            seen[key] = path
        kept += rs
    kept = [r for r in kept if r["seed"] not in a.seeds]
    os.makedirs(a.out, exist_ok=True)
    rows = kept
    for name, sets in a.variant:
        ov = [x for x in sets.split(";") if x]
        for seed in a.seeds:
            extra = bed_sets.get(name, [])
            bed_dir = f"{a.runs}/{a.scale}/seed{seed}" + (f"/bed_{name}" if extra else "")
            bed = f"{bed_dir}/bed.h5"
            log = f"{a.out}/sensitivity.log"
            if not os.path.exists(bed):
                if extra:
                    os.makedirs(bed_dir, exist_ok=True)
                    shapes = f"{a.runs}/{a.scale}/seed{seed}/shapes.h5"
                    run(["make", "--no-print-directory", "-f", "workflows/pipeline.mk", f"SCALE={a.scale}", f"SEED={seed}",
                         f"THREADS={a.threads}", f"BUILD={b}", f"RUNS={a.runs}", shapes], log)
                    run(commands.stage("deposit", build=b, inp=shapes, out=bed, scene=scene,
                                       index=f"{bed_dir}/index.sqlite", scale=None, threads=a.threads, seed=seed,
                                       sets=extra), log)
                else:
                    run(["make", "--no-print-directory", "-f", "workflows/pipeline.mk", f"SCALE={a.scale}", f"SEED={seed}",
                         f"THREADS={a.threads}", f"BUILD={b}", f"RUNS={a.runs}", bed], log)
            d = f"{bed_dir}/sens/{name}"
            os.makedirs(d, exist_ok=True)
            index = f"{d}/index.sqlite"
            timing = f"{d}/timing.json"
            wall = jsonread.load(timing) if os.path.exists(timing) else {}
            single = None
            if a.single_from:
                other = f"{bed_dir}/sens/{a.single_from}/loaded.h5"
                if not os.path.exists(other):
                    sys.exit(f"sensitivity: --single-from {a.single_from}: no single pile loaded at {other}")
                _, op = reported_at_01D(meta(other))
                single = op["R_p"] + op["R_s"]
            for case in a.cases:
                layout, frozen_plug = CASES[case]

                def stage(name, inp, out, stage_case, frozen):
                    return commands.stage(name, build=b, inp=inp, out=out, scene=scene, index=index, scale=a.scale,
                                          threads=a.threads, case=stage_case,
                                          sets=[f"pile.layout={layout}", f"seed={seed}"] + extra + ov
                                          + (["cure.plug=frozen"] if frozen else []))
                # The single pile keeps the variant folder itself (older studies resume there); the row's
                # installation is shared by its open and closed cases, as in workflows/pipeline.mk.
                ci = d if case == "single_open" else f"{d}/three"
                cc = d if case == "single_open" else f"{d}/{case}"
                os.makedirs(ci, exist_ok=True)
                os.makedirs(cc, exist_ok=True)
                if not os.path.exists(f"{cc}/loaded.h5"):
                    key = "install" if case == "single_open" else "three/install"
                    if not os.path.exists(f"{ci}/installed.h5"):
                        wall[key] = run(stage("install", bed, f"{ci}/installed.h5",
                                              "single_open" if case == "single_open" else "three_open", False), log)
                    wall[f"{case}/cure"] = run(stage("cure", f"{ci}/installed.h5", f"{cc}/cured.h5", case, frozen_plug), log)
                    wall[f"{case}/load"] = run(stage("load", f"{cc}/cured.h5", f"{cc}/loaded.h5", case, frozen_plug), log)
                    atomic.write_json(timing, wall)
                lm = meta(f"{cc}/loaded.h5")
                im = meta(f"{ci}/installed.h5")
                k, pile = reported_at_01D(lm)
                plug = im["install"]["plug"][k]
                mt = metrics(index, "load")
                ch = lm["piles"]["chamber"]
                sv = overburden(f"{cc}/cured.h5", lm["load"]["tip_y_start"], ch["right"] - ch["left"])
                D = lm["piles"]["diameter"]
                R_ps = pile["R_p"] + pile["R_s"]
                if case == "single_open":
                    single = R_ps
                stage_wall = sum(v for key, v in wall.items()
                                 if key.startswith(f"{case}/") or key == ("install" if case == "single_open" else "three/install")
                                 or (case == "single_open" and key in ("cure", "load")))
                rows.append({
                    "variant": name, "case": case, "seed": seed, "R_p": pile["R_p"], "R_s": pile["R_s"], "R_t": pile["R_t"],
                    "R_p_inside": pile["R_p_inside"], "R_p_cap": pile["R_p_cap"],
                    "R_p_over_R_t": pile["R_p"] / pile["R_t"] if pile["R_t"] else float("nan"),
                    "R_p_cap_over_R_t": pile["R_p_cap"] / pile["R_t"] if pile["R_t"] else float("nan"),
                    "R_p_over_R_ps": pile["R_p"] / R_ps if R_ps else float("nan"),
                    "group_ratio": R_ps / single if single else float("nan"),
                    "ring_share": pile["ring_share"], "ifr_last_D": plug["ifr_last_D"], "plug_mode": plug["mode"],
                    "plr": plug["plr"], "D_over_d50": mt.get("D_over_d50", float("nan")),
                    "sigma_v": sv, "N_q": R_ps / (D * sv),
                    "wall_s": stage_wall, "overrides": spelled[name],
                })
                print(f"{name} {case} seed {seed}: R_p/R_t {rows[-1]['R_p_over_R_t']:.3f}, R_t {1e-3 * pile['R_t']:.0f} kN/m, "
                      f"ratio {rows[-1]['group_ratio']:.3f}, ring {pile['ring_share']:.3f}, IFR {plug['ifr_last_D']:.2f} "
                      f"({plug['mode']})", flush=True)
                write_tables(a, rows, final=False)
    write_tables(a, rows, final=True)

if __name__ == "__main__":
    run_main("sensitivity.py", main)
