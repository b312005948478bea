# The study's DAG as make rules: outlines → shapes → bed → {single, three} installed →
# cured {open, frozen plug} → loaded → index → report and figures.
#
#   make -f workflows/pipeline.mk SCALE=demo            (what `make run` does)
#   make -f workflows/pipeline.mk SCALE=paper -j2       (the study scale, what `make paper` runs: the deposition
#                                                        alone on every core, then the branches side by side,
#                                                        the stages sharing the cores)
#   make -f workflows/pipeline.mk SCALE=demo SEED=2     (another bed: runs/demo/seed2/)
#   make -f workflows/pipeline.mk SCENE=../piles/wide.json CASES=../piles/cases.tsv RUNS=../piles/runs
#                                                       (a user's own scene and cases, outside the repository: the
#                                                        scale is the scene file's name, here ../piles/runs/wide/)
#
# A user's scene may begin with "extends": "paper" (a base scale of workflows/scales/, or a path relative to the
# scene's folder) and give only what changes (results_schema/scene.md). The scene and the case table are checked
# before any stage runs (workflows/tools/check_inputs.py): a bad one stops make naming the file and the field.
#
# Grain shapes: OUTLINES=sand (default) fits the 49 real sand outlines of R's `shapes` package, as
# the study fitted 50 real Toyoura grains; OUTLINES=generated fits 50 outlines of the built-in
# generator instead.
#
# Re-running redoes only what changed: every output depends on a stamp file holding its
# command line and the digests of the scene file and the program, rewritten only when
# they change (so file times alone never trigger work, and a changed option always does).
# Every stage runs with --resume: after a kill, make starts the interrupted stage again
# and it continues from its newest rolling checkpoint.

SHELL   := /bin/bash
# SCENE= a scene file anywhere (default workflows/scales/$(SCALE).json); SCALE then defaults to its file name.
SCENE   ?=
ifeq ($(origin SCALE),undefined)
SCALE   := $(if $(SCENE),$(basename $(notdir $(SCENE))),demo)
endif
BUILD   ?= build
RUNS    ?= runs
# Never more threads at work than cores, and no core idle while a stage could use it. THREADS=auto (the
# default): the stages share the machine's cores through a pool folder (--share-cores $(CORE_POOL)): each
# takes cores / stages running, recounted every few seconds, so the deposition, alone, runs on every core,
# two branches side by side take one each, and a branch left alone takes the cores the others gave back
# (core/base/core_share.hpp). THREADS=N: N threads for every stage, refused before any stage runs when the
# make jobs × N exceed the cores (workflows/tools/threads.sh, evaluated in the recipes, where make passes
# its -j). OpenMP's default waiting (a waiting thread spins a few milliseconds, then sleeps): the threads of
# one stage meet several times a step, and a thread the share has dropped sleeps instead of spinning on a
# core another stage needs.
THREADS ?= auto
CORE_POOL ?= $(RUNS)/.cores
ifeq ($(THREADS),auto)
THREADS_OPT := --share-cores $(CORE_POOL)
else
THREADS_OPT = --threads $$(workflows/tools/threads.sh $(THREADS))
endif
PYTHON  ?= /usr/bin/python3
CKPT_S  ?= 60
SEED    ?=
OUTLINES ?= sand
R       := $(RUNS)/$(SCALE)$(if $(SEED),/seed$(SEED))
override SCENE := $(if $(SCENE),$(SCENE),workflows/scales/$(SCALE).json)
# A scene's "extends": "<scale>" names a scale of this checkout, for the check below and for the stages alike.
export PILEBED_SCALES ?= $(CURDIR)/workflows/scales
INDEX   ?= $(R)/index.sqlite
B       := $(BUILD)

COMMON := --scene $(SCENE) --index $(INDEX) --scale $(SCALE) $(THREADS_OPT) --checkpoint-every-s $(CKPT_S) \
          $(if $(SEED),--set seed=$(SEED))

SAND_CSV := $(RUNS)/outlines/sand.csv
ifeq ($(OUTLINES),sand)
FIT_IN := --outlines $(SAND_CSV)
FIT_DEP := $(SAND_CSV)
else ifeq ($(OUTLINES),generated)
FIT_IN := --generate 50
FIT_DEP :=
else
$(error OUTLINES must be sand or generated, not '$(OUTLINES)')
endif
FIT_CMD      = $(B)/pilebed-fit $(FIT_IN) --index $(INDEX) $(THREADS_OPT) --out $@
DEPOSIT_CMD  = $(B)/pilebed-deposit --shapes $(R)/shapes.h5 $(COMMON) --out $@ --resume
INSTALL_CMD  = $(B)/pilebed-install --in $(R)/bed.h5 $(COMMON) --out $@ --resume
CURE_CMD     = $(B)/pilebed-cure --in $< $(COMMON) --out $@ --resume
LOAD_CMD     = $(B)/pilebed-load --in $< $(COMMON) --out $@ --resume
BIAXIAL_CMD  = $(B)/pilebed-biaxial --in $(R)/bed.h5 $(COMMON) --out $@ --resume

.PHONY: all report loaded stamps clean FORCE
all: report
report: $(R)/report.md

# A stamp: the command and the digests it must be redone for. $(1): the command text,
# $(2): the program. When it changes, the stage's rolling checkpoints are stale: removed.
# The thread count and the checkpoint cadence are left out: results do not depend on them (the same
# bits on any thread count, resumed or not), so a bed deposited on two threads serves branches run on one.
UNSTAMPED = $(subst $(THREADS_OPT),,$(subst --checkpoint-every-s $(CKPT_S),,$(1)))
define stamp
@$(if $(filter auto,$(THREADS)),true,workflows/tools/threads.sh $(THREADS) >/dev/null)
@mkdir -p $(@D) $(dir $(INDEX))
@{ printf '%s\n' '$(call UNSTAMPED,$(1))'; sha256sum $(SCENE_FILES) $(2) | cut -c1-64; } > $@.tmp
@if cmp -s $@.tmp $@; then rm -f $@.tmp; else mv -f $@.tmp $@; rm -f $(@D)/$(basename $(@F)).partial.h5 $(@D)/$(basename $(@F)).*.partial.h5; fi
endef

$(R)/shapes.stamp: FORCE ; $(call stamp,$(FIT_CMD),$(B)/pilebed-fit)
$(R)/shapes.h5: $(R)/shapes.stamp $(FIT_DEP)
	$(FIT_CMD)

# The 49 sand outlines (Debian: r-cran-shapes, read with python3-rdata), shared by every scale; the
# converter writes its output atomically (as in workflows/outlines.mk, which fits them on their own).
$(SAND_CSV): workflows/tools/sand_outlines.py
	@mkdir -p $(@D)
	$(PYTHON) workflows/tools/sand_outlines.py -o $@


$(R)/bed.stamp: FORCE ; $(call stamp,$(DEPOSIT_CMD),$(B)/pilebed-deposit)
$(R)/bed.h5: $(R)/shapes.h5 $(R)/bed.stamp
	$(DEPOSIT_CMD)

# The branches: one row per case in workflows/cases.tsv (read by workflows/Snakefile too). Each case is
# cured and loaded in its own folder from the installation it names; cases naming the same installation
# share it, and it runs as the first of them (the open row's installation serves the closed row too).
CASE_TABLE := $(if $(CASES),$(CASES),workflows/cases.tsv)
# The scene (every "extends" resolved) and the case table checked, once, before any rule: the scene's files
# (it and its bases) are what the stamps digest.
INPUTS_CHECKED := $(shell $(PYTHON) workflows/tools/check_inputs.py --scene '$(SCENE)' --cases '$(CASE_TABLE)' 2>&1 || echo FAILED)
$(if $(filter FAILED,$(lastword $(INPUTS_CHECKED))),$(error $(filter-out FAILED,$(INPUTS_CHECKED))))
SCENE_FILES := $(INPUTS_CHECKED)
# Column $(2) of case $(1), or of every case in table order when $(1) is empty (comments and the header
# line left out).
case_field = $(strip $(shell awk -F'\t' '/^\#/ || $$1 == "case" || NF == 0 { next } "$(1)" == "" || $$1 == "$(1)" { print $$$(2) }' $(CASE_TABLE)))
uniq = $(if $(1),$(firstword $(1)) $(call uniq,$(filter-out $(firstword $(1)),$(1))))
CASE_NAMES := $(call case_field,,1)
$(if $(CASE_NAMES),,$(error $(CASE_TABLE): expected at least one case row (case, install, layout, cure)))
$(foreach c,$(CASE_NAMES),$(eval CASE_INSTALL_$(c) := $(call case_field,$(c),2))$(eval CASE_LAYOUT_$(c) := $(call case_field,$(c),3))\
  $(eval CASE_CURE_$(c) := $(filter-out -,$(call case_field,$(c),4))))
$(foreach c,$(CASE_NAMES),$(if $(and $(CASE_INSTALL_$(c)),$(CASE_LAYOUT_$(c))),,$(error $(CASE_TABLE): case $(c): expected install and layout columns)))
INSTALLS := $(call uniq,$(foreach c,$(CASE_NAMES),$(CASE_INSTALL_$(c))))
$(foreach i,$(INSTALLS),$(eval INSTALL_CASE_$(i) := $(firstword $(foreach c,$(CASE_NAMES),$(if $(filter $(i),$(CASE_INSTALL_$(c))),$(c))))))
$(foreach c,$(CASE_NAMES),$(if $(filter $(CASE_LAYOUT_$(c)),$(CASE_LAYOUT_$(INSTALL_CASE_$(CASE_INSTALL_$(c))))),,\
  $(error $(CASE_TABLE): case $(c): expected layout $(CASE_LAYOUT_$(INSTALL_CASE_$(CASE_INSTALL_$(c)))), the layout of installation $(CASE_INSTALL_$(c)))))

# Installation: the single pile, and the three-pile row that both row cases share.
define install_rule
$(R)/$(1)/installed.stamp: FORCE ; $$(call stamp,$$(INSTALL_CMD) --case $(INSTALL_CASE_$(1)) --set pile.layout=$(CASE_LAYOUT_$(INSTALL_CASE_$(1))),$$(B)/pilebed-install)
$(R)/$(1)/installed.h5: $(R)/bed.h5 $(R)/$(1)/installed.stamp
	$$(INSTALL_CMD) --case $(INSTALL_CASE_$(1)) --set pile.layout=$(CASE_LAYOUT_$(INSTALL_CASE_$(1)))
endef
$(foreach i,$(INSTALLS),$(eval $(call install_rule,$(i))))

# Curing: open ends, or the case's overrides (the frozen plug: closed end) on its installation. A case
# whose folder is not its installation's makes its own.
define cure_rule
$(R)/$(1)/cured.stamp: FORCE ; $$(call stamp,$$(CURE_CMD) --case $(1) --set pile.layout=$(CASE_LAYOUT_$(1))$(if $(CASE_CURE_$(1)), $(patsubst %,--set %,$(CASE_CURE_$(1)))),$$(B)/pilebed-cure)
$(R)/$(1)/cured.h5: $(R)/$(CASE_INSTALL_$(1))/installed.h5 $(R)/$(1)/cured.stamp
	$(if $(filter-out $(1),$(CASE_INSTALL_$(1))),@mkdir -p $$(@D))
	$$(CURE_CMD) --case $(1) --set pile.layout=$(CASE_LAYOUT_$(1))$(if $(CASE_CURE_$(1)), $(patsubst %,--set %,$(CASE_CURE_$(1))))
endef
$(foreach c,$(CASE_NAMES),$(eval $(call cure_rule,$(c))))

# Loading: every case pushed a further 0.1 D; capacities go to the index.
define load_rule
$(R)/$(1)/loaded.stamp: FORCE ; $$(call stamp,$$(LOAD_CMD) --case $(1) --set pile.layout=$(CASE_LAYOUT_$(1)),$$(B)/pilebed-load)
$(R)/$(1)/loaded.h5: $(R)/$(1)/cured.h5 $(R)/$(1)/loaded.stamp
	$$(LOAD_CMD) --case $(1) --set pile.layout=$(CASE_LAYOUT_$(1))
endef
$(foreach c,$(CASE_NAMES),$(eval $(call load_rule,$(c))))

# The soil measured: a virtual biaxial test of each layer of workflows/soil.tsv at each of its confining
# stresses, on the bed the piles meet (pilebed-biaxial; soil/<layer>_<sigma3>kPa.h5).
SOIL_TABLE := workflows/soil.tsv
SOIL_TESTS := $(shell awk -F'\t' '/^\#/ || $$1 == "scale" || NF == 0 { next } $$1 == "$(SCALE)" { n = split($$5, s, " "); \
  for (i = 1; i <= n; ++i) print $$2 "_" s[i] "kPa" }' $(SOIL_TABLE))
soil_field = $(strip $(shell awk -F'\t' '/^\#/ || $$1 == "scale" || NF == 0 { next } $$1 == "$(SCALE)" && $$2 == "$(1)" { print $$$(2) }' $(SOIL_TABLE)))
soil_layer = $(firstword $(subst _, ,$(1)))
soil_kpa = $(patsubst %kPa,%,$(lastword $(subst _, ,$(1))))
SOIL_SET = --set biaxial.layer=$(call soil_layer,$(1)) --set biaxial.width_grains=$(call soil_field,$(call soil_layer,$(1)),3) \
  --set biaxial.height_grains=$(call soil_field,$(call soil_layer,$(1)),4) --set biaxial.sigma3=$(call soil_kpa,$(1))e3
define soil_rule
$(R)/soil/$(1).stamp: FORCE ; $$(call stamp,$$(BIAXIAL_CMD) $(call SOIL_SET,$(1)),$$(B)/pilebed-biaxial)
$(R)/soil/$(1).h5: $(R)/bed.h5 $(R)/soil/$(1).stamp
	$$(BIAXIAL_CMD) $(call SOIL_SET,$(1))
endef
$(foreach t,$(SOIL_TESTS),$(eval $(call soil_rule,$(t))))
SOIL := $(foreach t,$(SOIL_TESTS),$(R)/soil/$(t).h5)
.PHONY: soil
soil: $(SOIL)

LOADED := $(foreach c,$(CASE_NAMES),$(R)/$(c)/loaded.h5)
# The cases loaded, without the per-bed report (what an ensemble of beds in one index needs).
loaded: $(LOADED)
# Every stamp, brought up to date without running a stage: workflows/Snakefile has make write its stamps,
# so that both tools keep one definition of them and can share a runs folder.
STAMPS := $(R)/shapes.stamp $(R)/bed.stamp $(foreach i,$(INSTALLS),$(R)/$(i)/installed.stamp) \
          $(foreach c,$(CASE_NAMES),$(R)/$(c)/cured.stamp $(R)/$(c)/loaded.stamp) $(foreach t,$(SOIL_TESTS),$(R)/soil/$(t).stamp)
stamps: $(STAMPS)

# The report: Table 2 beside the study's, ratios, energy errors, wall times, figures.
$(R)/report.md: $(LOADED) $(SOIL) workflows/report.py workflows/figures/figures.py $(wildcard python/src/pilebed/*.py)
	$(PYTHON) workflows/report.py --runs $(R) --index $(INDEX) --cases $(CASE_TABLE) --query $(B)/pilebed-query --out $@

# What interrupted stages left beside their outputs, never a result nor a rolling checkpoint (a stage
# resumes from those): `.<name>.finishing` (killed between its renames) and `.<name>.lock` (its holder
# killed: the next run takes such a lock over anyway). Each is removed only under the output's lock, as
# a stage takes it (flock, then the file removed while held), so a stage running now keeps its own; the
# next run of an output removes a `.finishing` it finds too.
clean:
	@find $(R) -name '.*.finishing' -prune -print 2>/dev/null | while read -r f; do \
	  flock -n "$${f%.finishing}.lock" rm -rf "$$f" "$${f%.finishing}.lock" && echo "removed $$f"; done; true
	@find $(R) -name '.*.lock' -type f 2>/dev/null | while read -r f; do \
	  flock -n "$$f" rm -f "$$f" && echo "removed $$f"; done; true

FORCE:
