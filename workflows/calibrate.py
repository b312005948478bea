#!/usr/bin/env python3
"""Calibrate a layer's interparticle friction to a target peak friction angle by virtual biaxial tests.

Each try runs pilebed-biaxial on the bed's layer at one confining stress with the layer's grain pair given
the friction angle tried (a scene override, materials.overrides."<layer>_layer/<layer>_layer".friction_deg),
reads φ_peak from the index (pilebed-query soil), and moves the friction by the secant through the two
tries that bracket the target (bisection where the secant would leave the bracket), until φ_peak is within
--tol of the target. Writes the calibrated material set (a scene's "materials" object) and a CSV of the
tries. The study's Table 1 stays the default of `demo` and `paper`: a calibrated set is for a user's scene.

The bed keeps its fabric (deposited with the scene's own friction): what is calibrated is the grains'
friction on that fabric; a bed deposited again with the calibrated friction packs differently.

usage: calibrate.py --bed BED.h5 --scene SCENE.json --layer bearing --target-phi 35 --out materials.json
                    [--sigma3-kpa 375] [--build build] [--work DIR] [--lo 5] [--hi 45] [--tol 0.5] [--max-tries 10]
"""
import argparse
import csv
import os
import subprocess
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "python", "src"))
import pilebed  # noqa: E402
from pilebed import atomic, commands  # noqa: E402
from pilebed.scripts import run_main  # noqa: E402


def fail(msg):
    print(f"calibrate.py: {msg}", file=sys.stderr)
    sys.exit(2)


def run_test(a, friction_deg, n):
    out = os.path.join(a.work, f"try{n}_{friction_deg:.4f}deg.h5")
    pair = f"{a.layer}_layer/{a.layer}_layer"
    cmd = commands.stage("biaxial", build=a.build, inp=a.bed, out=out, scene=a.scene, index=a.index, scale=None,
                         threads=a.threads, resume=False,
                         sets=[f"biaxial.layer={a.layer}", f"biaxial.sigma3={a.sigma3_kpa * 1e3:g}",
                               "materials.source=as_published",
                               f"materials.overrides.{pair}.friction_deg={friction_deg:.6g}"] + a.set)
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        fail(f"pilebed-biaxial at friction {friction_deg:g} deg exited {res.returncode}:\n{res.stderr.strip()}")
    rows = pilebed.open_index(a.index, query=os.path.join(a.build, "pilebed-query")).query_text("soil")
    if not rows:
        fail(f"{a.index}: soil: expected the test just run, found none")
    r = max(rows, key=lambda r: int(r["run_id"]))  # the newest
    return float(r["phi_peak_deg"]), float(r["phi_cv_deg"]), float(r["inertial_number_max"]), out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bed", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--layer", choices=["bearing", "surface"], required=True)
    ap.add_argument("--target-phi", type=float, required=True, help="target φ_peak, degrees")
    ap.add_argument("--out", required=True, help="the calibrated material set (JSON)")
    ap.add_argument("--sigma3-kpa", type=float, default=375.0, help="confining stress of the tests, kPa")
    ap.add_argument("--build", default="build")
    ap.add_argument("--work", default=None, help="folder of the tries (default: <out>.tries/)")
    ap.add_argument("--lo", type=float, default=5.0, help="lowest interparticle friction angle tried, degrees")
    ap.add_argument("--hi", type=float, default=45.0, help="highest, degrees")
    ap.add_argument("--tol", type=float, default=0.5, help="degrees")
    ap.add_argument("--max-tries", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], help="further scene overrides for every try")
    a = ap.parse_args()
    if not os.path.isfile(a.bed):
        fail(f"{a.bed}: --bed: expected a deposited bed (bed.h5), it does not exist")
    if not os.path.isfile(a.scene):
        fail(f"{a.scene}: --scene: expected a scene file, it does not exist")
    if not (0 < a.lo < a.hi < 90):
        fail(f"--lo {a.lo}, --hi {a.hi}: expected 0 < lo < hi < 90 degrees")
    a.work = a.work or a.out + ".tries"
    os.makedirs(a.work, exist_ok=True)
    a.index = os.path.join(a.work, "index.sqlite")

    tries = []
    def test(x):
        phi, cv, inertial, path = run_test(a, x, len(tries) + 1)
        tries.append((x, phi, cv, inertial, path))
        print(f"calibrate: try {len(tries)}: interparticle friction {x:.3f} deg -> phi_peak {phi:.2f} deg "
              f"(phi_cv {cv:.2f}, I max {inertial:.2g})", flush=True)
        return phi - a.target_phi

    lo, hi = a.lo, a.hi
    flo, fhi = test(lo), test(hi)
    if flo > 0 or fhi < 0:
        fail(f"the target {a.target_phi} deg is not between the peak angles at {lo} and {hi} deg "
             f"({flo + a.target_phi:.2f} and {fhi + a.target_phi:.2f}); widen --lo/--hi, or the grains cannot reach it")
    best = min(tries, key=lambda t: abs(t[1] - a.target_phi))
    while abs(best[1] - a.target_phi) > a.tol and len(tries) < a.max_tries:
        x = lo - flo * (hi - lo) / (fhi - flo) if fhi != flo else 0.5 * (lo + hi)
        if not (lo + 0.05 * (hi - lo) < x < hi - 0.05 * (hi - lo)):
            x = 0.5 * (lo + hi)
        fx = test(x)
        if fx < 0:
            lo, flo = x, fx
        else:
            hi, fhi = x, fx
        best = min(tries, key=lambda t: abs(t[1] - a.target_phi))
    converged = abs(best[1] - a.target_phi) <= a.tol

    def write_tries(f):
        wr = csv.writer(f)
        wr.writerow(["try", "friction_deg", "phi_peak_deg", "phi_cv_deg", "inertial_number_max", "file"])
        for i, t in enumerate(tries, 1):
            wr.writerow([i, f"{t[0]:.6g}", f"{t[1]:.4f}", f"{t[2]:.4f}", f"{t[3]:.3g}", os.path.basename(t[4])])
    atomic.write_with(os.path.join(a.work, "tries.csv"), write_tries, newline="")
    if not converged:
        fail(f"no try within {a.tol} deg of {a.target_phi} deg in {len(tries)} tries (closest: {best[1]:.2f} deg at "
             f"{best[0]:.3f} deg; the tries are in {a.work}/tries.csv): a small sample's scatter may exceed the tolerance")
    pair = f"{a.layer}_layer/{a.layer}_layer"
    material = {"source": "as_published", "overrides": {pair: {"friction_deg": round(best[0], 6)}}}
    record = {"materials": material,
              "calibrated": {"layer": a.layer, "target_phi_peak_deg": a.target_phi, "phi_peak_deg": best[1],
                             "phi_cv_deg": best[2], "sigma3_kPa": a.sigma3_kpa, "tries": len(tries),
                             "bed": os.path.abspath(a.bed), "tolerance_deg": a.tol}}
    atomic.write_json(a.out, record, indent=2)
    print(f"calibrate: {a.layer} layer: interparticle friction {best[0]:.3f} deg gives phi_peak {best[1]:.2f} deg "
          f"(target {a.target_phi}) at sigma3 {a.sigma3_kpa:g} kPa in {len(tries)} tries; the scene's \"materials\": "
          f"{a.out} (key materials)")


if __name__ == "__main__":
    run_main("calibrate.py", main)
