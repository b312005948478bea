#!/usr/bin/env python3
"""The run report: the study's Table 2 beside this run's, ratios, energy errors, wall times, figures.

Every number comes from the SQLite index (the capacities, ledgers and timings the stages recorded);
the figures come from the checkpoints; both read through the pilebed package (python/). Written next to the
figures as report.md. The columns are the cases of the case table (--cases, workflows/cases.tsv by default);
the study's numbers stand beside the cases the study has.

usage: report.py --runs RUNS/SCALE --index INDEX --out report.md [--cases CASES.tsv] [--query pilebed-query]
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "figures"))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "python", "src"))
import figures  # noqa: E402
import pilebed  # noqa: E402
from pilebed import atomic, reference  # noqa: E402
from pilebed import cases as case_table  # noqa: E402
from pilebed.scripts import fail, run_main  # noqa: E402
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bearing  # noqa: E402
import verdict  # noqa: E402

# The study's Table 2 (kN per metre), for comparison only: different particles and bed.
STUDY = reference.TABLE2
Q_T = reference.Q_T_KN_M2  # kN/m², the load-test average the study quotes
CASES = list(case_table.read_cases())


def fmt(v, digits=0):
    if v is None:
        return "–"
    return f"{v:,.{digits}f}"


def soil(w, ix):
    """The soil measured: the bed's biaxial tests and their Mohr–Coulomb envelopes (`pilebed-query soil`)."""
    def table(*args):
        try:
            return ix.query_text("soil", *args)
        except pilebed.Error as e:
            w(f"(`pilebed-query soil {' '.join(args)}` failed: {e.got})\n")
            return None
    tests = table()
    if not tests:
        return
    num = lambda r, k: float(r[k]) if r.get(k) not in (None, "") else None  # noqa: E731
    w("## The soil measured: virtual biaxial tests of the bed's layers\n")
    w("A sample of each layer cut where the piles meet it, consolidated to σ3 and compressed at a constant strain rate "
      "between servo-controlled walls (`pilebed-biaxial`, results_schema/biaxial.md). The study's bearing layer: "
      "N = 50, φ = 30° (its Section 2).\n")
    w("| run | layer | σ3 (kPa) | clumps | porosity | φ_peak | φ_cv | ψ_max | E50 (MPa) | I max | servo err max | "
      "walls − contacts | quasi-static |")
    w("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in tests:
        ok = (num(r, "inertial_number_max") or 0) <= 1e-3 and (num(r, "servo_err_max") or 0) <= 0.02 and \
            (num(r, "stress_diff_max") or 0) <= 0.02
        w(f"| {r['run_id']} | {r['layer']} | {fmt(num(r, 'sigma3_kPa'))} | {fmt(num(r, 'grains'))} | "
          f"{fmt(num(r, 'porosity'), 3)} | {fmt(num(r, 'phi_peak_deg'), 1)}° | {fmt(num(r, 'phi_cv_deg'), 1)}° | "
          f"{fmt(num(r, 'psi_max_deg'), 1)}° | {fmt(num(r, 'E50_MPa'), 1)} | {num(r, 'inertial_number_max'):.2g} | "
          f"{100 * num(r, 'servo_err_max'):.1f}% | {100 * num(r, 'stress_diff_max'):.1f}% | {'yes' if ok else '**no**'} |")
    fits = table("--fit") or []
    if fits:
        w("\nMohr–Coulomb envelopes through each layer's tests (t = s sin φ + c cos φ, least squares):\n")
        w("| layer | tests | φ (peak) | c (peak, kPa) | r² | φ (critical state) | c (critical state, kPa) |")
        w("|---|---|---|---|---|---|---|")
        for r in fits:
            w(f"| {r['layer']} | {fmt(num(r, 'tests'))} | {fmt(num(r, 'phi_peak_fit_deg'), 1)}° | "
              f"{fmt(num(r, 'c_peak_kPa'), 1)} | {fmt(num(r, 'r2_peak'), 3)} | {fmt(num(r, 'phi_cv_fit_deg'), 1)}° | "
              f"{fmt(num(r, 'c_cv_kPa'), 1)} |")
    w(f"\nThe study's bearing layer: N = 50, φ = 30° (its Section 2). The N-value formulas of the Road Bridge "
      f"Specifications, as commonly quoted, give for N = 50 φ = {bearing.phi_jra_2012(50, 375):.1f}° (2012: 4.8 ln N1 + 21, "
      f"N1 = 170 N / (σ'v + 70) at the tips' σ'v ≈ 375 kPa) or {bearing.phi_jra_1996(50):.1f}° (1996: 15 + √(15 N)); for "
      f"the surface layer's N = 10, {bearing.phi_jra_2012(10, 170):.1f}° (at σ'v ≈ 170 kPa) or {bearing.phi_jra_1996(10):.1f}°. "
      "These are the field soil's angles; the bed's own are measured above.\n")
    w("\nA test is quasi-static here when its inertial number stayed at most 1e-3, the side walls' stress within 2% "
      "of σ3 and the walls' stress within 2% of the contacts' (interval means); a sample of a few dozen clumps "
      "(the tiny scale) is a smoke test, not an element test.\n")


def capacity(w, ix, runs, t2):
    """The single open pile's R_p + R_s against the strip's bearing capacity at the bearing layer's measured angles
    (workflows/bearing.py), at this bed's overburden."""
    if "single_open" not in t2:
        return
    try:
        fits = {r["layer"]: r for r in ix.query_text("soil", "--fit")}
    except pilebed.Error:
        return
    fb = fits.get("bearing")
    path = os.path.join(runs, "single_open", "cured.h5")
    if not fb or not os.path.exists(path):
        return
    ck = pilebed.open_checkpoint(path)
    lm = pilebed.open_checkpoint(os.path.join(runs, "single_open", "loaded.h5")).meta
    tip_y = lm["load"]["tip_y_start"]
    ch = lm["piles"]["chamber"]
    b = ck.bodies
    q0 = float(((b["kind"] == 0) & (b["y"] > tip_y)).astype(float) @ b["mass"]) * 9.81 / (ch["right"] - ch["left"])
    depth = float(ix.parameters(t2["single_open"]["load_run_id"]).get("pile.install_depth", 7.0))
    D = float(lm["piles"]["diameter"])
    num = lambda k: float(fb[k])  # noqa: E731
    rows = [(f"φ_peak = {num('phi_peak_fit_deg'):.1f}° (bearing layer, fit)", num("phi_peak_fit_deg")),
            (f"φ_cv = {num('phi_cv_fit_deg'):.1f}° (fit)", num("phi_cv_fit_deg")), ("the study's φ = 30°", 30.0)]
    w("## The tip's capacity against the bed's own strength\n")
    w(f"The plane-strain bearing capacity of a strip B = D = {D:g} m wide at the tip depth D_f = {depth:g} m "
      "(`workflows/bearing.py`: q_u = q0 N_q d_q + ½ γ B N_γ, Prandtl–Reissner N_q, Vesić's N_γ, Brinch Hansen's "
      f"depth factor, shape factors 1), at this bed's overburden q0 = {q0 / 1e3:,.0f} kPa and γ = q0 / D_f:\n")
    w("| angle | N_q | d_q | strip capacity (kN/m) |")
    w("|---|---|---|---|")
    for label, phi in rows:
        c = bearing.strip_capacity(phi, q0, q0 / depth, D, depth)
        w(f"| {label} | {c['N_q']:.1f} | {c['d_q']:.2f} | {fmt(c['Q'] / 1e3)} |")
    rps = t2["single_open"]["R_p"] + t2["single_open"]["R_s"]
    w(f"\nThe single open pile here: R_p + R_s = {fmt(rps / 1e3)} kN/m at 0.1 D, what the strip carries at "
      f"φ = {bearing.phi_for(rps, q0, q0 / depth, D, depth):.1f}°; the study's {reference.TABLE2['single_open']['R_t']:,} "
      f"kN/m needs φ = {bearing.phi_for(1e3 * reference.TABLE2['single_open']['R_t'], q0, q0 / depth, D, depth):.1f}°.\n")


def costs(w, ix):
    """Where the time went, from `pilebed-query costs` (the metrics each stage records of its steps)."""
    try:
        rows = ix.query_text("costs")
    except pilebed.Error as e:
        w(f"(`pilebed-query costs` failed: {e.got})\n")
        return
    num = lambda r, k: float(r[k]) if r.get(k) not in (None, "") else None  # noqa: E731
    pct = lambda r, k: "–" if num(r, k) is None else f"{100 * num(r, k):.0f}%"  # noqa: E731

    def threads(r):  # a stage that shared the cores reports its mean thread count
        t = num(r, "threads")
        return "–" if t is None else f"{t:.0f}" if t == round(t) else f"{t:.2f}"

    w("## Where the time went\n")
    w("| run | case | stage | threads | steps | wall (s) | ms a step | element-steps/s | forces | integrate | "
      "neighbour list | the rest | peak memory (MiB) |")
    w("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    total = None
    for r in rows:
        if r["stage"] == "(all)":
            total = r
            continue
        rest = [num(r, k) for k in ("guards", "measure", "ledger", "checkpoints", "other")]
        rest = "–" if None in rest else f"{100 * sum(rest):.0f}%"
        w(f"| {r['run_id']} | {r['case_name']} | {r['stage']} | {threads(r)} | {fmt(num(r, 'steps'))} | "
          f"{fmt(num(r, 'wall_time_s'), 1)} | {fmt(num(r, 'ms_per_step'), 2)} | {fmt(num(r, 'element_steps_per_s'))} | "
          f"{pct(r, 'forces')} | {pct(r, 'integrate')} | {pct(r, 'neighbour')} | {rest} | {fmt(num(r, 'peak_rss_mib'))} |")
    if total:
        span = num(total, "span_s")
        w(f"\nAll runs of this index: {fmt(num(total, 'wall_time_s'), 0)} s of stage wall time summed, "
          f"{fmt(span, 0)} s ({fmt(span / 60 if span is not None else None, 1)} min) from the first start to the "
          f"last end (less than the sum where branches ran side by side), peak memory "
          f"{fmt(num(total, 'peak_rss_mib'))} MiB. Phases are shares of each stage's stepping loop (the rest: "
          "guards, measurements, ledger rows, checkpoints); element-steps/s counts every thread of the run; a stage that "
          "shared the cores gives its mean thread count.\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", required=True)
    ap.add_argument("--index", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--cases", default=None, help="the case table (default workflows/cases.tsv)")
    ap.add_argument("--query", default=None, help="pilebed-query binary (its table2 output is embedded verbatim)")
    a = ap.parse_args()

    global CASES
    if a.cases:
        CASES = list(case_table.read_cases(a.cases))
        figures.set_cases(a.cases)
    ix = pilebed.open_index(a.index, query=a.query if a.query and os.path.exists(a.query) else None)

    t2 = {r["case_name"]: r for r in ix.rows("SELECT * FROM table2 ORDER BY bed_run_id DESC")}
    caps = {r["case_name"]: r for r in ix.rows("SELECT * FROM case_capacities ORDER BY bed_run_id DESC")}
    missing = [c for c in CASES if c not in t2]
    if missing:
        fail("report.py", f"{a.index}: table2: expected the cases {', '.join(CASES)}; missing {', '.join(missing)}")
    gr = ix.rows("SELECT * FROM group_ratios ORDER BY bed_run_id DESC LIMIT 1")
    gr = gr[0] if gr else {}
    scale = t2[CASES[0]]["scale"]
    D = figures.pile_diameter(a.runs)

    figdir = os.path.join(os.path.dirname(os.path.abspath(a.out)), "figures")
    os.makedirs(figdir, exist_ok=True)
    made = figures.make_all(a.runs, a.index, figdir)

    out = []
    w = out.append
    w(f"# pilebed report — scale `{scale}`\n")
    w(f"Index: `{os.path.relpath(a.index, os.path.dirname(os.path.abspath(a.out)))}`; every number below is a query on it.\n")
    w("## Table 2: tip resistance at settlement 0.1 D (kN per metre of thickness)\n")
    w("| | " + " | ".join(c.replace("_", ", ") for c in CASES) + " |")
    w("|---|" + "---|" * len(CASES))
    for key, label in (("R_t", "R_t = R_p + R_s"), ("R_p", "R_p"), ("R_s", "R_s")):
        ratio_key = key + "_ratio"
        cells = []
        for c in CASES:
            r = t2[c]
            cells.append(f"{fmt(r[key] / 1e3)} ({fmt(r[ratio_key], 2)})")
        w(f"| {label}, this run | " + " | ".join(cells) + " |")
        base = STUDY["single_open"][key]
        w(f"| {label}, study | " + " | ".join(f"{fmt(STUDY[c][key])} ({STUDY[c][key] / base:.2f})" if c in STUDY else "–"
                                            for c in CASES) + " |")
    w("\nRatios in brackets are to the single open pile on the same bed.\n")

    w("## Decomposition and design values (reported pile: single or centre)\n")
    w("| case | R_p | R_fi | W | R_s = R_fi + W | R_s direct | R_fe | R_t = R_p + R_s + R_fe | R_p/R_t | q_u (kN/m²) | q_u / q_t |")
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    for c in CASES:
        r = caps[c]
        rt = r["R_t"]
        qu = rt / D / 1e3
        w(f"| {c} | {fmt(r['R_p'] / 1e3)} | {fmt(r['R_fi'] / 1e3)} | {fmt(r['W'] / 1e3)} | {fmt(r['R_s'] / 1e3)} | "
          f"{fmt(r['R_s_direct'] / 1e3)} | {fmt(r['R_fe'] / 1e3)} | {fmt(rt / 1e3)} | {r['R_p'] / rt:.2f} | {fmt(qu)} | {qu / Q_T:.2f} |")
    w(f"\nkN per metre; q_u = R_t / (D · 1 m) with D = {D} m; q_t = {Q_T:,.0f} kN/m² is the load-test average the study quotes. "
      "The study reports R_p/R_t between 0.85 and 0.90 for the single open pile. R_s direct is the force carried across "
      "the tip plane inside the pipe; its difference from R_fi + W measures how far the plug is from static equilibrium.\n")

    w("## The pile tip, the plug and the load beneath the tip\n")
    w("| case | wall model | R_p/R_t | R_p_cap/R_t | ring share beneath the tip | D/d50 | plug length at depth (m) | PLR | IFR, last D of driving | driven |")
    w("|---|---|---|---|---|---|---|---|---|---|")

    for c in CASES:
        lid = t2[c]["load_run_id"]
        lm = ix.metrics_of(lid)
        im = ix.metrics_of(ix.parent(ix.parent(lid)))
        model = ix.parameters(lid).get("pile.wall_model", "–")
        mode = {1.0: "plugged", 0.5: "partially plugged", 0.0: "coring"}.get(im.get("plugged"), "–")
        w(f"| {c} | {model} | {fmt(lm.get('R_p_over_R_t'), 2)} | {fmt(lm.get('R_p_cap_over_R_t'), 2)} | "
          f"{fmt(lm.get('ring_share'), 2)} | {fmt(lm.get('D_over_d50'), 1)} | {fmt(im.get('plug_length'), 2)} | "
          f"{fmt(im.get('plr'), 2)} | {fmt(im.get('ifr_last_D'), 2)} | {mode} |")
    w("\nR_p counts every contact on the tip elements (the study's tip); R_p_cap only those below the lowest element's "
      "centre (for a capsule wall the two are the same). The ring share is measured on soil–soil contacts in a window "
      "below the tip, independently of how the wall is drawn: the part of the load carried beneath the wall (ring) "
      "against beneath the soil inside (core). IFR = Δ plug length / Δ penetration: ≤ 0.2 plugged, ≥ 0.8 coring. "
      "The frozen-plug case shares the open row's installation.\n")

    w("## Group-pile reduction ratios (centre pile of the row ÷ single pile, same bed)\n")
    w("| | R_t = R_p + R_s + R_fe | R_p + R_s | study (R_p + R_s) |")
    w("|---|---|---|---|")
    w(f"| three-pile, open | {fmt(gr.get('three_open_R_t_ratio'), 2)} | {fmt(gr.get('three_open_R_p_plus_R_s_ratio'), 2)} | "
      f"{reference.GROUP_RATIO['three_open']:.2f} |")
    w(f"| three-pile, closed | {fmt(gr.get('three_closed_R_t_ratio'), 2)} | {fmt(gr.get('three_closed_R_p_plus_R_s_ratio'), 2)} | "
      f"{reference.GROUP_RATIO['three_closed']:.2f} |")
    w("")

    if all(c in t2 for c in ("single_open", "three_open", "three_closed")):
        bed = {c: {"R_p": t2[c]["R_p"], "R_s": t2[c]["R_s"], "ratio": t2[c]["R_t_ratio"]} for c in t2}
        w("## The study's trends on this bed\n")
        w("One bed gives each trend one value and no interval: by the rule of `workflows/verdict.py` every verdict "
          "needs two beds at least (`make ensemble`, `workflows/band.py`).\n")
        w("| trend | study | this bed | verdict |")
        w("|---|---|---|---|")
        for t in verdict.trends([bed]):
            w(f"| {t['what']} | {t['study']} | {t['cell']} | {t['verdict']} |")
        w("")
    capacity(w, ix, a.runs, t2)

    w("## Every stage: energy balance and wall time\n")
    w("| run | case | stage | steps | wall time (s) | W_boundary (J) | D_visc (J) | D_fric (J) | err (J) | err / turnover |")
    w("|---|---|---|---|---|---|---|---|---|---|")
    for r in ix.rows("""SELECT r.run_id, COALESCE(c.name, '(shared)') AS case_name, r.stage, r.steps, r.wall_time_s,
                                l.W_boundary AS w_boundary, l.D_visc AS d_visc, l.D_fric AS d_fric, l.err_abs, l.err_rel
                         FROM runs r LEFT JOIN cases c ON c.case_id = r.case_id
                         LEFT JOIN ledger l ON l.run_id = r.run_id
                         WHERE r.status = 'ok' ORDER BY r.run_id"""):
        er = f"{100 * r['err_rel']:.2f}%" if r["err_rel"] is not None else "–"
        w(f"| {r['run_id']} | {r['case_name']} | {r['stage']} | {fmt(r['steps'])} | {fmt(r['wall_time_s'], 1)} | "
          f"{fmt(r['w_boundary'], 1)} | {fmt(r['d_visc'], 1)} | {fmt(r['d_fric'], 1)} | {fmt(r['err_abs'], 2)} | {er} |")
    w("\nThe yardstick of a published 2D DEM pile study for a quasi-static run: energy residual within 5%.\n")

    if a.query and os.path.exists(a.query):
        soil(w, ix)
        costs(w, ix)
        try:
            table = ix.query_output("table2")
            w("## The same table from `pilebed-query table2`\n")
            w("```\n" + table.rstrip() + "\n```\n")
        except pilebed.Error:
            pass

    w("## Figures\n")
    for title, path in made:
        rel = os.path.relpath(path, os.path.dirname(os.path.abspath(a.out)))
        w(f"### {title}\n\n![{title}]({rel})\n")

    atomic.write_text(a.out, "\n".join(out) + "\n")
    print(f"report: {a.out} ({len(made)} figures in {figdir})")


if __name__ == "__main__":
    run_main("report.py", main)
