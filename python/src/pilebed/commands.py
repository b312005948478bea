"""Stage command lines, written once for the Python drivers (studies.py, sensitivity.py, calibrate.py) in the
order and spelling of workflows/pipeline.mk's rules; `pipeline()` gives the commands `make -f pipeline.mk`
runs for one bed, and python/tests/test_commands.py holds it equal to make's dry run, so that a driver's stage
and the make rule's cannot drift apart.

    stage("install", build="build", inp="runs/tiny/bed.h5", out="runs/tiny/three/installed.h5",
          scene="workflows/scales/tiny.json", index="runs/tiny/index.sqlite", scale="tiny", threads=1,
          case="three_open", sets=["pile.layout=three"])
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

from .cases import Case, installs

STAGES = ("fit", "deposit", "install", "cure", "load", "biaxial")


def _input_option(name: str) -> str:
    return "--shapes" if name == "deposit" else "--in"


def common(scene: str, index: str, scale: Optional[str], threads: "int | str | None",
           checkpoint_every_s: Optional[float] = None, seed: Optional[int] = None,
           share_cores: Optional[str] = None, record: bool = False) -> List[str]:
    """pipeline.mk's COMMON: --scene, --index (--record), --scale, the threads, the checkpoint cadence, the seed."""
    out = ["--scene", scene, "--record" if record else "--index", index]
    if scale is not None:
        out += ["--scale", scale]
    if share_cores is not None:
        out += ["--share-cores", share_cores]
    elif threads is not None:
        out += ["--threads", str(threads)]
    if checkpoint_every_s is not None:
        out += ["--checkpoint-every-s", f"{checkpoint_every_s:g}"]
    if seed:
        out += ["--set", f"seed={seed}"]
    return out


def stage(name: str, *, build: str, inp: str, out: str, scene: str, index: str, scale: Optional[str],
          threads: "int | str | None" = 1, case: Optional[str] = None, sets: Sequence[str] = (),
          seed: Optional[int] = None, checkpoint_every_s: Optional[float] = None, resume: bool = True,
          share_cores: Optional[str] = None, record: bool = False, extra: Sequence[str] = ()) -> List[str]:
    """One stage's command as the make rule writes it: the program, its input, COMMON, --out, --resume, then
    --case and the --set overrides, then `extra` (a driver's own options: --study, --variant, ...)."""
    if name not in STAGES or name == "fit":
        raise ValueError(f"stage: expected one of {', '.join(STAGES[1:])}, not {name!r}")
    cmd = [os.path.join(build, f"pilebed-{name}"), _input_option(name), inp]
    cmd += common(scene, index, scale, threads, checkpoint_every_s, seed, share_cores, record)
    cmd += ["--out", out] + (["--resume"] if resume else [])
    if case is not None:
        cmd += ["--case", case]
    for s in sets:
        cmd += ["--set", s]
    return cmd + list(extra)


@dataclass(frozen=True)
class Bed:
    """Where pipeline.mk puts one bed: RUNS/SCALE[/seedK]."""
    runs: str
    scale: str
    seed: Optional[int] = None

    @property
    def folder(self) -> str:
        return f"{self.runs}/{self.scale}" + (f"/seed{self.seed}" if self.seed else "")


def pipeline(build: str, bed: Bed, scene: str, cases: Dict[str, Case], threads: int = 1,
             checkpoint_every_s: float = 60, index: Optional[str] = None) -> List[List[str]]:
    """The deposit, install, cure and load commands of pipeline.mk for one bed (THREADS=N), in DAG order: the
    commands a driver runs to make what `make -f workflows/pipeline.mk` makes."""
    r = bed.folder
    index = index or f"{r}/index.sqlite"
    kw = dict(build=build, scene=scene, index=index, scale=bed.scale, threads=threads, seed=bed.seed,
              checkpoint_every_s=checkpoint_every_s)
    out = [stage("deposit", inp=f"{r}/shapes.h5", out=f"{r}/bed.h5", **kw)]  # type: ignore[arg-type]
    for inst, first in installs(cases).items():
        out.append(stage("install", inp=f"{r}/bed.h5", out=f"{r}/{inst}/installed.h5", case=first.name,
                         sets=[f"pile.layout={first.layout}"], **kw))  # type: ignore[arg-type]
    for c in cases.values():
        out.append(stage("cure", inp=f"{r}/{c.install}/installed.h5", out=f"{r}/{c.name}/cured.h5", case=c.name,
                         sets=[f"pile.layout={c.layout}"] + c.cure, **kw))  # type: ignore[arg-type]
    for c in cases.values():
        out.append(stage("load", inp=f"{r}/{c.name}/cured.h5", out=f"{r}/{c.name}/loaded.h5", case=c.name,
                         sets=[f"pile.layout={c.layout}"], **kw))  # type: ignore[arg-type]
    return out


def make(target: Sequence[str] = (), *, scale: Optional[str] = None, build: str = "build", runs: str = "runs",
         threads: "int | str" = 1, seed: Optional[int] = None, scene: Optional[str] = None,
         cases: Optional[str] = None, index: Optional[str] = None, jobs: Optional[int] = None) -> List[str]:
    """The make command that brings pipeline.mk's targets up to date (a driver's base case)."""
    cmd = ["make", "--no-print-directory", "-f", "workflows/pipeline.mk"] + ([f"-j{jobs}"] if jobs else [])
    for k, v in (("SCALE", scale), ("SCENE", scene), ("CASES", cases), ("BUILD", build), ("RUNS", runs),
                 ("THREADS", threads), ("SEED", seed), ("INDEX", index)):
        if v is not None and v != "":
            cmd.append(f"{k}={v}")
    return cmd + list(target)
