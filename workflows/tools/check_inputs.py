#!/usr/bin/env python3
"""The inputs of a pipeline, checked before any stage runs (workflows/pipeline.mk and the Snakefile call it when
they read their variables): the scene file (JSON, every "extends" resolved, only the keys a scene has at its top)
and the case table. Prints the scene's files (the scene, then each base it extends: what a stage's stamp
depends on), one a line; a bad input is one line naming the file, the field and what was expected, exit 2.

usage: check_inputs.py --scene SCENE.json --cases CASES.tsv
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "python", "src"))
from pilebed import cases, scene  # noqa: E402
from pilebed.errors import Error, InputError  # noqa: E402
from pilebed.scripts import fail  # noqa: E402

# The top-level keys of a scene (core/model/scene.cpp, read_top; python/tests/test_scene.py holds them equal).
TOP_KEYS = ["name", "seed", "gravity", "skin", "materials", "chamber", "particles", "deposit", "pile", "cure", "load",
            "numerics", "biaxial", "description"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--cases", required=True)
    a = ap.parse_args()
    try:
        resolved, files = scene.resolve(a.scene)
        unknown = [k for k in resolved if k not in TOP_KEYS]
        if unknown:
            raise InputError(a.scene, unknown[0], "a key a scene has: " + ", ".join(TOP_KEYS) + ' (or "extends")')
        for k in TOP_KEYS:
            if k not in ("name", "seed", "gravity", "skin", "materials", "description") and k in resolved \
                    and not isinstance(resolved[k], dict):
                raise InputError(a.scene, k, "an object of the section's keys", type(resolved[k]).__name__)
        cases.read_cases(a.cases)
    except Error as e:
        fail("pilebed inputs", str(e))
    print("\n".join(files))


if __name__ == "__main__":
    main()
