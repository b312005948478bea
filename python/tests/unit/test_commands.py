"""The Python drivers' stage commands (pilebed.commands) are the make rules' (workflows/pipeline.mk): the dry run
of make for one bed against pilebed.commands.pipeline(), command by command."""
import os
import shutil
import subprocess

import pytest

from paths import ROOT
from pilebed import cases, commands


def make_dry_run(extra):
    r = subprocess.run(["make", "-n", "--no-print-directory", "-f", "workflows/pipeline.mk"] + extra, cwd=ROOT,
                       capture_output=True, text=True, env={**os.environ, "MAKEFLAGS": ""})
    assert r.returncode == 0, r.stderr
    return r.stdout


def stage_lines(text, build):
    out = []
    for line in text.splitlines():
        line = " ".join(line.split())  # make leaves two spaces where a variable was empty
        line = line.replace("--threads $(workflows/tools/threads.sh 1)", "--threads 1")
        if line.startswith(f"{build}/pilebed-") and not line.startswith((f"{build}/pilebed-fit", f"{build}/pilebed-biaxial")):
            out.append(line)
    return out


@pytest.mark.parametrize("seed", [None, 2])
def test_the_drivers_stage_commands_are_the_make_rules(tmp_path, seed):
    build, runs = "BUILD_DIR", str(tmp_path / "runs")
    mk = stage_lines(make_dry_run(["SCALE=tiny", "THREADS=1", "CKPT_S=7", f"BUILD={build}", f"RUNS={runs}"] +
                                  ([f"SEED={seed}"] if seed else [])), build)
    py = [" ".join(c) for c in commands.pipeline(build, commands.Bed(runs, "tiny", seed), "workflows/scales/tiny.json",
                                                  cases.read_cases(), threads=1, checkpoint_every_s=7)]
    assert len(mk) == 9, mk  # deposit, two installs, three cures, three loads
    assert sorted(py) == sorted(mk)


def test_a_stage_command_changed_alone_is_caught(tmp_path):
    build, runs = "BUILD_DIR", str(tmp_path / "runs")
    mk = stage_lines(make_dry_run(["SCALE=tiny", "THREADS=1", f"BUILD={build}", f"RUNS={runs}"]), build)
    py = commands.pipeline(build, commands.Bed(runs, "tiny"), "workflows/scales/tiny.json", cases.read_cases())
    py[1] = py[1][:-1] + ["pile.layout=three"]  # an install of the wrong layout
    assert sorted(" ".join(c) for c in py) != sorted(mk)


def test_a_user_scene_and_case_table_reach_every_command(tmp_path):
    scene = tmp_path / "wide.json"
    scene.write_text('{"extends": "tiny", "pile": {"gap": 0.3}}')
    table = tmp_path / "cases.tsv"
    table.write_text("case\tinstall\tlayout\tcure\nsingle_open\tsingle_open\tsingle\t-\nrow5\trow5\trow5\t-\n")
    build, runs = "BUILD_DIR", str(tmp_path / "runs")
    mk = stage_lines(make_dry_run([f"SCENE={scene}", f"CASES={table}", "THREADS=1", f"BUILD={build}", f"RUNS={runs}"]), build)
    py = [" ".join(c) for c in commands.pipeline(build, commands.Bed(runs, "wide"), str(scene),
                                                  cases.read_cases(str(table)), threads=1)]
    assert sorted(py) == sorted(mk)
    assert all(f"--scene {scene} " in c and "--scale wide " in c for c in mk)
    assert any(c.endswith("--case row5 --set pile.layout=row5") and "/row5/loaded.h5" in c for c in mk)


@pytest.mark.skipif(shutil.which("snakemake") is None, reason="snakemake missing")
def test_the_snakefile_runs_a_user_scene_as_make_does(tmp_path):
    """The Snakefile's --config scene= cases= runs= gives make's SCENE= CASES= RUNS= commands (the stamps need
    only files to digest: an empty stand-in for each program)."""
    build = tmp_path / "build"
    build.mkdir()
    for s in ("fit", "deposit", "install", "cure", "load", "biaxial", "query", "merge"):
        (build / f"pilebed-{s}").write_text("")
    scene = tmp_path / "wide.json"
    scene.write_text('{"extends": "tiny", "pile": {"diameter": 0.6, "gap": 0.3}}')
    table = tmp_path / "cases.tsv"
    table.write_text("case\tinstall\tlayout\tcure\nsingle_open\tsingle_open\tsingle\t-\nthree_closed\tthree\tthree\tcure.plug=frozen\n")
    runs = tmp_path / "runs"
    mk = stage_lines(make_dry_run([f"SCENE={scene}", f"CASES={table}", "THREADS=1", "CKPT_S=60", f"BUILD={build}",
                                   f"RUNS={runs}"]), str(build))
    r = subprocess.run(["snakemake", "-n", "-p", "--nolock", "-j1", "--snakefile", "workflows/Snakefile", "--config",
                        f"scene={scene}", f"cases={table}", f"build={build}", f"runs={runs}", "ckpt_s=60"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    smk = stage_lines(r.stdout, str(build))
    assert len(mk) == 7 and sorted(smk) == sorted(mk)  # deposit, two installs, two cures, two loads
