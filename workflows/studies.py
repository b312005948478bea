#!/usr/bin/env python3
"""Speed against accuracy, measured for every knob (`make studies`).

A study is a set of variants of one base case, each one setting of one knob made with --set overrides on
the same bed. Each variant branches from the deepest checkpoint it shares with the base case (workflows/
pipeline.mk makes that: the bed, the installed piles, the cured piles) and runs only the stages the knob acts
on, tagged in the scale's index with --study/--variant, so that `pilebed-query studies` lists one row per
variant: its cost (wall time, steps, element-steps/s of the stages it ran), its answer (R_t, R_p/R_t, group
ratios when the row's cases run), its energy error and its change against the study's most accurate setting
and against halving and doubling.

    /usr/bin/python3 workflows/studies.py --scale tiny --build build --runs runs            (every study)
    /usr/bin/python3 workflows/studies.py --scale demo --studies load_rate cure_time        (some)
    /usr/bin/python3 workflows/studies.py --scale demo --seeds 1 2 3 --studies load_rate    (pooled over beds)

One bed is one draw of a chaotic granular path (the `replicate` study measures how far R_t moves for a
change of a few parts per million): with --seeds the same studies run on every bed (runs/<scale>/seed<k>/)
and a pooled report (<runs>/<scale>/studies_pooled/) gives, per variant, the change of R_t against the
reference paired bed by bed, its mean and 95% interval over the beds, and the cheapest setting whose whole
interval lies within the quasi-static criterion.

    /usr/bin/python3 workflows/studies.py --scale paper --seed 1 --base-variant capsule_tip 'pile.wall_model=capsule_tip' \
        --studies load_rate --cases single_open three_open three_closed

branches instead from the cases that workflows/sensitivity.py ran on the bed as that variant (<bed>/sens/NAME/),
as they are: the study-scale base case costs hours, and a sensitivity record already holds it. Its overrides go
to every study stage; the studies write to <bed>/sens/NAME/studies/ and a copy of the variant's index there.

A variant whose output exists is not run again; every stage runs with --resume. A variant that stops (the
installation refusing 350 m/s, a guard) is a result, not an error: its row says why, and the studies go
on. The report (<runs>/<scale>/studies/studies.md, one table and one figure of error against wall time per
knob, and the recommended setting of each knob) is rewritten from the index at the end.
"""
import argparse
import csv
import io
import os
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "python", "src"))
import pilebed  # noqa: E402
from pilebed import atomic, commands, jsonread, stats  # noqa: E402
from pilebed import cases as case_table  # noqa: E402
from pilebed.scripts import run_main  # noqa: E402

# case: (pile layout, installation folder, overrides of its cure), from workflows/cases.tsv.
CASES = {c.name: (c.layout, c.install, c.cure) for c in case_table.read_cases().values()}
STAGES = ["deposit", "install", "cure", "load"]
QS_TOL = 0.03      # the quasi-static criterion: R_t within 3% ...
ENERGY_TOL = 0.05  # ... and the energy residual within 5% (MDPI Geotechnics 6(1):9)


def fmt_value(v):
    return f"{v:.6g}"


def exact(v):
    """A value as an override that reads back to the same double (a step at a guard's limit must not round up)."""
    return repr(float(v))


def study_table(scene, limits):
    """The studies: name -> (first stage the knob acts on, [(value, [overrides])], reference value, what the
    reference means, speed_only). `limits` holds the base runs' dt_limit per stage, or is None (no dt study)."""
    pile, cure, load, parts = scene["pile"], scene["cure"], scene["load"], scene["particles"]
    rate = load["rate"]
    rates = sorted({0.1, 0.3, rate / 2, rate, 2 * rate})
    dt_f = [0.05, 0.1, 0.25, 0.5, 1.0]
    size = [0.75, 1.0, 1.5]
    width = [0.75, 1.0, 1.5]
    skin = scene.get("skin", 0.01)
    resort = scene.get("numerics", {}).get("resort_every", 50)
    t = {
        # The resolution of any one-bed study: the same case with every step changed by a few parts per
        # million, which changes nothing a user could mean but, a granular bed being chaotic, the path the
        # grains take. The spread of R_t over these replicates is the floor below which a knob's change on
        # this bed is not the knob's.
        "replicate": ("install", [(k, [f"pile.dt={exact((1 + 1e-6 * k) * scene['pile']['dt'])}",
                                       f"cure.dt={exact((1 + 1e-6 * k) * scene['cure']['dt'])}",
                                       f"load.dt={exact((1 + 1e-6 * k) * scene['load']['dt'])}"]) for k in range(4)], 0,
                      "the scale's steps; variant k: every step × (1 + k·10⁻⁶)", False),
        "install_speed": ("install", [(v, [f"pile.install_speed={v}"]) for v in [0.7, 3.5, 35.0, 350.0]], 0.7,
                          "the slowest driving", False),
        "cure_time": ("cure", [(v, [f"cure.time={v}"]) for v in [0.1, 0.5, 1.0, 2.0, 3.0]], 3.0,
                      "the longest hold", False),
        "load_rate": ("load", [(v, [f"load.rate={fmt_value(v)}"]) for v in rates], min(rates),
                      "the slowest loading", False),
        # Only where the base runs recorded their largest steps (limits is None otherwise).
        **({"dt": ("install", [(f, [f"pile.dt={exact(f * limits['install'])}", f"cure.dt={exact(f * limits['cure'])}",
                                    f"load.dt={exact(f * limits['load'])}"]) for f in dt_f], min(dt_f),
                   "the smallest step (fraction of the largest the guard accepts)", False)} if limits else {}),
        # Finer grains are lighter: every step scales with the size (the critical step goes as √(m/k) ∝ size
        # in 2D), coarser ones keep the scale's.
        "particle_scale": ("deposit", [(k, [f"particles.size_min={fmt_value(k * parts['size_min'])}",
                                            f"particles.size_max={fmt_value(k * parts['size_max'])}"] +
                                        [f"{sec}.dt={exact(min(1.0, k) * scene[sec]['dt'])}" for sec in ("deposit", "pile", "cure", "load")])
                                       for k in size],
                           min(size), "the finest particles (factor on size_min and size_max; dt scaled with them below 1)", False),
        "chamber_width": ("deposit", [(k, [f"chamber.width={fmt_value(k * scene['chamber']['width'])}"]) for k in width],
                          max(width), "the widest chamber (factor on chamber.width)", False),
        # Model only what the scene needs: curing and loading with the soil beyond k pile diameters of the
        # row frozen (numerics.freeze_far_field); off is the reference.
        "far_field": ("cure", [(k, [f"numerics.freeze_far_field={exact(k * pile['diameter'])}"]) for k in [0, 1, 2, 4, 8]],
                      0, "nothing frozen (variant k: the soil beyond k D of the row frozen while curing and loading)",
                      False),
        "skin": ("install", [(v, [f"skin={fmt_value(v)}"]) for v in sorted({skin / 4, skin / 2, skin, 2 * skin})], skin,
                 "the scale's skin (speed only: any change beyond round-off is a bug)", True),
        "resort_every": ("install", [(v, [f"numerics.resort_every={v}"]) for v in sorted({0, 10, resort, 200})], resort,
                         "the scale's cadence (speed only: any change beyond round-off is a bug)", True),
    }
    return t


def bed_folder(a, seed):
    return f"{a.runs}/{a.scale}" + (f"/seed{seed}" if seed else "")


def study_index(a, seed):
    """The index the studies of a bed write to: the bed's own, or with --base-variant a copy of the variant's."""
    r = bed_folder(a, seed)
    return f"{r}/sens/{a.base_variant[0]}/studies/index.sqlite" if a.base_variant else f"{r}/index.sqlite"


class Runner:
    def __init__(self, a):
        self.a = a
        self.r = bed_folder(a, a.seed)
        self.scene = f"workflows/scales/{a.scale}.json"
        self.index = study_index(a, a.seed)
        # With --base-variant the base case is the one workflows/sensitivity.py ran on this bed as that variant
        # (its folder: the single pile at the top, the row's installation in three/, its cases beside it), used
        # as it is; its overrides go to every stage of every study variant, and the studies write to a copy of
        # its index (the sensitivity record's own index is left as it was).
        self.base_dir = f"{self.r}/sens/{a.base_variant[0]}" if a.base_variant else None
        self.base_sets = [x for x in a.base_variant[1].split(";") if x] if a.base_variant else []
        self.dir = f"{self.base_dir}/studies" if self.base_dir else f"{self.r}/studies"
        os.makedirs(self.dir, exist_ok=True)
        self.log = f"{self.dir}/studies.log"
        self.last_line = ""
        sp = f"{self.dir}/stopped.json"
        self.stopped = jsonread.load(sp) if os.path.exists(sp) else {}

    def sh(self, cmd):
        with open(self.log, "a") as f:
            f.write("$ " + " ".join(cmd) + "\n")
            f.flush()
            p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            f.write(p.stdout)
        self.last_line = next((x for x in reversed(p.stdout.splitlines()) if x.startswith("pilebed-")), "")
        return p.returncode

    def ckpt(self, folder, stage):
        """A base checkpoint: folder is a case or an installation folder (single_open, three, three_open, ...)."""
        if not self.base_dir:
            return f"{self.r}/{folder}/{stage}.h5"
        return f"{self.base_dir}/{stage}.h5" if folder == "single_open" else f"{self.base_dir}/{folder}/{stage}.h5"

    def base(self, cases):
        """The base case's checkpoints, made (or found) by workflows/pipeline.mk; with --base-variant, found."""
        a = self.a
        if self.base_dir:
            missing = [self.ckpt(c, "loaded") for c in cases if not os.path.exists(self.ckpt(c, "loaded"))]
            if missing:
                sys.exit(f"studies: --base-variant: the variant's base case is not complete: expected {', '.join(missing)}")
            if not os.path.exists(self.index):
                # sqlite's online backup: the copy includes what the write-ahead log still holds.
                pilebed.index.copy_index(f"{self.base_dir}/index.sqlite", self.index)
                # An index written by an older build is brought to this build's schema (the studies' tables).
                if self.sh([f"{a.build}/pilebed-merge", "--index", self.index]) != 0:
                    sys.exit(f"studies: --base-variant: {self.index} could not be opened for writing (see {self.log})")
            return
        targets = [self.ckpt(c, "loaded") for c in cases]
        cmd = commands.make(targets, scale=a.scale, build=a.build, runs=a.runs, threads=a.threads, seed=a.seed)
        if self.sh(cmd) != 0:
            sys.exit(f"studies: the base case failed (see {self.log}): {' '.join(cmd)}")

    def stage(self, name, inp, out, sets, case, tag):
        """One stage of one variant; True when its output exists (now or before)."""
        if os.path.exists(out):
            return True
        os.makedirs(os.path.dirname(out), exist_ok=True)
        a = self.a
        # The make rule's command (pilebed.commands), tagged as the variant.
        cmd = commands.stage(name, build=a.build, inp=inp, out=out, scene=self.scene, index=self.index, scale=a.scale,
                             threads=a.threads, case=case or None, seed=a.seed, sets=list(self.base_sets) + list(sets),
                             extra=["--study", tag["study"], "--variant", tag["variant"], "--study-value", repr(tag["value"])]
                             + (["--study-reference"] if tag["reference"] else []))
        if self.sh(cmd) == 0:
            self.stopped.pop(f"{tag['study']}/{tag['variant']}", None)
            return True
        # Refused before its run was recorded (a bad input leaves no trace in the index): kept here instead.
        self.stopped[f"{tag['study']}/{tag['variant']}"] = self.last_line
        return False


def metric(index, stage, case, name, build, required=True):
    """A metric of the base case's newest ok run of a stage (and case); None when not required and absent."""
    sql = ("SELECT m.value FROM runs r JOIN metrics m ON m.run_id = r.run_id LEFT JOIN cases c ON c.case_id = r.case_id"
           f" WHERE r.stage = '{stage}' AND r.status = 'ok' AND m.name = '{name}'"
           + (f" AND c.name = '{case}'" if case else "") +
           " AND r.run_id NOT IN (SELECT run_id FROM study_runs) ORDER BY r.run_id DESC LIMIT 1")
    rows = pilebed.open_index(index).rows(sql)
    if not rows:
        if not required:
            return None
        sys.exit(f"studies: {index}: no metric {name} of a base {stage} run (run the base case with this build)")
    return float(rows[0]["value"])


def base_scene(index, case, build):
    """The scene as the base case's load run read it (defaults filled in, from its parameters in the index):
    {"load": {"rate": 0.3, ...}, "skin": 0.01, ...}."""
    sql = ("SELECT p.name, p.value FROM parameters p WHERE p.run_id = (SELECT r.run_id FROM runs r"
           " JOIN cases c ON c.case_id = r.case_id WHERE r.stage = 'load' AND r.status = 'ok'"
           f" AND c.name = '{case}' AND r.run_id NOT IN (SELECT run_id FROM study_runs) ORDER BY r.run_id DESC LIMIT 1)")
    scene = {}
    for row in pilebed.open_index(index).rows(sql):
        sec, _, key = row["name"].partition(".")
        v = jsonread.loads(row["value"], index, f"parameter {row['name']}")
        if key:
            scene.setdefault(sec, {})[key] = v
        else:
            scene[sec] = v
    if "load" not in scene:
        sys.exit(f"studies: {index}: no base load run of {case} to read the scene from")
    return scene


def studies_of_base(R, case, build):
    """The study table for the base case this index holds: its scene and its stages' largest steps."""
    scene = base_scene(R.index, case, build)
    limits = {s: metric(R.index, s, case, "dt_limit", build, required=False) for s in ["install", "cure", "load"]}
    if any(v is None for v in limits.values()):
        # A base case made by a build that did not record its stages' largest step (a --base-variant's).
        print(f"studies: {R.index}: the base runs record no dt_limit, so the dt study is left out", flush=True)
        limits = None
    return study_table(scene, limits)


def run_studies(a):
    R = Runner(a)
    cases = a.cases
    R.base(cases)
    table = studies_of_base(R, cases[0], a.build)
    names = a.studies or list(table)
    for n in names:
        if n not in table:
            sys.exit(f"studies: --studies: expected some of {', '.join(table)}, not '{n}'")
    timing_path = f"{R.dir}/timing.json"
    timing = jsonread.load(timing_path) if os.path.exists(timing_path) else {}
    for n in names:
        first, variants, ref, _, _ = table[n]
        t0 = time.monotonic()
        for value, sets in variants:
            tag = {"study": n, "variant": f"v{fmt_value(value)}", "value": value, "reference": value == ref}
            d = f"{R.dir}/{n}/{tag['variant']}"
            bed = f"{R.r}/bed.h5"
            ok = True
            if first == "deposit":
                bed = f"{d}/bed.h5"
                ok = R.stage("deposit", f"{R.r}/shapes.h5", bed, sets, None, tag)
            for c in cases:
                layout, inst, cure_sets = CASES[c]
                case_sets = [f"pile.layout={layout}"] + sets
                installed = R.ckpt(inst, "installed")
                if ok and STAGES.index(first) <= STAGES.index("install"):
                    installed = f"{d}/{inst}/installed.h5"
                    ok = R.stage("install", bed, installed, case_sets, inst if inst in CASES else c, tag)
                cured = R.ckpt(c, "cured")
                if ok and STAGES.index(first) <= STAGES.index("cure"):
                    cured = f"{d}/{c}/cured.h5"
                    ok = R.stage("cure", installed, cured, case_sets + cure_sets, c, tag)
                if ok:
                    ok = R.stage("load", cured, f"{d}/{c}/loaded.h5", case_sets, c, tag)
                if not ok:
                    print(f"studies: {n} {tag['variant']} {c}: stopped (its row says why; {R.log})", flush=True)
                    break
            if ok:
                print(f"studies: {n} {tag['variant']}: done", flush=True)
            # After every variant, so that a study stopped and resumed across sessions keeps the time of
            # every pass (a variant found done costs nothing and adds almost nothing).
            t1 = time.monotonic()
            timing[n] = timing.get(n, 0.0) + (t1 - t0)
            t0 = t1
            atomic.write_json(timing_path, timing)
        atomic.write_json(f"{R.dir}/stopped.json", R.stopped)
    return R, table, timing


def query(build, index, *args):
    """Rows of `pilebed-query … --format csv ARGS` as text, as the report formats them."""
    return pilebed.open_index(index, query=f"{build}/pilebed-query").query_text(*args)


def num(x):
    return None if x in (None, "") else float(x)


def cell(x, f="{:.4g}"):
    return "–" if x is None else f.format(x)


def converged(r, rows, ok):
    """r meets `ok`, and so does every other setting between it and the reference (values in between, both
    ends included): a knob converges towards its most accurate setting, so a setting that passes while a more
    accurate one fails passes by chance (on the study scale the curing study's 0.1 s lands within 2% of 3 s
    while 0.5 s and 1 s miss by 13% and 11%), and is no recommendation."""
    if not ok(r):
        return False
    ref = next((x for x in rows if x["reference"] == "1"), None)
    v, vr = num(r["value"]), num(ref["value"]) if ref else None
    if v is None or vr is None:
        return True
    lo, hi = min(v, vr), max(v, vr)
    return all(ok(x) for x in rows if x is not ref and num(x["value"]) is not None and lo <= num(x["value"]) <= hi)


def work(r):
    """A variant's cost in element-steps (its runs' steps times the elements they stepped): unlike its wall
    time, the same on any machine, under any load and for any build, so variants run at different times
    compare (the wall times of one study may span builds and sessions)."""
    rate, wall = num(r.get("element_steps_per_s")), num(r.get("wall_time_s"))
    return rate * wall if rate is not None and wall is not None else None


def recommend(rows, speed_only):
    """The cheapest variant that meets the criteria, with every setting between it and the reference
    (speed-only knobs: that changes R_t by round-off at most)."""
    def ok(r):
        if r["failed_runs"] not in ("0", "") or num(r["R_t"]) is None:
            return False
        if speed_only:
            d = num(r["dR_t_vs_reference"])
            return d is not None and abs(d) <= 1e-9
        return r["quasi_static"] == "1"
    good = [r for r in rows if converged(r, rows, ok) and work(r) is not None]
    return min(good, key=work) if good else None


def report(a, R, table, timing):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = query(a.build, R.index, "studies")
    figs = f"{R.dir}/figures"
    os.makedirs(figs, exist_ok=True)
    def write_rows(f):
        if rows:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    atomic.write_with(f"{R.dir}/studies.csv", write_rows)
    out = [f"# Speed against accuracy — scale `{a.scale}`" + (f", bed seed {a.seed}" if a.seed else ""), "",
           f"Index `{R.index}`; every number is `pilebed-query --index {R.index} studies` (also `studies.csv`). Cost: "
           "wall time and steps of the stages the variant ran itself (it branches from the deepest checkpoint it "
           "shares with the base case), on " + f"{a.threads} thread(s); the recommendations compare element-steps "
           "(steps times elements stepped), which do not depend on the machine, its load or the build. R_t = R_p + R_s of the reported pile at 0.1 D "
           f"(Table 2's sum), kN/m. ΔR_t: against the study's reference (its most accurate setting), and the "
           f"largest against the variants at half and at double the value. Quasi-static: both within {QS_TOL:.0%}, "
           f"energy error within {ENERGY_TOL:.0%}, nothing stopped.", ""]
    stopped = {}
    sp = f"{R.dir}/stopped.json"
    if os.path.exists(sp):
        stopped = jsonread.load(sp)
    reps = [abs(num(r["dR_t_vs_reference"])) for r in rows
            if r["study"] == "replicate" and num(r["dR_t_vs_reference"]) is not None]
    floor_rt = max(reps) if len(reps) > 1 else None
    if floor_rt is not None:
        out += ["## The resolution of one bed", "",
                f"The `replicate` study runs the base case again with every step changed by 1 to 3 parts per "
                f"million: nothing a user could mean, but the grains take another path. R_t moved by up to "
                f"**{floor_rt:.1%}** between these replicates. A change of a knob on this bed smaller than that is "
                "not the knob's: where the floor is above the 3% criterion, one bed cannot decide the criterion "
                "and the recommendation below is only as good as the floor (run more beds, `--seed`).", ""]
    rec = []
    for n, (first, variants, ref, what, speed_only) in table.items():
        rs = [r for r in rows if r["study"] == n]
        gone = [(f"v{fmt_value(v)}", stopped[f"{n}/v{fmt_value(v)}"]) for v, _ in variants
                if f"{n}/v{fmt_value(v)}" in stopped and not any(r["variant"] == f"v{fmt_value(v)}" for r in rs)]
        if not rs and not gone:
            continue
        out += [f"## {n}", "", f"Branches from the {'shapes' if first == 'deposit' else 'bed' if first == 'install' else 'installed piles' if first == 'cure' else 'cured piles'}; "
                f"reference: {what} ({fmt_value(ref)}). The study took {timing.get(n, 0):.0f} s of wall time.", "",
                "| variant | wall s | steps | element-steps/s | R_t | R_p/R_t | open ratio | closed ratio | energy err | ΔR_t vs ref | ΔR_t ½×/2× | quasi-static | stopped |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rs:
            rt = num(r["R_t"])
            out.append("| " + " | ".join([
                r["variant"] + (" (ref)" if r["reference"] == "1" else ""), cell(num(r["wall_time_s"]), "{:.1f}"),
                r["steps"] or "–", cell(num(r["element_steps_per_s"]), "{:.3g}"),
                cell(None if rt is None else rt / 1e3, "{:,.0f}"), cell(num(r["R_p_over_R_t"]), "{:.3f}"),
                cell(num(r["three_open_ratio"]), "{:.3f}"), cell(num(r["three_closed_ratio"]), "{:.3f}"),
                cell(num(r["energy_err_rel"]), "{:.2e}"), cell(num(r["dR_t_vs_reference"]), "{:+.2e}"),
                cell(num(r["dR_t_half_double"]), "{:.2e}"),
                {"1": "yes", "0": "no"}.get(r["quasi_static"], "–"),
                (r["failure"] or "").replace("|", "/")[:160] or "–"]) + " |")
        for v, why in gone:
            out.append(f"| {v} | – | – | – | – | – | – | – | – | – | – | – | refused before its run was recorded: "
                       f"{why.replace('|', '/')[:200]} |")
        best = recommend(rs, speed_only)
        if best:
            line = (f"Cheapest setting (fewest element-steps) that meets the criteria, with every setting between "
                    f"it and the reference: **{best['variant']}** ({work(best):.3g} element-steps, "
                    f"{num(best['wall_time_s']):.1f} s, ΔR_t {num(best['dR_t_vs_reference']):+.2%} against the "
                    "reference).")
            if best["reference"] == "1":
                line = (f"Only the reference (**{best['variant']}**, {work(best):.3g} element-steps, "
                        f"{num(best['wall_time_s']):.1f} s) meets the criteria on this bed.")
            elif (floor_rt is not None and not speed_only and first in ("deposit", "install")
                  and abs(num(best["dR_t_vs_reference"])) < floor_rt):
                # The replicates differ from the installation on: a knob that acts there or earlier is read
                # against their spread. One that acts later (curing, loading) branches every variant from the
                # same installed state, where that path's chaos is shared, not a difference.
                line += f" Its change is within this bed's replicate spread ({floor_rt:.1%})."
        else:
            line = "No setting meets the criteria on this bed: the reference is the only safe choice measured."
        if n == "replicate":
            line = f"The resolution of this bed: R_t within {floor_rt:.1%} between replicates." if floor_rt is not None else "–"
        out += ["", line, ""]
        rec.append((n, best, line))
        # The trade at a glance: |ΔR_t| against wall time, log axes; the reference as a vertical line.
        fig, ax = plt.subplots(figsize=(5, 3.6))
        floor = 1e-16
        for r in rs:
            wt, d = num(r["wall_time_s"]), num(r["dR_t_vs_reference"])
            if wt is None or wt <= 0:
                continue
            if r["reference"] == "1":
                ax.axvline(wt, color="0.6", ls="--", lw=1)
                ax.annotate(f"{r['variant']} (ref)", (wt, floor * 10), fontsize=7, rotation=90, va="bottom", ha="right")
                continue
            if d is None:
                ax.plot(wt, 1.0, "x", color="tab:red")
                ax.annotate(f"{r['variant']} stopped", (wt, 1.0), fontsize=7, xytext=(3, -8), textcoords="offset points")
                continue
            y = max(abs(d), floor)
            ax.plot(wt, y, "o", color="tab:blue" if r["quasi_static"] == "1" else "tab:orange")
            ax.annotate(r["variant"], (wt, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.axhline(QS_TOL, color="tab:green", lw=1, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(floor / 2, 2)
        ax.set_xlabel("wall time of the variant's own stages (s)")
        ax.set_ylabel("|R_t − R_t(reference)| / R_t(reference)")
        ax.set_title(f"{n} ({a.scale}): error against cost", fontsize=9)
        fig.tight_layout()
        fig.savefig(f"{figs}/study_{n}.png", dpi=120)
        plt.close(fig)
        out += [f"![{n}](figures/study_{n}.png)", ""]
    out += ["## Recommended settings", "", "| knob | cheapest setting that meets the criteria |", "|---|---|"]
    out += [f"| {n} | {line} |" for n, _, line in rec]
    out.append("")
    write_replace(f"{R.dir}/studies.md", "\n".join(out))
    print(f"studies: report {R.dir}/studies.md, figures in {figs}/")


write_replace = atomic.write_text
t975 = stats.t975


def pool_rows(per_seed):
    """Rows of `pilebed-query studies` from several beds -> {(study, variant): pooled numbers}. The change of
    R_t against the reference is paired within each bed (each bed has its own reference), then its mean and
    95% interval are taken over the beds."""
    groups = {}
    for seed, rows in per_seed.items():
        for r in rows:
            groups.setdefault((r["study"], r["variant"]), []).append((seed, r))
    out = {}
    for key, items in groups.items():
        def col(name):
            return [x for x in (num(r[name]) for _, r in items) if x is not None]

        d, rt, wt, err = col("dR_t_vs_reference"), col("R_t"), col("wall_time_s"), col("energy_err_rel")
        n = len(d)
        mean = statistics.mean(d) if n else None
        sd = statistics.stdev(d) if n > 1 else None
        half = t975(n - 1) * sd / n ** 0.5 if n > 1 else None
        first = items[0][1]
        out[key] = {
            "study": key[0], "variant": key[1], "value": first["value"], "reference": first["reference"],
            "beds": len(items), "beds_with_R_t": len(rt), "seeds": " ".join(str(seed) for seed, _ in items),
            "stopped_beds": sum(1 for _, r in items if r["failed_runs"] not in ("0", "") or num(r["R_t"]) is None),
            "quasi_static_beds": sum(1 for _, r in items if r["quasi_static"] == "1"),
            "R_t_mean": statistics.mean(rt) if rt else None,
            "R_t_sd": statistics.stdev(rt) if len(rt) > 1 else None,
            "dR_t_mean": mean, "dR_t_sd": sd, "dR_t_ci_lo": None if half is None else mean - half,
            "dR_t_ci_hi": None if half is None else mean + half,
            "wall_time_s_mean": statistics.mean(wt) if wt else None,
            "work_mean": statistics.mean(wk) if (wk := [x for x in (work(r) for _, r in items) if x is not None]) else None,
            "energy_err_max": max(err) if err else None,
        }
    return out


def pooled_recommend(rows, n_beds):
    """The cheapest variant run on every bed, stopped on none, whose 95% interval of the change against the
    reference lies within the quasi-static criterion and whose energy error stays within its bound, with
    every setting between it and the reference (converged)."""
    def ok(r):
        return (r["beds"] == n_beds and r["stopped_beds"] == 0 and r["dR_t_ci_lo"] is not None and
                -QS_TOL <= r["dR_t_ci_lo"] and r["dR_t_ci_hi"] <= QS_TOL and
                r["energy_err_max"] is not None and r["energy_err_max"] <= ENERGY_TOL)
    good = [r for r in rows if r["reference"] != "1" and converged(r, rows, ok) and r["work_mean"] is not None]
    return min(good, key=lambda r: r["work_mean"]) if good else None


def pooled_report(a, seeds, table):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    per_seed = {}
    for k in seeds:
        index = study_index(a, k)
        per_seed[k] = query(a.build, index, "studies") if os.path.exists(index) else []
    pooled = pool_rows(per_seed)
    d = f"{a.runs}/{a.scale}/studies_pooled" + (f"_{a.base_variant[0]}" if a.base_variant else "")
    figs = f"{d}/figures"
    os.makedirs(figs, exist_ok=True)
    cols = ["study", "variant", "value", "reference", "beds", "seeds", "beds_with_R_t", "stopped_beds",
            "quasi_static_beds", "R_t_mean", "R_t_sd", "dR_t_mean", "dR_t_sd", "dR_t_ci_lo", "dR_t_ci_hi",
            "wall_time_s_mean", "energy_err_max"]
    order = list(table)
    rows = sorted(pooled.values(), key=lambda r: (order.index(r["study"]) if r["study"] in order else len(order),
                                                  float(r["value"])))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\r\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: ("" if r[c] is None else r[c]) for c in cols})
    write_replace(f"{d}/studies.csv", buf.getvalue())
    n = len(seeds)
    out = [f"# Speed against accuracy over {n} beds — scale `{a.scale}`, seeds {' '.join(map(str, seeds))}", "",
           "Each bed runs the same studies (its own report: `" + os.path.dirname(study_index(a, "<k>")) + "/studies.md`). "
           "Here, per variant: R_t = R_p + R_s of the reported pile (kN/m, mean ± sample standard deviation over "
           "the beds); ΔR_t, the change against the reference taken on each bed against its own reference, then "
           "its mean and 95% Student interval over the beds; the mean wall time of the variant's own stages; the "
           "largest energy error. A setting is recommended when it ran on every bed, stopped on none, its whole "
           f"interval lies within ±{QS_TOL:.0%} and its energy error within {ENERGY_TOL:.0%}: the pooled form of "
           "the quasi-static criterion (one bed's criterion cannot be read where its replicate spread is wider).", ""]
    rec = []
    for name in order:
        rs = [r for r in rows if r["study"] == name]
        if not rs:
            continue
        first, _, ref, what, speed_only = table[name]
        out += [f"## {name}", "", f"Reference: {what} ({fmt_value(ref)}).", "",
                "| variant | beds | stopped | quasi-static (beds) | R_t | ΔR_t mean | 95% interval | wall s | energy err (max) |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in rs:
            rt = "–" if r["R_t_mean"] is None else f"{r['R_t_mean'] / 1e3:,.0f}" + (
                "" if r["R_t_sd"] is None else f" ± {r['R_t_sd'] / 1e3:,.0f}")
            ci = "–" if r["dR_t_ci_lo"] is None else f"[{r['dR_t_ci_lo']:+.1%}, {r['dR_t_ci_hi']:+.1%}]"
            out.append("| " + " | ".join([
                r["variant"] + (" (ref)" if r["reference"] == "1" else ""), str(r["beds"]), str(r["stopped_beds"]),
                str(r["quasi_static_beds"]), rt, cell(r["dR_t_mean"], "{:+.1%}"), ci,
                cell(r["wall_time_s_mean"], "{:.1f}"), cell(r["energy_err_max"], "{:.1e}")]) + " |")
        best = pooled_recommend(rs, n)
        if name == "replicate":
            sds = [r["dR_t_mean"] for r in rs if r["reference"] != "1" and r["dR_t_mean"] is not None]
            line = ("The resolution of one bed, over the beds: the replicates' mean changes of R_t, " +
                    ", ".join(f"{x:+.1%}" for x in sds) + "." if sds else "–")
        elif best:
            line = (f"Cheapest setting (fewest element-steps) whose interval lies within ±{QS_TOL:.0%}: "
                    f"**{best['variant']}** "
                    f"({best['wall_time_s_mean']:.1f} s, ΔR_t {best['dR_t_mean']:+.1%} "
                    f"[{best['dR_t_ci_lo']:+.1%}, {best['dR_t_ci_hi']:+.1%}]).")
        else:
            line = f"No setting other than the reference has its interval within ±{QS_TOL:.0%} over these beds."
        out += ["", line, ""]
        rec.append((name, line))
        fig, ax = plt.subplots(figsize=(5, 3.6))
        for r in rs:
            if r["reference"] == "1" or r["dR_t_mean"] is None or not r["wall_time_s_mean"]:
                continue
            lo = r["dR_t_mean"] - (r["dR_t_ci_lo"] if r["dR_t_ci_lo"] is not None else r["dR_t_mean"])
            hi = (r["dR_t_ci_hi"] if r["dR_t_ci_hi"] is not None else r["dR_t_mean"]) - r["dR_t_mean"]
            ax.errorbar(r["wall_time_s_mean"], r["dR_t_mean"], yerr=[[lo], [hi]], fmt="o", capsize=3)
            ax.annotate(r["variant"], (r["wall_time_s_mean"], r["dR_t_mean"]), fontsize=7, xytext=(4, 4),
                        textcoords="offset points")
        for y in (-QS_TOL, QS_TOL):
            ax.axhline(y, color="tab:green", lw=1, ls=":")
        ax.axhline(0, color="0.6", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("mean wall time of the variant's own stages (s)")
        ax.set_ylabel("ΔR_t against the reference (mean, 95% interval)")
        ax.set_title(f"{name} ({a.scale}, {n} beds)", fontsize=9)
        fig.tight_layout()
        fig.savefig(f"{figs}/study_{name}.png", dpi=120)
        plt.close(fig)
        out += [f"![{name}](figures/study_{name}.png)", ""]
    out += ["## Recommended settings", "", "| knob | over the beds |", "|---|---|"]
    out += [f"| {n_} | {line} |" for n_, line in rec]
    out.append("")
    write_replace(f"{d}/studies.md", "\n".join(out))
    print(f"studies: pooled report {d}/studies.md over {n} beds")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", default="demo")
    ap.add_argument("--seed", type=int, default=None, help="bed seed (default: the scale's bed, runs/<scale>/)")
    ap.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="several beds: the studies on each (runs/<scale>/seed<k>/), then the pooled report")
    ap.add_argument("--build", default="build")
    ap.add_argument("--runs", default="runs")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--studies", nargs="*", default=None, help="the studies to run (default: every one)")
    ap.add_argument("--cases", nargs="+", default=["single_open"], choices=list(CASES),
                    help="cases of each variant (default: the single open pile; the row's cases add group ratios)")
    ap.add_argument("--base-variant", nargs=2, default=None, metavar=("NAME", "SETS"),
                    help="the base case is the one workflows/sensitivity.py ran on the bed as variant NAME with "
                         "overrides SETS ('k=v;k=v'), used as it is (the overrides go to every study stage)")
    ap.add_argument("--report-only", action="store_true", help="rewrite the report from the index, run nothing")
    a = ap.parse_args()
    if a.cases[0] != "single_open":
        ap.error("--cases: single_open first (the ratios' denominator)")
    if a.seeds and a.seed is not None:
        ap.error("--seed and --seeds: one or the other")
    if a.seeds and len(set(a.seeds)) != len(a.seeds):
        ap.error("--seeds: each bed once")
    table = None
    for seed in (a.seeds or [a.seed]):
        a.seed = seed
        if a.report_only:
            R = Runner(a)
            table = studies_of_base(R, a.cases[0], a.build)
            tp = f"{R.dir}/timing.json"
            timing = jsonread.load(tp) if os.path.exists(tp) else {}
        else:
            R, table, timing = run_studies(a)
        report(a, R, table, timing)
    if a.seeds:
        pooled_report(a, a.seeds, table)


if __name__ == "__main__":
    run_main("studies.py", main)
