#!/usr/bin/env python3
"""A run read in Python, as in a notebook: the index's Table 2, the single open pile's load–settlement curve from its
loaded checkpoint, and where its numbers come from. Plots R_t and R_p against settlement to a PNG.

    /usr/bin/python3 python/examples/load_settlement.py runs/tiny [load_settlement.png]
"""
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src"))
import pilebed  # noqa: E402

runs = sys.argv[1] if len(sys.argv) > 1 else "runs/tiny"
png = sys.argv[2] if len(sys.argv) > 2 else "load_settlement.png"

# The index: Table 2 as a DataFrame (the view table2), one row per bed and case.
ix = pilebed.open_index(os.path.join(runs, "index.sqlite"))
t2 = ix.table2()
print(t2[["case_name", "R_t", "R_p", "R_s", "R_t_ratio"]].to_string(index=False))

# The single open pile's loaded checkpoint: its seal and digests checked, its records by name with units.
row = t2[t2.case_name == "single_open"].iloc[-1]
ck = pilebed.open_checkpoint(os.path.join(runs, "single_open", "loaded.h5"))
pile = ck.pile_series(ck.reported)
settlement = ck.series["settlement"]
D = ck.meta["piles"]["diameter"]

# Where the number comes from: the load run, its ancestors back to the outlines, the program that made it.
chain = pilebed.lineage(ix, int(row.load_run_id))
print(" <- ".join(f"{r.stage} {r.run_id}" for r in chain.itertuples()))
prov = ix.provenance(int(row.load_run_id))
print(f"program {prov['program_version']} ({prov['git_revision']}), scene {prov['scene_digest']}, "
      f"load rate {prov['parameters'].get('load.rate')} m/s")

fig, ax = plt.subplots(figsize=(6, 4.2))
ax.plot(1e3 * settlement, pile["R_t"] / 1e3, label="R_t = R_p + R_s + R_fe")
ax.plot(1e3 * settlement, pile["R_p"] / 1e3, "--", label="R_p (pipe tip)")
ax.axvline(1e3 * 0.1 * D, color="0.6", ls=":", label="0.1 D")
ax.plot([1e3 * 0.1 * D], [row.R_t / 1e3], "ko", label="Table 2's R_p + R_s at 0.1 D (index)")
ax.set_xlabel(f"settlement during loading ({'mm'})")
ax.set_ylabel(f"resistance (k{ck.series.units['p0_R_t'].replace(' m-1', '/m')})")
ax.set_title(f"Single open pile, D = {D} m: load–settlement")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(png, dpi=120)
print(f"load–settlement: {png}")
