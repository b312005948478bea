"""Figures of a pipeline run, read from the stage checkpoints through the pilebed package (python/).

Each figure is written as PNG and PDF and is meant to be read without the code: titles say
what is plotted, axes carry units, legends name the cases.

  Fig. 8  load–settlement with R_p/R_t          (loaded.h5: settlement, p<i>_R_t, p<i>_R_p)
  Fig. 6  energy ledger over steps, every stage  (*.h5: ledger_* series)
  Fig. 5  tip force while curing                 (cured.h5: time, p<i>_R_p)
  Fig. 9  contact forces around the tips at max R_t, three cases side by side (loaded.h5: snap_*)
  Fig. 10 particle displacement during loading, contour maps (loaded.h5: disp_*)
  driving resistance against depth               (installed.h5: depth, p<i>_*)
  the soil's biaxial tests: q and ε_v against ε_a per σ3, Mohr circles and envelope (soil/*.h5)

Series names are documented in results_schema/checkpoint.md and the stage sources.
"""
import functools
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection
import matplotlib.tri as mtri  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "python", "src"))
import pilebed  # noqa: E402
from pilebed import atomic  # noqa: E402
from pilebed import cases as case_table  # noqa: E402

# The cases drawn: those of the case table (set_cases; workflows/cases.tsv by default), in table order.
TABLE = case_table.read_cases()
CASES = [(c.name, c.label) for c in TABLE.values()]
_PALETTE = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive"]
COLOURS = {c: _PALETTE[i % len(_PALETTE)] for i, c in enumerate(TABLE)}
# How the driving record names an installation (the first case that names it runs it).
INSTALL_LABELS = {"single_open": "single, open", "three": "three-pile row, centre"}


def set_cases(path):
    """Draw the cases of another case table (a user's own)."""
    global TABLE, CASES, COLOURS
    TABLE = case_table.read_cases(path)
    CASES = [(c.name, c.label) for c in TABLE.values()]
    COLOURS = {c: _PALETTE[i % len(_PALETTE)] for i, c in enumerate(TABLE)}


@functools.lru_cache(maxsize=16)
def _open(path, mtime_ns, size):
    return pilebed.open_checkpoint(path)


def _checkpoint(path):
    """The checkpoint, checked as the stages check it, once per file version for all the figures."""
    st = os.stat(path) if os.path.exists(path) else None
    return _open(path, st.st_mtime_ns if st else 0, st.st_size if st else 0)


def _state(path):
    """(meta dict, series mapping) of a checkpoint's stage state."""
    ck = _checkpoint(path)
    return ck.meta, ck.series


def _case_file(runs, case, stage):
    return TABLE[case].file(runs, stage)


def _reported(meta):
    return int(meta.get("piles", {}).get("reported", 0))


def pile_diameter(runs):
    meta, _ = _state(_case_file(runs, next(iter(TABLE)), "loaded"))
    return float(meta["piles"]["diameter"])


def _save(fig, figdir, name):
    png = atomic.save_figure(fig, os.path.join(figdir, name + ".png"), dpi=130)
    plt.close(fig)
    return png


def load_settlement(runs, figdir):
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    for case, label in CASES:
        meta, s = _state(_case_file(runs, case, "loaded"))
        p = f"p{_reported(meta)}_"
        st = s["settlement"] * 1e3
        ax.plot(st, s[p + "R_t"] / 1e3, color=COLOURS[case], label=label + ": R_t")
        ax.plot(st, s[p + "R_p"] / 1e3, color=COLOURS[case], ls="--", label=label + ": R_p")
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.abs(s[p + "R_t"]) > 0, s[p + "R_p"] / s[p + "R_t"], np.nan)
        ax2.plot(st, ratio, color=COLOURS[case], label=label)
    ax.set_xlabel("settlement during loading (mm)")
    ax.set_ylabel("resistance (kN per m)")
    ax.set_title("Load–settlement (study Fig. 8)")
    ax.legend(fontsize=7)
    ax2.set_xlabel("settlement during loading (mm)")
    ax2.set_ylabel("R_p / R_t (-)")
    ax2.axhspan(0.85, 0.90, color="0.85", label="study, single open: 0.85–0.90")
    ax2.set_ylim(0, 1.1)
    ax2.set_title("Share of the pipe tip in the tip resistance")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, figdir, "fig8_load_settlement")


def energy_ledger(runs, figdir):
    stages = [("bed", os.path.join(runs, "bed.h5"))]
    first = case_table.installs(TABLE)
    for case, _ in CASES:
        inst = TABLE[case].install
        if first[inst].name == case:  # an installation is drawn once, with the first case that names it
            stages.append((f"{inst}: installed", _case_file(runs, case, "installed")))
        for st in ("cured", "loaded"):
            stages.append((f"{case}: {st}", _case_file(runs, case, st)))
    n = len(stages)
    cols = 4
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.0 * rows), squeeze=False)
    terms = [("ledger_w_bnd", "W boundary"), ("ledger_e_pot", "ΔE pot"), ("ledger_e_kin", "ΔE kin"),
             ("ledger_e_strain", "ΔE strain"), ("ledger_d_visc", "D visc"), ("ledger_d_fric", "D fric"),
             ("ledger_err_abs", "error")]
    for i, (title, path) in enumerate(stages):
        ax = axes[i // cols][i % cols]
        _, s = _state(path)
        if "ledger_step" not in s:
            ax.set_title(title + " (no ledger)")
            continue
        for key, lab in terms:
            ax.plot(s["ledger_step"], s[key] / 1e3, label=lab, lw=1.2 if key != "ledger_err_abs" else 2)
        err = s["ledger_err_rel"][-1] * 100 if len(s["ledger_err_rel"]) else float("nan")
        ax.set_title(f"{title}: err {err:.2f}%", fontsize=9)
        ax.set_xlabel("step")
        ax.set_ylabel("kJ per m")
        if i == 0:
            ax.legend(fontsize=6)
    for j in range(n, rows * cols):
        axes[j // cols][j % cols].axis("off")
    fig.suptitle("Energy ledger of every stage (study Fig. 6): W = ΔE_pot + ΔE_kin + ΔE_strain + D_visc + D_fric + error")
    fig.tight_layout()
    return _save(fig, figdir, "fig6_energy_ledger")


def tip_force_curing(runs, figdir):
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for case, label in CASES:
        meta, s = _state(_case_file(runs, case, "cured"))
        p = f"p{_reported(meta)}_"
        ax.plot(s["time"], s[p + "R_p"] / 1e3, color=COLOURS[case], label=label)
    ax.set_xlabel("time held static (s)")
    ax.set_ylabel("vertical force on the tip elements (kN per m)")
    ax.set_title("Tip force while curing (study Fig. 5)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, figdir, "fig5_tip_force_curing")


def _walls(ax, meta):
    piles = meta.get("piles", {})
    tip = piles.get("tip_y_installed")
    for p in piles.get("pipes", []):
        half = p["diameter"] / 2 - p["thickness"] / 2
        for x in (p["x"] - half, p["x"] + half):
            if tip is not None:
                ax.plot([x, x], [tip, tip + p["length"]], color="k", lw=2)


def contact_forces(runs, figdir):
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.5), sharey=True)
    fmax = 0
    data = []
    for case, _ in CASES:
        meta, s = _state(_case_file(runs, case, "loaded"))
        data.append((meta, s))
        if len(s.get("snap_f", [])):
            fmax = max(fmax, float(np.max(s["snap_f"])))
    for ax, (case, label), (meta, s) in zip(axes, CASES, data):
        if len(s.get("snap_f", [])) == 0:
            ax.set_title(label + " (no snapshot)")
            continue
        seg = np.stack([np.stack([s["snap_x1"], s["snap_y1"]], 1), np.stack([s["snap_x2"], s["snap_y2"]], 1)], 1)
        widths = 0.3 + 4.0 * s["snap_f"] / fmax
        ax.add_collection(LineCollection(seg, linewidths=widths, colors="tab:red"))
        _walls(ax, meta)
        ax.set_xlim(min(s["snap_x1"].min(), s["snap_x2"].min()), max(s["snap_x1"].max(), s["snap_x2"].max()))
        ax.set_ylim(min(s["snap_y1"].min(), s["snap_y2"].min()), max(s["snap_y1"].max(), s["snap_y2"].max()))
        ax.set_aspect("equal")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    fig.suptitle(f"Contact forces around the tips at maximum R_t (study Fig. 9); line width ∝ force, max {fmax / 1e3:.0f} kN per m")
    fig.tight_layout()
    return _save(fig, figdir, "fig9_contact_forces")


def _soil_kind(path):
    """Per body (row i = body with stable id i, as the disp_* series): True for free soil (dynamic bodies)."""
    return _checkpoint(path).soil()


def _masked_triangulation(x, y):
    """Delaunay triangulation of the particle centres with the triangles that span no soil masked:
    any edge longer than 3 median edges (air above the surface, the holes of frozen plugs and pipes)."""
    tri = mtri.Triangulation(x, y)
    t = tri.triangles
    e = np.stack([np.hypot(x[t[:, i]] - x[t[:, (i + 1) % 3]], y[t[:, i]] - y[t[:, (i + 1) % 3]]) for i in range(3)], 1)
    tri.set_mask(e.max(axis=1) > 3 * np.median(e))
    return tri


def displacement(runs, figdir):
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.5), sharey=True)
    last = None
    vmax = 0
    data = []
    for case, _ in CASES:
        path = _case_file(runs, case, "loaded")
        meta, s = _state(path)
        soil = _soil_kind(path)
        keep = soil if soil is not None and len(soil) == len(s["disp_dx"]) else np.ones(len(s["disp_dx"]), bool)
        mag = np.hypot(s["disp_dx"], s["disp_dy"])[keep] * 1e3
        data.append((meta, s["disp_x0"][keep], s["disp_y0"][keep], mag))
        vmax = max(vmax, float(np.percentile(mag, 99.5)) if len(mag) else 0)
    for ax, (case, label), (meta, x0, y0, mag) in zip(axes, CASES, data):
        if len(mag) < 3:
            ax.set_title(label + " (no data)")
            continue
        levels = np.linspace(0, max(vmax, 1e-6), 21)
        last = ax.tricontourf(_masked_triangulation(x0, y0), np.minimum(mag, vmax), levels=levels, cmap="viridis")
        _walls(ax, meta)
        ax.set_aspect("equal")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    if last is not None:
        fig.colorbar(last, ax=axes, label="displacement from start to end of loading (mm)", shrink=0.8)
    fig.suptitle("Free-soil displacement during loading (study Fig. 10; outside the soil masked)")
    return _save(fig, figdir, "fig10_displacement")


def driving_resistance(runs, figdir):
    """Driving record: the resistance averaged over each row's penetration (work ÷ penetration) by role,
    and the soil plug (its length against depth beside the fully coring line, and the IFR)."""
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5.5), sharey=True)
    for inst, c in case_table.installs(TABLE).items():
        case, label, path = c.name, INSTALL_LABELS.get(inst, inst), _case_file(runs, c.name, "installed")
        meta, s = _state(path)
        p = f"p{_reported(meta)}_"
        avg = p + "total_avg" in s
        for key, ls in (("total", "-"), ("R_p", "--"), ("R_fi", ":")):
            k = p + key + ("_avg" if avg else "")
            if k in s:
                ax.plot(s[k] / 1e3, s["depth"], color=COLOURS[case], ls=ls, label=f"{label}: {key}")
        if p + "plug_length" in s:
            plug = (meta.get("install", {}).get("plug") or [{}])[_reported(meta)]
            mode = plug.get("mode", "")
            ifr = plug.get("ifr_last_D", float("nan"))
            ax2.plot(s[p + "plug_length"], s["depth"], color=COLOURS[case],
                     label=f"{label}: plug length (IFR over the last D {ifr:.2f}, {mode})")
    d = np.linspace(0, max(ax.get_ylim()), 2)
    ax2.plot(d, d, color="0.6", ls="--", label="fully coring (plug length = depth)")
    ax.invert_yaxis()
    ax.set_xlabel("driving resistance, mean over each row (kN per m)")
    ax.set_ylabel("tip depth below the bed surface (m)")
    ax.set_title("Driving resistance by role (work ÷ penetration per row)")
    ax.legend(fontsize=7)
    ax2.set_xlabel("plug length: soil column above the tip inside (m)")
    ax2.set_title("Soil plug during driving")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, figdir, "driving_resistance")


def biaxial_tests(runs, figdir):
    """Per layer: q–ε_a and ε_v–ε_a of each test, and the Mohr circles at the peak with the least-squares envelope
    t = s sin φ + c cos φ through their tops (the fit pilebed-query soil --fit makes). None without tests."""
    soil = os.path.join(runs, "soil")
    files = sorted(f for f in os.listdir(soil) if f.endswith(".h5") and ".partial" not in f) if os.path.isdir(soil) else []
    if not files:
        return None
    tests = {}
    for f in files:
        meta, s = _state(os.path.join(soil, f))
        b = meta["biaxial"]
        tests.setdefault(b["sample"]["layer"], []).append((b["result"]["sigma3_Pa"], s, b["result"]))
    layers = sorted(tests)
    fig, axes = plt.subplots(len(layers), 3, figsize=(14, 4 * len(layers)), squeeze=False)
    for row, layer in enumerate(layers):
        aq, av, am = axes[row]
        pts = []
        for s3, s, r in sorted(tests[layer], key=lambda t: t[0]):
            lab = f"σ3 = {s3 / 1e3:.0f} kPa: φ_peak {r['phi_peak_deg']:.1f}°, φ_cv {r['phi_cv_deg']:.1f}°"
            aq.plot(100 * s["eps_a"], s["q"] / 1e3, label=lab)
            av.plot(100 * s["eps_a"], 100 * s["eps_v"], label=f"σ3 = {s3 / 1e3:.0f} kPa")
            sc, tc = r["mohr_s_peak_Pa"] / 1e3, r["mohr_t_peak_Pa"] / 1e3
            pts.append((sc, tc))
            th = np.linspace(0, np.pi, 100)
            am.plot(sc + tc * np.cos(th), tc * np.sin(th), lw=1)
        aq.set_xlabel("axial strain ε_a (%)")
        aq.set_ylabel("q = σ1 − σ3 (kPa)")
        aq.set_title(f"{layer} layer: deviator stress")
        aq.legend(fontsize=7)
        av.set_xlabel("axial strain ε_a (%)")
        av.set_ylabel("volumetric strain ε_v (%, compression +)")
        av.set_title(f"{layer} layer: volume change")
        av.legend(fontsize=7)
        if len(pts) >= 2:
            sv = np.array([p[0] for p in pts])
            tv = np.array([p[1] for p in pts])
            a, b = np.polyfit(sv, tv, 1)
            a = min(max(a, -1.0), 1.0)
            phi = np.degrees(np.arcsin(a))
            c = b / np.sqrt(1 - a * a)
            sig = np.linspace(0, 1.1 * max(sv + tv), 50)
            am.plot(sig, c + sig * np.tan(np.radians(phi)), "k--", label=f"envelope: φ = {phi:.1f}°, c = {c:.0f} kPa")
            am.legend(fontsize=7)
        am.set_xlabel("normal stress σ (kPa)")
        am.set_ylabel("shear stress τ (kPa)")
        am.set_title(f"{layer} layer: Mohr circles at the peak")
        am.set_aspect("equal", adjustable="datalim")
    fig.suptitle("Virtual biaxial tests of the bed's layers (pilebed-biaxial)")
    fig.tight_layout()
    return _save(fig, figdir, "soil_biaxial")


def make_all(runs, index, figdir):
    """All figures; returns [(title, png path)]."""
    soil = biaxial_tests(runs, figdir)
    return ([("The soil: virtual biaxial tests", soil)] if soil else []) + [
        ("Load–settlement and R_p/R_t (Fig. 8)", load_settlement(runs, figdir)),
        ("Energy ledger of every stage (Fig. 6)", energy_ledger(runs, figdir)),
        ("Tip force while curing (Fig. 5)", tip_force_curing(runs, figdir)),
        ("Contact forces at maximum R_t (Fig. 9)", contact_forces(runs, figdir)),
        ("Particle displacement during loading (Fig. 10)", displacement(runs, figdir)),
        ("Driving resistance and soil plug against depth", driving_resistance(runs, figdir)),
    ]
