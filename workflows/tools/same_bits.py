#!/usr/bin/python3
"""Compare two pilebed checkpoints bit for bit: every dataset under /pilebed (the restart state: bodies,
elements, contacts, ledger, stage series and meta), floating-point values by their bits. Prints the count and
each dataset that differs or is missing; exits 1 if any does, 2 on a file that cannot be read.

    workflows/tools/same_bits.py A.h5 B.h5

Provenance (revision, times, paths) lives in root attributes and is not compared: two builds or two machines
that compute the same state pass."""
import sys

import h5py
import numpy as np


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
        fa, fb = h5py.File(sys.argv[1], "r"), h5py.File(sys.argv[2], "r")
    except OSError as e:
        print(f"same_bits: {e}", file=sys.stderr)
        return 2
    bad, n = [], 0

    def walk(ga, gb, path):
        nonlocal n
        for k in ga:
            p = f"{path}/{k}"
            if k not in gb:
                bad.append(f"missing in {sys.argv[2]}: {p}")
                continue
            if isinstance(ga[k], h5py.Dataset):
                n += 1
                if not same(ga[k][()], gb[k][()]):
                    bad.append(f"differs: {p}")
            else:
                walk(ga[k], gb[k], p)
        for k in gb:
            if k not in ga:
                bad.append(f"missing in {sys.argv[1]}: {path}/{k}")

    walk(fa["pilebed"], fb["pilebed"], "/pilebed")
    for line in bad:
        print(line)
    print(f"{n} datasets compared, {len(bad)} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
