# pilebed — top-level commands. See README.md.
#   make run    dependencies, build, the demo pipeline
#   make test   dependencies, build, the test suite
#   make test-kill  every stage SIGKILLed at KILLS (20) random moments and resumed (make test runs a few)
#   make test-cluster   the tiny ensemble through Snakemake on a one-node Slurm started here, one job killed
#   make test-sanitize  the test suite built with AddressSanitizer and UndefinedBehaviorSanitizer
#   make bench  speed against the LAMMPS baseline on the shared bench bed
#   make ensemble  N beds (N=5) of one scale (SCALE=demo), the three cases on each, mean and 95% CI
#   make studies   speed against accuracy for every knob (STUDY_SCALE=demo; tiny in a few minutes)
#   make calibrate TARGET_PHI=35 LAYER=bearing   the interparticle friction that gives a target peak friction angle

SHELL      := /bin/bash
BUILD      ?= build
SAN_BUILD  ?= build-sanitize
JOBS       ?= $(shell nproc 2>/dev/null || echo 2)
BENCH_BED  ?= $(firstword $(wildcard ../shared/bench/bed47k.csv) bench/bed47k.csv)
BENCH_STEPS ?= 2000

# The one list of system packages the project needs (Debian 12).
DEB_PACKAGES := build-essential cmake git pkg-config \
  libeigen3-dev libhdf5-dev nlohmann-json3-dev libcli11-dev libgtest-dev \
  libsqlite3-dev sqlite3 libxxhash-dev libboost-dev python3 python3-matplotlib python3-h5py python3-numpy python3-scipy \
  python3-pandas python3-xxhash python3-pytest \
  r-cran-shapes python3-rdata \
  snakemake slurmctld slurmd slurm-client munge

.PHONY: all deps python build test test-kill test-cluster test-sanitize bench run paper ensemble studies calibrate clean
all: build

deps:
	@missing=""; for p in $(DEB_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "deps: installing$$missing"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing; \
	else echo "deps: all $(words $(DEB_PACKAGES)) packages present"; fi

$(BUILD)/CMakeCache.txt:
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release

build: deps $(BUILD)/CMakeCache.txt python
	cmake --build $(BUILD) -j $(JOBS)

# The Python package (python/, `import pilebed`) for notebooks and scripts: a path file in the user's site
# folder pointing at python/src, what an editable install writes, written without pip: Debian's pip refuses
# to install outside a virtual environment (PEP 668), and --break-system-packages would write into the system's
# folders as root; this needs no root, no network, and is undone by deleting the file. The project's own
# scripts and tests do not depend on it: they put python/src first on their path. In a virtual environment
# (python3 -m venv --system-site-packages, for Debian's numpy, h5py, pandas):
#   pip install --no-deps --no-build-isolation -e python/
PY_SITE = $(shell /usr/bin/python3 -c 'import site; print(site.getusersitepackages() if site.ENABLE_USER_SITE else "")' 2>/dev/null)
python:
	@if [ -z "$(PY_SITE)" ]; then echo "python: user site packages disabled; use PYTHONPATH=$(CURDIR)/python/src"; \
	else mkdir -p "$(PY_SITE)" && printf '%s\n' "$(CURDIR)/python/src" > "$(PY_SITE)/pilebed.pth.tmp" && \
	  mv -f "$(PY_SITE)/pilebed.pth.tmp" "$(PY_SITE)/pilebed.pth" && echo "python: import pilebed from $(CURDIR)/python/src"; fi

# Passive OpenMP waiting: on a shared 2-core machine, spinning threads of one
# test starve the others (results do not depend on it; speed does).
test: build
	cd $(BUILD) && OMP_WAIT_POLICY=passive ctest --output-on-failure -j $(JOBS)

# The stage kill test in full (tests/test_stage_kill.cpp): each stage killed at KILLS random moments at
# least, resumed each time, ending in the bits of an uninterrupted run; `make test` runs a few kills.
KILLS ?= 20
test-kill: build
	OMP_WAIT_POLICY=passive PILEBED_KILLS=$(KILLS) $(BUILD)/pilebed_tests --gtest_filter='StageKill.*'
# The workflow on a real Slurm (tests/slurm/cluster_test.sh): munged, slurmctld and slurmd started on this
# machine in a scratch folder, the tiny ensemble (two beds) through Snakemake's --slurm in records mode with
# one stage job SIGKILLed mid-stage and run again, the merged index compared with a local pipeline.mk run
# of the same beds; every daemon stopped on the way out. Runs as root (slurmd).
test-cluster: build
	OMP_WAIT_POLICY=passive tests/slurm/cluster_test.sh $(BUILD)

# The suite again, built with AddressSanitizer and UndefinedBehaviorSanitizer in its own folder: the
# tests run the stage binaries of the folder they were built in, so the tiny workflow runs sanitized
# stages too. Any finding (memory error, leak, undefined behaviour) stops its process with an error and
# fails its test. Not part of `make test`: it takes much longer (README.md).
SAN_ENV := ASAN_OPTIONS=halt_on_error=1:abort_on_error=1:detect_leaks=1 \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1

$(SAN_BUILD)/CMakeCache.txt:
	cmake -S . -B $(SAN_BUILD) -DCMAKE_BUILD_TYPE=RelWithDebInfo -DPILEBED_SANITIZE=ON

# The build runs the test binary too (test discovery), so it gets the same options.
test-sanitize: deps $(SAN_BUILD)/CMakeCache.txt
	$(SAN_ENV) cmake --build $(SAN_BUILD) -j $(JOBS)
	cd $(SAN_BUILD) && $(SAN_ENV) OMP_WAIT_POLICY=passive ctest --output-on-failure -j $(JOBS)

# Discs and clumps on 1 and 2 threads, BENCH_REPEATS runs each (median, min and max), LAMMPS in the same
# command, each of its runs right after pilebed's on as many processes (the ratios: medians of these pairs,
# which share the machine's drift), and the scalar force kernel beside the vector one (the same bits, their
# ratio); a final state that differs between thread counts, repeats or kernels stops it.
BENCH_REPEATS ?= 5
bench: build
	$(BUILD)/pilebed-bench --bed $(BENCH_BED) --steps $(BENCH_STEPS) --threads 1 2 --repeats $(BENCH_REPEATS) --compare-lammps --scalar-too
	$(BUILD)/pilebed-bench --bed $(BENCH_BED) --steps $(BENCH_STEPS) --threads 1 2 --repeats $(BENCH_REPEATS) --compare-lammps --scalar-too --clumps

# The demo pipeline: one bed, three cases, report and figures under runs/demo/. One make job: each stage
# alone, on every core (pipeline.mk's THREADS=auto shares the cores among the stages running).
# A user's own case: SCENE=path/to/my.json (it may "extends": "demo" and change only what differs), CASES=
# path/to/cases.tsv (default workflows/cases.tsv), RUNS= the runs folder; the results go to RUNS/<scene's name>/.
RUNS      ?= runs
RUN_SCALE  = $(if $(filter command line,$(origin SCALE)),$(SCALE),$(if $(SCENE),$(basename $(notdir $(SCENE))),$(1)))
run: build
	$(MAKE) -f workflows/pipeline.mk SCALE=$(call RUN_SCALE,demo) BUILD=$(BUILD) RUNS=$(RUNS)
	@echo "where the time went (pilebed-query costs):"; $(BUILD)/pilebed-query --index $(RUNS)/$(call RUN_SCALE,demo)/index.sqlite costs
	@echo "report: $(RUNS)/$(call RUN_SCALE,demo)/report.md (figures in $(RUNS)/$(call RUN_SCALE,demo)/figures/)"

# The study scale (≈23,500 clumps): 55 minutes on 2 cores (68 before the cores were shared:
# workflows/validation/paper_dag/); resumable. PAPER_JOBS make jobs (the cores, at most 3: the DAG has at
# most three branches at once) share the cores (pipeline.mk's THREADS=auto): the deposition runs alone on
# every core, the branches side by side on one each (on 2 cores two 0.3 m installs took 39.5 s side by side
# against 51.8 s one after the other: workflows/validation/bench/schedule_paper.txt), and the branch left
# last takes the cores the others gave back.
PAPER_JOBS ?= $(shell n=$$(nproc 2>/dev/null || echo 1); [ $$n -gt 3 ] && n=3; echo $$n)
paper: build
	$(MAKE) -f workflows/pipeline.mk -j$(PAPER_JOBS) SCALE=$(call RUN_SCALE,paper) BUILD=$(BUILD) RUNS=$(RUNS)
	@echo "where the time went (pilebed-query costs):"; $(BUILD)/pilebed-query --index $(RUNS)/$(call RUN_SCALE,paper)/index.sqlite costs

# An ensemble: N beds of SCALE from the seeds SEED0 .. SEED0 + N − 1 (each seed keys every random number
# of its bed, so bed k is the same on any machine and thread count; the seed is recorded in the index),
# the three cases on each, all in one index; then mean, spread and 95% confidence intervals over the
# beds (workflows/ensemble.py). The deposition gets every core, the branches two make jobs that share the
# cores (pipeline.mk's THREADS=auto: never more threads than cores). Re-running continues: finished beds are not redone, a killed stage
# resumes from its rolling checkpoint.
N     ?= 5
SCALE ?= $(if $(SCENE),$(basename $(notdir $(SCENE))),demo)
SEED0 ?= 1
ENSEMBLE_RUNS = runs/ensemble
ENSEMBLE_DIR  = $(ENSEMBLE_RUNS)/$(SCALE)
# A bed whose stage stops (a guard, say) does not stop the others: make -k runs what does not depend on
# it, the report counts each quantity over the beds that have it, and the command then fails naming them.
ensemble: build
	@failed=""; for k in $$(seq $(SEED0) $$(( $(SEED0) + $(N) - 1 ))); do \
	  echo "ensemble: bed $$k of seeds $(SEED0)..$$(( $(SEED0) + $(N) - 1 )) ($(SCALE))"; \
	  for target in $(ENSEMBLE_RUNS)/$(SCALE)/seed$$k/bed.h5 loaded; do \
	    jobs=$$([ $$target = loaded ] && echo 2 || echo 1); \
	    $(MAKE) --no-print-directory -k -f workflows/pipeline.mk -j$$jobs SCALE=$(SCALE) SEED=$$k BUILD=$(BUILD) \
	      RUNS=$(ENSEMBLE_RUNS) INDEX=$(ENSEMBLE_DIR)/index.sqlite $$target || { failed="$$failed $$k"; break; }; \
	  done; \
	done; \
	/usr/bin/python3 workflows/ensemble.py --index $(ENSEMBLE_DIR)/index.sqlite --query $(BUILD)/pilebed-query \
	  --scale $(SCALE) --out $(ENSEMBLE_DIR)/ensemble.md || exit $$?; \
	if [ -n "$$failed" ]; then \
	  echo "ensemble: a stage of the beds of seed(s)$$failed stopped (see their logs under $(ENSEMBLE_DIR)/); the report counts the others" >&2; \
	  exit 3; fi

# Speed against accuracy (workflows/studies.py): every knob's variants on one bed of STUDY_SCALE, each
# branched from the deepest checkpoint it shares with the base case, tagged in runs/<scale>/index.sqlite
# (`pilebed-query --index … studies`), then the report runs/<scale>/studies/studies.md with one table and
# one figure per knob and the recommended settings. STUDIES= picks some (default: all); STUDY_CASES= adds
# the row's cases (default: the single open pile); STUDY_RUNS= the runs folder. One stage at a time on
# STUDY_THREADS threads (1: the wall times compare with pilebed-bench's one-core figures). STUDY_SEEDS="1 2 3"
# runs them on each of those beds (runs/<scale>/seed<k>/) and pools them (runs/<scale>/studies_pooled/).
STUDY_SCALE   ?= demo
STUDY_SEEDS   ?=
STUDY_RUNS    ?= runs
STUDY_THREADS ?= 1
STUDIES       ?=
STUDY_CASES   ?= single_open
studies: build
	OMP_WAIT_POLICY=passive /usr/bin/python3 workflows/studies.py --scale $(STUDY_SCALE) --build $(BUILD) \
	  --runs $(STUDY_RUNS) --threads $(STUDY_THREADS) --cases $(STUDY_CASES) $(if $(STUDIES),--studies $(STUDIES)) \
	  $(if $(STUDY_SEEDS),--seeds $(STUDY_SEEDS))

# Calibration for a user's soil (workflows/calibrate.py): the interparticle friction of LAYER (bearing or
# surface) of the bed BED (default: the demo bed) that gives a peak friction angle TARGET_PHI (degrees) in
# virtual biaxial tests at SIGMA3_KPA, within 0.5 degrees; writes CALIBRATED (a scene's "materials" object
# under key materials, with the tries beside it). The study's Table 1 stays the default of demo and paper.
TARGET_PHI ?=
LAYER      ?= bearing
BED        ?= runs/demo/bed.h5
CAL_SCENE  ?= workflows/scales/demo.json
SIGMA3_KPA ?= 375
CALIBRATED ?= runs/calibrated_$(LAYER).json
calibrate: build
	@test -n "$(TARGET_PHI)" || { echo "make calibrate: expected TARGET_PHI=<degrees> (and LAYER=, BED=)" >&2; exit 2; }
	OMP_WAIT_POLICY=passive /usr/bin/python3 workflows/calibrate.py --bed $(BED) --scene $(CAL_SCENE) --layer $(LAYER) \
	  --target-phi $(TARGET_PHI) --sigma3-kpa $(SIGMA3_KPA) --build $(BUILD) --out $(CALIBRATED)

clean:
	rm -rf $(BUILD) $(SAN_BUILD)
