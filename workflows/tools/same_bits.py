#!/usr/bin/python3
"""Compare two pilebed checkpoints bit for bit: every dataset under /pilebed (the restart state: bodies,
elements, contacts, ledger, stage series and meta), floating-point values by their bits. Prints the count and
each dataset that differs or is missing; exits 1 if any does, 2 on a file that cannot be read.

    workflows/tools/same_bits.py A.h5 B.h5

Provenance (revision, times, paths) lives in root attributes and is not compared: two builds or two machines
that compute the same state pass. Each file is read through the pilebed package (python/), its seal and
content digests checked."""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "python", "src"))
import pilebed  # noqa: E402


def same(a, b):
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        if a.dtype.kind == "f":
            return a.tobytes() == b.tobytes()
        return np.array_equal(a, b)
    return a == b


def main():
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        da, db = (pilebed.open_checkpoint(p).datasets for p in sys.argv[1:3])
    except pilebed.Error as e:
        print(f"same_bits: {e}", file=sys.stderr)
        return 2
    bad, n = [], 0
    for p in sorted(da):
        if p not in db:
            bad.append(f"missing in {sys.argv[2]}: {p}")
            continue
        n += 1
        if not same(da[p], db[p]):
            bad.append(f"differs: {p}")
    for p in sorted(db):
        if p not in da:
            bad.append(f"missing in {sys.argv[1]}: {p}")
    for line in bad:
        print(line)
    print(f"{n} datasets compared, {len(bad)} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
