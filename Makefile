# The pipeline as reproducible targets. Stages are small tools in target/release that talk
# through files (the contract between them: docs/pipeline.md); pipelines/*.mk hold the
# rules, this file the settings and the entry points.

VOLUME  ?= sphere5mm9
KERNEL  ?= gauss
QUALITY ?= full
ifneq ($(words $(filter full draft,$(QUALITY))) $(words $(QUALITY)),1 1)
  $(error QUALITY=$(QUALITY): give QUALITY=full (the thesis's settings, the default) or QUALITY=draft (small, for CI))
endif
BIN     := target/release
OUT     := out/$(VOLUME)
PYTHON  := .venv/bin/python

GENERATED_VOLUMES := edge checker stripes colorchecker sphere5mm9
comma := ,
empty :=
space := $(empty) $(empty)

.DEFAULT_GOAL := help
.PHONY: help build run volumes pyramid surface config-a config-b config-c config-d rpnn-model rpnn-model-present test test-slurm bench bench-tile update-golden venv clean

# `make help` prints the `## usage -- what it does` comments written above the targets, in the order
# of the Makefile and then pipelines/*.mk; a `## ` line without ` -- ` continues the one before.
help:
	@awk -F ' -- ' '/^## / { sub(/^## /, ""); if (NF > 1) printf "make %-28s  %s\n", $$1, $$2; else printf "%34s %s\n", "", $$1 }' $(MAKEFILE_LIST)

# `build` brings the tools in target/release up to date. BIN=DIR on the command line runs the tools
# already built in DIR and builds nothing (the tests pass cargo's own), so `make -q` can say whether
# the outputs are up to date.
## build -- the tools (cargo build --release); every target builds them first
## BIN=DIR <target> -- run the tools already built in DIR, build nothing
ifeq ($(origin BIN),command line)
build: ;
else
build:
	cargo build --release --workspace --bins
endif

include pipelines/foundation.mk
include pipelines/configs.mk
include pipelines/models.mk
include pipelines/report.mk
include pipelines/optimize.mk

# The main job on the bundled default: Configs A, B and D of VOLUME and their comparison, ending with
# the comparison table and the picture's path (Config C trains networks for minutes: make config-c).
## run [VOLUME=v] -- build, generate the volumes, Configs A, B, D of v (default sphere5mm9) and their comparison table
run: volumes
	$(MAKE) --no-print-directory compare VOLUME=$(VOLUME) COMPARE_CONFIGS="a b d"
	@cat $(OUT)/compare.md
	@echo "picture: $(OUT)/compare.png (A, B, D side by side); every config: $(OUT)/config-*/appearance.png"

# The independent checks (numpy, scipy) run from a virtual environment; Python is never in the pipeline.
$(PYTHON): tests/python/requirements.txt
	python3 -m venv .venv
	$(PYTHON) -m pip install --quiet --upgrade pip
	$(PYTHON) -m pip install --quiet -r tests/python/requirements.txt
	touch $(PYTHON)

## venv -- .venv with numpy, scipy, flip-evaluator for the independent checks
venv: $(PYTHON)

## test -- all tests (creates .venv with numpy/scipy for the independent checks)
test: $(PYTHON)
	PRINTVOL_PYTHON=$(abspath $(PYTHON)) cargo test --release --workspace

## test-slurm -- the sharded configs on a private single-node SLURM cluster (needs slurm-wlm, munge; part of make test)
test-slurm: $(PYTHON)
	CI=true PRINTVOL_PYTHON=$(abspath $(PYTHON)) cargo test --release --test configs sharded_configs -- --nocapture

## update-golden -- regenerate the golden files on purpose
update-golden:
	UPDATE_GOLDEN=1 cargo test --release --workspace

## bench -- benchmarks: pyramid voxels/s against scipy, the renderer, both networks, the stencil queries
bench: build volumes $(PYTHON)
	$(BIN)/bench-pyramid --volume data/volumes/sphere5mm9.npy --python $(PYTHON)
	$(BIN)/bench-render --volume data/volumes/sphere5mm9.npy
	$(BIN)/bench-repnet 2>/dev/null
	$(BIN)/bench-rpnn 2>/dev/null
	$(MAKE) --no-print-directory surface pyramid VOLUME=sphere5mm9 KERNEL=gauss
	@mkdir -p out/bench
	@bash -c "TIMEFORMAT='query-stencils --source box, all surface voxels of sphere5mm9: %R s wall'; time $(BIN)/query-stencils --source box --volume data/volumes/sphere5mm9.npy --positions out/sphere5mm9/positions.npy --quiet -o out/bench/sphere5mm9-box 2>/dev/null"
	@bash -c "TIMEFORMAT='query-stencils --source gauss, all surface voxels of sphere5mm9: %R s wall'; time $(BIN)/query-stencils --source gauss --volume data/volumes/sphere5mm9.npy --positions out/sphere5mm9/positions.npy --pyramid out/sphere5mm9/pyramid-gauss.npy --quiet -o out/bench/sphere5mm9-gauss 2>/dev/null"
	@rm -f out/bench/sphere5mm9-*

# The scale benchmark (issue 13 item 5): the 25 x 25 x 5 mm tile (590 x 295 x 185 voxels inside its
# border, 33.5 M with it, 0.67 M surface voxels) through the surface voxels and Configs A, B and D at
# QUALITY=draft (D at 16 spp), against sphere5mm9 at the same settings; bench-scale prints each
# stage's time, peak memory per voxel and per surface voxel, and the disk its intermediates take.
TILE ?= 25x25x5
BENCH_CONFIGS ?= a b d
## bench-tile [TILE=25x25x5] [BENCH_CONFIGS="a b d"] -- the scale benchmark: every stage on a print-sized tile against sphere5mm9
bench-tile: build
	$(MAKE) --no-print-directory data/volumes/tile$(TILE).npy BIN=$(BIN)
	$(MAKE) --no-print-directory $(addprefix config-,$(BENCH_CONFIGS)) VOLUME=sphere5mm9 QUALITY=draft BIN=$(BIN)
	$(MAKE) --no-print-directory $(addprefix config-,$(BENCH_CONFIGS)) VOLUME=tile$(TILE) QUALITY=draft BIN=$(BIN)
	$(BIN)/bench-scale --volume data/volumes/tile$(TILE).npy --reference data/volumes/sphere5mm9.npy --configs $(subst $(space),$(comma),$(strip $(BENCH_CONFIGS))) --json out/tile$(TILE)/scale.json

## clean -- remove out/
clean:
	rm -rf out
