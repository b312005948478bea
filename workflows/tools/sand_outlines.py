#!/usr/bin/python3
"""Write the `sand` outlines of the R package `shapes` as a pilebed outline CSV.

The data set (Kent, Dryden & Anderson 2000, from D. Stoyan's images): 49 grain
profiles in 2D, 24 Baltic Sea sand and 25 Caucasian river (Selenchuk) sand,
each as 50 points taken at approximately equal arc length around the outline.
In R it is a list: `x`, an array of 50 x 2 x 49 (landmark, coordinate, grain),
and `group`, a factor of 49 ("sea"/"river"). Units are image pixels; the fit is
scale-invariant, so they are written unchanged.

Output: `grain,x,y` rows, one grain after another in boundary order, the
closing point not repeated; grain ids `sand<k>_<group>` with k = 1..49 the
index in the data set.

Reading needs the `rdata` module (Debian: python3-rdata, which is installed for
the system interpreter, hence the shebang). Exit status 77 (the automake "skip"
code) when the data set or the module is absent, so that tests can skip.
"""
import argparse
import csv
import os
import sys

SKIP = 77


def default_rda():
    """The first sand.rda found in the R library locations a Debian system uses."""
    roots = []
    for var in ("R_LIBS", "R_LIBS_USER", "R_LIBS_SITE"):
        roots += [p for p in os.environ.get(var, "").split(os.pathsep) if p]
    # Debian's R library tree: local installs, packaged r-cran-*, R's own.
    roots += ["/usr/local/lib/R/site-library", "/usr/lib/R/site-library", "/usr/lib/R/library"]
    for root in roots:
        path = os.path.join(os.path.expanduser(root), "shapes", "data", "sand.rda")
        if os.path.isfile(path):
            return path
    return None


def load(path):
    try:
        import rdata
    except ImportError:
        print("sand_outlines: the python module 'rdata' is missing (Debian: python3-rdata)", file=sys.stderr)
        sys.exit(SKIP)
    parsed = rdata.parser.parse_file(path)
    conv = rdata.conversion.convert(parsed)
    if "sand" not in conv:
        raise SystemExit(f"{path}: expected an R object named 'sand', found {sorted(conv)}")
    sand = conv["sand"]
    x = sand["x"]
    groups = [str(g) for g in sand["group"]]
    if x.ndim != 3 or x.shape[1] != 2:
        raise SystemExit(f"{path}: sand$x: expected a k x 2 x n array, got shape {x.shape}")
    k, _, n = x.shape
    if len(groups) != n:
        raise SystemExit(f"{path}: sand$group: expected {n} entries, got {len(groups)}")
    return x, groups


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rda", default=None, help="path to sand.rda (default: search the R libraries)")
    ap.add_argument("-o", "--output", default="-", help="CSV to write (default: stdout)")
    args = ap.parse_args()
    if args.rda is not None and not os.path.isfile(args.rda):
        # A path the user named and mistyped is an error, not a reason to skip.
        raise SystemExit(f"sand_outlines: --rda {args.rda}: no such file")
    path = args.rda or default_rda()
    if path is None:
        print("sand_outlines: data set not found (no shapes/data/sand.rda in the R libraries); "
              "Debian: r-cran-shapes", file=sys.stderr)
        sys.exit(SKIP)
    x, groups = load(path)
    k, _, n = x.shape
    rows = []
    for g in range(n):
        pts = [(float(x[i, 0, g]), float(x[i, 1, g])) for i in range(k)]
        if pts[0] == pts[-1]:
            pts.pop()
        gid = f"sand{g + 1:02d}_{groups[g]}"
        rows += [(gid, px, py) for px, py in pts]
    out = sys.stdout if args.output == "-" else None
    tmp = None
    if out is None:
        # Written beside the target and renamed: a reader never sees half a file.
        tmp = f"{args.output}.tmp{os.getpid()}"  # its own: two makes may convert at once
        out = open(tmp, "w", newline="")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["grain", "x", "y"])
    for gid, px, py in rows:
        w.writerow([gid, repr(px), repr(py)])
    if tmp is not None:
        out.close()
        os.replace(tmp, args.output)
    print(f"sand_outlines: {n} grains x {k} points from {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
