"""One user's case, run once for these tests: a scene in a folder outside the repository that extends the tiny
scale with another pile diameter and gap, with its own case table (the single open pile and the open row), made
end to end by workflows/pipeline.mk (SCENE=, CASES=, RUNS=)."""
import os
import subprocess
import sys
import time

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from paths import BUILD, ROOT  # noqa: E402

SCENE = {"extends": "tiny", "description": "a user's case: the tiny bed, a 0.6 m pipe and 0.3 m gaps",
         "pile": {"diameter": 0.6, "gap": 0.3}}
CASES = "case\tinstall\tlayout\tcure\nsingle_open\tsingle_open\tsingle\t-\nthree_open\tthree\tthree\t-\n"


@pytest.fixture(scope="session")
def user_run(tmp_path_factory):
    if not os.path.exists(os.path.join(BUILD, "pilebed-load")):
        pytest.skip(f"the stages are not built in {BUILD}")
    import json
    d = tmp_path_factory.mktemp("my_piles")
    (d / "wide.json").write_text(json.dumps(SCENE, indent=1))
    (d / "cases.tsv").write_text(CASES)
    runs = d / "runs"
    t0 = time.monotonic()
    cmd = ["make", "--no-print-directory", "-C", ROOT, "-f", "workflows/pipeline.mk", f"SCENE={d / 'wide.json'}",
           f"CASES={d / 'cases.tsv'}", f"RUNS={runs}", f"BUILD={BUILD}", "THREADS=1", "OUTLINES=generated"]
    r = subprocess.run(cmd, cwd=str(d), capture_output=True, text=True,
                       env={**os.environ, "MAKEFLAGS": "", "OMP_WAIT_POLICY": "passive"})
    (d / "make.log").write_text(r.stdout + r.stderr)
    assert r.returncode == 0, f"{' '.join(cmd)} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return {"folder": d, "runs": runs, "bed": runs / "wide", "seconds": time.monotonic() - t0, "command": cmd}
