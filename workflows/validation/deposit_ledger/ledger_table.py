#!/usr/bin/python3
"""The ledger of bed files as CSV rows: python3 ledger_table.py LABEL=bed.h5 ...

Reads /pilebed/ledger (the state terms' changes since the reference point, the books, the error) and
/pilebed/params@dt of each file (through the pilebed package, python/); LABEL names the books the file was
written with."""
import csv
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "python", "src"))
import pilebed  # noqa: E402

TERMS = ("e_pot", "e_kin", "e_strain")


def row(label, path):
    ck = pilebed.open_checkpoint(path)
    L = ck.attrs["/pilebed/ledger"]
    dt = float(ck.attrs["/pilebed/params"]["dt"])
    d = {t: float(L[t]) - float(L[t + "0"]) for t in TERMS}
    return [label, path, f"{dt:.6g}"] + [f"{d[t]:.6g}" for t in TERMS] + [
        f"{float(L[k]):.6g}" for k in ("d_visc", "d_fric", "w_bnd", "err_abs", "err_rel")]


def main():
    out = csv.writer(sys.stdout, lineterminator="\n")
    out.writerow(["books", "file", "dt_s", "dE_pot_J", "dE_kin_J", "dE_strain_J", "D_visc_J", "D_fric_J",
                  "W_bnd_J", "err_abs_J", "err_rel"])
    for a in sys.argv[1:]:
        label, _, path = a.partition("=")
        out.writerow(row(label, path))


if __name__ == "__main__":
    main()
