#!/usr/bin/env python3
"""The soil of several beds and the piles' capacity read against it: the record of the biaxial tests over the
beds (mean ± sample standard deviation per layer and σ3, the Mohr–Coulomb fit per bed), and the plane-strain
bearing capacity of the tip from the measured φ (workflows/bearing.py) beside the DEM's R_p and R_p + R_s of the
single open pile at 0.1 D and at its peak, on the same beds.

    /usr/bin/python3 workflows/capacity.py --beds RUNS/paper/seed1 RUNS/paper/seed2 ... --variant elements \
        --query build/pilebed-query --out workflows/validation/soil_paper [--deeper DIR]

Each bed folder holds the index its biaxial tests wrote (index.sqlite) and the variant's single open pile under
sens/<variant>/ (workflows/sensitivity.py, workflows/band.py: its own index). --deeper names a load run of one
bed's single pile taken further (load.settlement = 0.2 D), whose index gives the rise from 0.1 D to 0.2 D.
Everything is read through pilebed-query. Writes soil.csv, soil_fit.csv, capacity.csv and README.md.
"""
import argparse
import csv
import io
import json
import math
import os
import subprocess
import sys

import bearing
import verdict

STUDY_RT = 28412e3      # N/m, the study's single open pile, R_p + R_s at 0.1 D (Table 2)
STUDY_PHI = 30.0        # the bearing layer's angle in the study's text (N = 50)
STUDY_DEM_OFFSET = (4.0, 5.0)  # the study's own q_u over the load tests' q_t: "a scale factor of 4.0-5.0"


def query(q, index, *args):
    r = subprocess.run([q, "--index", index, "--format", "json", *args], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"capacity: {q} --index {index} {' '.join(args)}: exit {r.returncode}: {r.stderr.strip()}")
    return json.loads(r.stdout)


def one(q, index, sql):
    rows = query(q, index, "sql", sql)
    return rows[0] if rows else {}


def pile(q, index):
    """The newest ok load run's single open pile: R_p, R_s at 0.1 D, the peak's q_u and settlement, the overburden."""
    run = one(q, index, "SELECT MAX(run_id) AS id FROM runs WHERE stage = 'load' AND status = 'ok'")
    if not run or run.get("id") is None:
        return None
    rid = run["id"]
    cap = one(q, index, f"SELECT R_p, R_s, R_p_plus_R_s FROM capacities WHERE run_id = {rid} AND kind = 'at_0.1D' "
                        "AND role IN ('single', 'centre')")
    mx = one(q, index, f"SELECT R_p, R_s, R_p_plus_R_s FROM capacities WHERE run_id = {rid} AND kind = 'max' "
                       "AND role IN ('single', 'centre')")
    m = {r["name"]: r["value"] for r in query(q, index, "sql", f"SELECT name, value FROM metrics WHERE run_id = {rid}")}
    return {"run_id": rid, "R_p": cap.get("R_p"), "R_ps": cap.get("R_p_plus_R_s"), "R_p_max": mx.get("R_p"),
            "R_ps_max": mx.get("R_p_plus_R_s"), "settlement_at_max": m.get("settlement_at_max"),
            "q_u": m.get("q_u"), "q_u_max": m.get("q_u_max")}


def write(path, text):
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def table(rows):
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--beds", nargs="+", required=True)
    ap.add_argument("--variant", default="elements")
    ap.add_argument("--query", default="build/pilebed-query")
    ap.add_argument("--sigma-v", type=float, default=None, help="overburden at the tip level, Pa (default: each "
                    "bed's, from its variant's sensitivity row in --rows)")
    ap.add_argument("--rows", default=None, help="a sensitivity.csv or band_rows.csv holding the variant's single "
                    "open pile per seed (sigma_v, the weight of the soil above the tip per chamber width)")
    ap.add_argument("--deeper", default=None, help="the folder of a single pile's load taken to 0.2 D (its index)")
    ap.add_argument("--depth", type=float, default=7.0, help="tip depth below the surface, m (pile.install_depth)")
    ap.add_argument("--width", type=float, default=1.0, help="tip width, m (pile.diameter)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    q = a.query
    sv = {}
    if a.rows:
        with open(a.rows, newline="") as f:
            for r in csv.DictReader(f):
                if r["variant"] == a.variant and r["case"] == "single_open":
                    sv[int(r["seed"])] = float(r["sigma_v"])
    tests, fits, caps = [], [], []
    for b in a.beds:
        idx = os.path.join(b, "index.sqlite")
        t = query(q, idx, "soil")
        f = query(q, idx, "soil", "--fit")
        tests += t
        fits += f
        p = pile(q, os.path.join(b, "sens", a.variant, "index.sqlite"))
        seed = t[0]["seed"] if t else None
        caps.append({"bed": b, "seed": seed, "pile": p, "fit": {r["layer"]: r for r in f}})
    if not tests:
        sys.exit("capacity: no biaxial test in the beds' indexes")
    os.makedirs(a.out, exist_ok=True)
    cols = list(tests[0].keys())
    write(os.path.join(a.out, "soil.csv"), table([cols] + [[r[c] for c in cols] for r in tests]))
    fcols = list(fits[0].keys())
    write(os.path.join(a.out, "soil_fit.csv"), table([fcols] + [[r[c] for c in fcols] for r in fits]))

    n = len(a.beds)
    L = [f"# The soil of {n} bed{'s' if n != 1 else ''} and the tip's capacity against it\n",
         "Written by `workflows/capacity.py` from the beds' indexes (`pilebed-query soil`, `soil --fit`) and the "
         f"single open pile of variant `{a.variant}` on each bed. Means ± sample standard deviation over the beds; "
         "95% intervals by Student's t.\n",
         "## The biaxial tests\n",
         "| layer | σ3 (kPa) | beds | porosity | φ_peak (°) | φ_cv (°) | ψ_max (°) | E50 (MPa) | servo err max | walls − contacts max | wall s a test |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for layer in ("bearing", "surface"):
        for s3 in sorted({r["sigma3_kPa"] for r in tests if r["layer"] == layer}):
            rs = [r for r in tests if r["layer"] == layer and r["sigma3_kPa"] == s3]

            def ms(k, d=1, sc=1.0):
                v = [sc * r[k] for r in rs if r.get(k) is not None]
                m = sum(v) / len(v)
                s = math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else None
                return f"{m:.{d}f}" + (f" ± {s:.{d}f}" if s is not None else "")
            L.append(f"| {layer} | {s3:g} | {len(rs)} | {ms('porosity', 3)} | {ms('phi_peak_deg')} | {ms('phi_cv_deg')} | "
                     f"{ms('psi_max_deg')} | {ms('E50_MPa')} | {ms('servo_err_max', 1, 100)}% | "
                     f"{ms('stress_diff_max', 1, 100)}% | {ms('wall_time_s', 0)} |")
    L += ["", "Mohr–Coulomb through each bed's three circles (`soil_fit.csv`):\n",
          "| layer | beds | φ_peak fit (°) [95% CI] | c_peak (kPa) | φ_cv fit (°) [95% CI] |", "|---|---|---|---|---|"]
    for layer in ("bearing", "surface"):
        fs = [r for r in fits if r["layer"] == layer]
        if not fs:
            continue
        L.append(f"| {layer} | {len(fs)} | {verdict.text(verdict.interval([r['phi_peak_fit_deg'] for r in fs]), 1)} | "
                 f"{verdict.text(verdict.interval([r['c_peak_kPa'] for r in fs]), 1)} | "
                 f"{verdict.text(verdict.interval([r['phi_cv_fit_deg'] for r in fs]), 1)} |")

    # The capacity: the strip at the bearing layer's measured angles, at each bed's overburden.
    rows = [["bed", "seed", "sigma_v", "gamma", "phi_peak", "phi_cv", "Q_phi_peak", "Q_phi_cv", "Q_phi_30",
             "R_p_0.1D", "R_ps_0.1D", "R_p_max", "R_ps_max", "settlement_at_max", "phi_for_R_ps", "phi_for_study"]]
    for c in caps:
        fb = c["fit"].get("bearing")
        p = c["pile"]
        s = a.sigma_v if a.sigma_v is not None else sv.get(c["seed"])
        if not fb or not p or s is None:
            continue
        gamma = s / a.depth  # the mean unit weight above the tip
        Qp = bearing.strip_capacity(fb["phi_peak_fit_deg"], s, gamma, a.width, a.depth)["Q"]
        Qc = bearing.strip_capacity(fb["phi_cv_fit_deg"], s, gamma, a.width, a.depth)["Q"]
        Q30 = bearing.strip_capacity(STUDY_PHI, s, gamma, a.width, a.depth)["Q"]
        rows.append([c["bed"], c["seed"], s, gamma, fb["phi_peak_fit_deg"], fb["phi_cv_fit_deg"], Qp, Qc, Q30,
                     p["R_p"], p["R_ps"], p["R_p_max"], p["R_ps_max"], p["settlement_at_max"],
                     bearing.phi_for(p["R_ps"], s, gamma, a.width, a.depth),
                     bearing.phi_for(STUDY_RT, s, gamma, a.width, a.depth)])
    write(os.path.join(a.out, "capacity.csv"), table(rows))
    if len(rows) > 1:
        k = {name: i for i, name in enumerate(rows[0])}
        col = lambda name: [r[k[name]] for r in rows[1:]]
        iv = lambda name, sc=1e-3, d=0: verdict.text(verdict.interval([sc * x for x in col(name)]), d)
        L += ["", "## The tip's capacity against the bed's own strength\n",
              "The plane-strain bearing capacity of a strip of width B = D = 1 m at the tip depth D_f = 7 m "
              "(`workflows/bearing.py`): q_u = q0 N_q d_q + ½ γ B N_γ, N_q = e^(π tan φ) tan²(45° + φ/2) "
              "(Prandtl–Reissner), N_γ = 2 (N_q + 1) tan φ (Vesić 1973), d_q = 1 + 2 tan φ (1 − sin φ)² arctan(D_f/B) "
              "(Brinch Hansen 1970); shape factors 1 (plane strain); q0 each bed's overburden at the tip level, "
              "γ = q0 / D_f. kN/m, per bed mean [95% CI]:\n",
              "| | value |", "|---|---|",
              f"| overburden q0 at the tip (kPa) | {iv('sigma_v', 1e-3, 0)} |",
              f"| bearing layer φ_peak (fit), φ_cv (fit) | {iv('phi_peak', 1, 1)}°, {iv('phi_cv', 1, 1)}° |",
              f"| strip at φ_peak | {iv('Q_phi_peak')} |",
              f"| strip at φ_cv | {iv('Q_phi_cv')} |",
              f"| strip at the study's φ = 30° | {iv('Q_phi_30')} |",
              f"| DEM, single open pile, R_p at 0.1 D | {iv('R_p_0.1D')} |",
              f"| DEM, R_p + R_s at 0.1 D | {iv('R_ps_0.1D')} |",
              f"| DEM, R_p + R_s at its peak (settlement {iv('settlement_at_max', 1, 3)} m) | {iv('R_ps_max')} |",
              f"| the φ at which the strip carries the DEM's R_p + R_s | {iv('phi_for_R_ps', 1, 1)}° |",
              f"| the φ at which it carries the study's 28,412 kN/m | {iv('phi_for_study', 1, 1)}° |",
              f"| the study's 28,412 kN/m | 28,412 |", ""]
    if a.deeper:
        d = pile(q, os.path.join(a.deeper, "index.sqlite"))
        if d:
            L.append(f"Taken to 0.2 D on one bed (`{a.deeper}`): R_p + R_s {1e-3 * d['R_ps']:,.0f} kN/m at 0.1 D, "
                     f"{1e-3 * d['R_ps_max']:,.0f} kN/m at its peak (settlement {d['settlement_at_max']:.3f} m).\n")
    write(os.path.join(a.out, "README.md"), "\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
