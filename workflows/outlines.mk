# Grain outlines and their two-disc templates (SPEC §1, the fit stage).
#
#   make -f workflows/outlines.mk BUILD=build RUNS=runs/demo sand-shapes
#       the 49 `sand` outlines of R's `shapes` package (Debian: r-cran-shapes, read with python3-rdata)
#       -> $(RUNS)/outlines/sand.csv -> $(RUNS)/outlines/shapes_sand.h5 (+ .txt: the per-grain table)
#   make -f workflows/outlines.mk BUILD=build RUNS=runs/demo generated-shapes
#       $(GENERATE) outlines of the built-in generator -> $(RUNS)/outlines/shapes_generated.h5
#
# Run from the repository root. Meant to be usable on its own and to be included by a pipeline
# makefile, so it sets no SHELL, no .SHELLFLAGS and no default goal of its own beyond `sand-shapes`
# when it is the only file.

BUILD    ?= build
RUNS     ?= runs/demo
# The system interpreter: python3-rdata is a Debian package, installed for /usr/bin/python3 only.
PYTHON   ?= /usr/bin/python3
# sand.rda to convert; empty: the converter searches the R library folders.
SAND_RDA ?=
FIT      ?= $(BUILD)/pilebed-fit
GENERATE ?= 50
FIT_SEED ?= 1
# Optional: an SQLite index to record the fit runs in, and an OpenMP thread count (results do not
# depend on it).
INDEX    ?=
THREADS  ?=

OUTLINES_DIR := $(RUNS)/outlines
SAND_CSV     := $(OUTLINES_DIR)/sand.csv
SAND_SHAPES  := $(OUTLINES_DIR)/shapes_sand.h5
GEN_SHAPES   := $(OUTLINES_DIR)/shapes_generated.h5

FIT_FLAGS := --seed $(FIT_SEED) $(if $(INDEX),--index $(INDEX)) $(if $(THREADS),--threads $(THREADS))

.PHONY: sand-shapes generated-shapes sand-csv fit-binary

sand-shapes: $(SAND_SHAPES)
generated-shapes: $(GEN_SHAPES)
sand-csv: $(SAND_CSV)

# The converter exits 77 when the data set or the python module is missing; say what to install.
$(SAND_CSV): workflows/tools/sand_outlines.py
	@mkdir -p $(@D)
	@$(PYTHON) workflows/tools/sand_outlines.py $(if $(SAND_RDA),--rda $(SAND_RDA)) -o $@; rc=$$?; \
	if [ $$rc = 77 ]; then \
	  echo "outlines.mk: the sand data set needs the Debian packages r-cran-shapes and python3-rdata (make deps)" >&2; \
	fi; exit $$rc

# The per-grain table goes to stdout and beside the file. pilebed-fit writes the .h5 atomically, so
# a failed fit leaves no target behind; the table of a failed run is removed so that it is not
# mistaken for a result.
$(SAND_SHAPES): $(SAND_CSV) $(FIT)
	$(FIT) --outlines $(SAND_CSV) --out $@ $(FIT_FLAGS) > $(basename $@).txt || { rm -f $(basename $@).txt; exit 1; }
	@cat $(basename $@).txt

$(GEN_SHAPES): $(FIT)
	@mkdir -p $(@D)
	$(FIT) --generate $(GENERATE) --out $@ $(FIT_FLAGS) > $(basename $@).txt || { rm -f $(basename $@).txt; exit 1; }
	@cat $(basename $@).txt

# The stage binary, built (or brought up to date) through CMake when this file is used on its own;
# `make build` at the top level does the same for every stage. The recipe runs every time, and make
# re-reads the binary's time stamp afterwards, so the shapes are refitted only when the binary changed.
fit-binary: $(FIT)
$(FIT): outlines-mk-force
	@test -f $(BUILD)/CMakeCache.txt || cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release
	@cmake --build $(BUILD) --target pilebed-fit

.PHONY: outlines-mk-force
outlines-mk-force:
