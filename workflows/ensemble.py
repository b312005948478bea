#!/usr/bin/env python3
"""The report of an ensemble: N beds of one scale (seeds SEED0 .. SEED0 + N − 1), the three cases on each,
every bed in one index. Every number is `pilebed-query table2 --ensemble` / `ratios --ensemble` (mean,
sample standard deviation, 95% confidence interval of the mean by Student's t over the beds, n − 1
degrees of freedom), beside the study's Table 2, and one figure with the interval as error bars and
each bed as a dot.

    /usr/bin/python3 workflows/ensemble.py --index runs/ensemble/demo/index.sqlite \
        --query build/pilebed-query --out runs/ensemble/demo/ensemble.md

`make ensemble` (N=5 SCALE=demo by default) runs the beds and then this.
"""
import argparse
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "python", "src"))
import pilebed  # noqa: E402
from pilebed import atomic, jsonread, reference  # noqa: E402
from pilebed.scripts import fail, run_main  # noqa: E402

# The study's three cases (their Table 2 is the comparison), in the case table's order and colours.
CASES = [("single_open", "single, open"), ("three_open", "three-pile centre, open"),
         ("three_closed", "three-pile centre, closed")]
# The study's Table 2 (kN/m at 0.1 D): R_p + R_s, R_p, R_s.
STUDY = {c: (v["R_t"], v["R_p"], v["R_s"]) for c, v in reference.TABLE2.items()}
GO, GC = reference.GROUP_RATIO["three_open"], reference.GROUP_RATIO["three_closed"]
COLOURS = {"single_open": "tab:blue", "three_open": "tab:orange", "three_closed": "tab:green"}


def query(ix, *args):
    """Every digit of `pilebed-query … --format json ARGS` on the ensemble's index."""
    return jsonread.loads(ix.query_output(*args, format="json"), f"pilebed-query --index {ix.path}")


def interval(row, scale=1.0, digits=2):
    m, lo, hi, sd = row["mean"], row["ci95_low"], row["ci95_high"], row["sd"]
    if m is None:
        return "–"
    if lo is None:
        return f"{scale * m:,.{digits}f} (one bed)"
    return f"{scale * m:,.{digits}f} ± {scale * sd:,.{digits}f} [{scale * lo:,.{digits}f}, {scale * hi:,.{digits}f}]"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--index", required=True)
    ap.add_argument("--query", default="build/pilebed-query")
    ap.add_argument("--scale", default=None, help="the scale to report (default: the only one in the index)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    ix = pilebed.open_index(a.index, query=a.query)
    t2 = query(ix, "table2", "--ensemble")
    gr = query(ix, "ratios", "--ensemble")
    scales = sorted({r["scale"] for r in t2})
    if a.scale is None:
        if len(scales) != 1:
            fail("ensemble.py", f"{a.index}: expected one scale, found {', '.join(scales) or 'none'}; give --scale")
        a.scale = scales[0]
    t2 = {(r["case_name"], r["quantity"]): r for r in t2 if r["scale"] == a.scale}
    gr = {r["quantity"]: r for r in gr if r["scale"] == a.scale}
    missing = [c for c, _ in CASES if (c, "R_t") not in t2]
    if missing:
        fail("ensemble.py", f"{a.index}: table2 --ensemble: expected the cases of every bed; missing {', '.join(missing)}")
    # Per-bed values for the dots of the figure (the same rows the ensemble pooled).
    per_bed = {}
    for r in ix.rows("SELECT case_name, R_t, R_p, R_t_ratio FROM table2 WHERE scale = ? ORDER BY bed_run_id", (a.scale,)):
        R_t, R_p = r["R_t"], r["R_p"]
        per_bed.setdefault(r["case_name"], []).append((R_t, R_p / R_t if R_t else None, r["R_t_ratio"]))
    ix.close()

    n = t2[("single_open", "R_t")]["beds"]
    seeds = t2[("single_open", "R_t")]["seeds"]
    out_dir = os.path.dirname(os.path.abspath(a.out))
    fig_dir = os.path.join(out_dir, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    L = [f"# Ensemble — scale `{a.scale}`, {n} beds (seeds {seeds})\n",
         f"Index: `{os.path.relpath(a.index, out_dir)}`; every number is `pilebed-query table2 --ensemble` or "
         "`ratios --ensemble` on it. Each cell: mean ± sample standard deviation [95% confidence interval of the "
         "mean, Student's t over the beds with n − 1 degrees of freedom]. kN per metre of thickness at settlement "
         "0.1 D; R_t = R_p + R_s as the study's Table 2 sums it; ratios to the single open pile of the same bed.\n",
         "| | " + " | ".join(label for _, label in CASES) + " |", "|---|---|---|---|"]
    for q, label, sc, d in [("R_t", "R_t = R_p + R_s", 1e-3, 0), ("R_p", "R_p", 1e-3, 0), ("R_s", "R_s", 1e-3, 0),
                            ("R_p_over_R_t", "R_p / R_t", 1, 2), ("R_t_ratio", "R_t ratio", 1, 2)]:
        L.append(f"| {label} | " + " | ".join(interval(t2[(c, q)], sc, d) for c, _ in CASES) + " |")
    L.append("| R_t, study | " + " | ".join(f"{STUDY[c][0]:,} ({STUDY[c][0] / STUDY['single_open'][0]:.2f})"
                                              for c, _ in CASES) + " |")
    L.append("| R_p / R_t, study | " + " | ".join(f"{STUDY[c][1] / STUDY[c][0]:.2f}" for c, _ in CASES) + " |\n")

    L += ["## Group ratios and whether open and closed differ\n",
          "| quantity | beds | mean ± sd [95% CI] |", "|---|---|---|"]
    for q in ["three_open_R_p_plus_R_s_ratio", "three_closed_R_p_plus_R_s_ratio", "open_minus_closed_R_p_plus_R_s_ratio",
              "three_open_R_t_ratio", "three_closed_R_t_ratio", "open_minus_closed_R_t_ratio"]:
        if q in gr:
            L.append(f"| {q} | {gr[q]['beds']} | {interval(gr[q], 1, 3)} |")
    d = gr.get("open_minus_closed_R_p_plus_R_s_ratio")
    if d and d["ci95_low"] is not None:
        # The rule of workflows/verdict.py, on the query's interval of the paired difference.
        if d["ci95_low"] > 0:
            verdict = ("closed below open is *reproduced*: the interval of the paired difference open − closed "
                       "excludes zero with the study's sign (0.81 > 0.68)")
        elif d["ci95_high"] < 0:
            verdict = ("closed below open is *contradicted*: the interval of the paired difference open − closed "
                       "excludes zero with the other sign")
        else:
            verdict = ("closed below open is *undecided*: the interval of the paired difference open − closed "
                       "contains zero")
        L.append(f"\nOn these {d['beds']} beds {verdict}. The study's difference is {GO:.2f} − {GC:.2f} = {GO - GC:.2f}.\n")

    fig, ax = plt.subplots(1, 3, figsize=(13, 4.2))
    for i, (c, label) in enumerate(CASES):
        pts = per_bed.get(c, [])
        for k, (q, sc, j) in enumerate([("R_t", 1e-3, 0), ("R_p_over_R_t", 1, 1), ("R_t_ratio", 1, 2)]):
            r = t2[(c, q)]
            if r["mean"] is None:
                continue
            err = None if r["ci95_low"] is None else [[sc * (r["mean"] - r["ci95_low"])], [sc * (r["ci95_high"] - r["mean"])]]
            ax[k].errorbar([i], [sc * r["mean"]], yerr=err, fmt="o", color=COLOURS[c], capsize=6, ms=8,
                           label="pilebed, mean and 95% CI" if i == 0 else None)
            ys = [sc * p[j] for p in pts if p[j] is not None]
            ax[k].plot([i + 0.15] * len(ys), ys, ".", color="0.35", label="one bed" if i == 0 else None)
        ax[0].plot([i - 0.15], [STUDY[c][0]], "k*", ms=10, label="study" if i == 0 else None)
        ax[1].plot([i - 0.15], [STUDY[c][1] / STUDY[c][0]], "k*", ms=10)
        ax[2].plot([i - 0.15], [STUDY[c][0] / STUDY["single_open"][0]], "k*", ms=10)
    for k, title in enumerate(["R_t = R_p + R_s at 0.1 D (kN/m)", "R_p / R_t", "R_t / R_t of the single pile"]):
        ax[k].set_xticks(range(3), [label.replace(", ", "\n") for _, label in CASES], fontsize=8)
        ax[k].set_title(title, fontsize=10)
        ax[k].set_xlim(-0.5, 2.5)
        ax[k].grid(alpha=0.3)
    ax[0].set_ylim(bottom=0)
    ax[1].set_ylim(0, 1.05)
    ax[0].legend(fontsize=8)
    fig.suptitle(f"Ensemble of {n} beds, scale {a.scale}: mean with 95% confidence interval (Student t over beds)",
                 fontsize=11)
    fig.tight_layout()
    png = atomic.save_figure(fig, os.path.join(fig_dir, "ensemble.png"), dpi=130)
    plt.close(fig)
    L.append(f"![Ensemble: mean and 95% CI per case]({os.path.relpath(png, out_dir)})\n")
    atomic.write_text(a.out, "\n".join(L) + "\n")
    print(f"ensemble: {a.out} ({n} beds, figure {os.path.relpath(png)})")


if __name__ == "__main__":
    run_main("ensemble.py", main)
