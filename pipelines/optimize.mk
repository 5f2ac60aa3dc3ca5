# Print preparation (docs/optimize.md): the materials under one face of VOLUME chosen so that the
# face shows TARGET, then both prints, optimised and naive, judged by Monte Carlo.
#
# - `make mixtures`: the appearance of 70 homogeneous mixtures (steps of 1/4) on 10 × 10 × 3 mm
#   slabs by Monte Carlo, the naive baseline's lookup and the printer's black and white
#   (data/mixtures/, shipped; about 5 min on 2 cores);
# - `make optimize VOLUME=v TARGET=img.png`: optimize-print into out/<v>/optimize/, mc-render of
#   both prints at the judged voxels (every voxel of the face, or every OPTIMIZE_JUDGE_STRIDE-th
#   per axis for a large face, at OPTIMIZE_JUDGE_SPP), then `optimize-print report`: report.json
#   and optimize.png. OPTIMIZE_OUT=DIR writes elsewhere (for comparing settings).
# - `make optimize-corrected VOLUME=v` (after `make optimize`): a second run aimed at the target
#   less the network's error on the first run's print, its Monte Carlo less its prediction
#   (`--correct-by`, docs/optimize.md §7), into out/<v>/optimize-corrected/, judged the same way
#   by Monte Carlo at seed 1, so that its noise is not the first run's. The naive print is the
#   first run's; its two renders, seeds 0 and 1, give the judge's own noise (judge-noise.json:
#   metrics of one against the other).

MIXTURES ?= data/mixtures/thesis-table-3.1.json
TARGET ?= data/images/astronaut128.png
OPTIMIZE_FACE ?= +z
OPTIMIZE_DEPTH_MM ?= 1.0
# 22 steps of the descent and 6 rounds of refinement fit the 10-minute target on the 2 cores (544 s).
OPTIMIZE_ITERATIONS ?= 22
OPTIMIZE_LEARNING_RATE ?= 0.8
OPTIMIZE_JUDGE_STRIDE ?= 1
OPTIMIZE_STRAIGHT_THROUGH ?= 0
# Rounds of discrete refinement after the descent (optimize-print --refine; docs/optimize.md §3):
# on the tile, 6 rounds (138 s) after 24 steps take its Monte Carlo ΔE2000 from 8.80 to 8.27, after
# 22 steps to 8.26 (docs/optimize.md §6).
OPTIMIZE_REFINE ?= 6
OPTIMIZE_JUDGE_SPP ?= 1024
# The naive baseline's grid: empty for the table's own steps (1/4), or N for the table
# interpolated on steps of 1/N (optimize-print --naive-steps; docs/optimize.md §6).
OPTIMIZE_NAIVE_STEPS ?=
# The appearance model the descent differentiates: m34-prints (m34-cycle2 fine-tuned on prints,
# `make rpnn-model-prints`) fine-tuned once more on the optimiser's own prints of random targets
# (`make rpnn-model-onpolicy`, docs/optimize.md §8): 4.31 ΔE2000 from Monte Carlo on the tile's
# optimised print where m34-prints is 4.75. Configs A-C keep RPNN_MODEL.
OPTIMIZE_MODEL ?= $(RPNN_MODEL_ONPOLICY)
OPTIMIZE_OUT ?= $(OUT)/optimize
OPTIMIZE_CORRECTED_OUT ?= $(OUT)/optimize-corrected

.PHONY: mixtures optimize optimize-corrected

# optimize-print into $(1) with the extra arguments $(2), its log beside the folder.
optimize-print = $(BIN)/optimize-print --volume $(VOLUME_FILE) --target $(TARGET) --faces $(OPTIMIZE_FACE) --depth-mm $(OPTIMIZE_DEPTH_MM) \
  --iterations $(OPTIMIZE_ITERATIONS) --learning-rate $(OPTIMIZE_LEARNING_RATE) --straight-through $(OPTIMIZE_STRAIGHT_THROUGH) --refine $(OPTIMIZE_REFINE) \
  $(if $(OPTIMIZE_NAIVE_STEPS),--naive-steps $(OPTIMIZE_NAIVE_STEPS)) \
  --model $(OPTIMIZE_MODEL) --mixtures $(MIXTURES) --quiet $(2) -o $(1) 2> $(1).log
# Monte Carlo of the print $(2) of the run in $(1) at its judged voxels, with seed $(3).
judge-print = $(BIN)/mc-render --volume $(1)/$(2)_discrete_volume.gz --positions $(1)/judged_positions.npy \
  --spp $(OPTIMIZE_JUDGE_SPP) --seed $(3) --quiet -o $(1)/$(2)_mc.npy

measure-mixtures = $(BIN)/measure-mixtures --steps 4 --slab-mm 10x10x3 --patch-mm 1 --spp 256 --seed 0 --quiet -o $(MIXTURES)

## mixtures -- measure again the appearance of homogeneous material mixtures (naive baseline of make optimize)
mixtures: | build
	$(measure-mixtures)

# The shipped table, made only where it is missing.
$(MIXTURES): | build
	$(measure-mixtures)

## optimize VOLUME=v [TARGET=img.png] -- optimise v's +z face to show TARGET, judge optimised and naive prints by Monte Carlo
optimize: $(VOLUME_FILE) $(MIXTURES) | build
	@mkdir -p $(dir $(OPTIMIZE_OUT))
	$(call optimize-print,$(OPTIMIZE_OUT),--judge-stride $(OPTIMIZE_JUDGE_STRIDE))
	$(call judge-print,$(OPTIMIZE_OUT),optimized,0)
	$(call judge-print,$(OPTIMIZE_OUT),naive,0)
	$(BIN)/optimize-print report --dir $(OPTIMIZE_OUT) --quiet
	@cat $(OPTIMIZE_OUT)/report.json; echo; echo "picture: $(OPTIMIZE_OUT)/optimize.png"

## optimize-corrected VOLUME=v -- after make optimize: a second run aimed by the first's Monte Carlo, judged the same way
optimize-corrected: $(VOLUME_FILE) $(MIXTURES) | build
	@test -f $(OPTIMIZE_OUT)/optimized_mc.npy || { echo "make optimize-corrected: $(OPTIMIZE_OUT)/optimized_mc.npy is missing: run make optimize VOLUME=$(VOLUME) first" >&2; exit 1; }
	@mkdir -p $(dir $(OPTIMIZE_CORRECTED_OUT))
	$(call optimize-print,$(OPTIMIZE_CORRECTED_OUT),--correct-by $(OPTIMIZE_OUT))
	$(call judge-print,$(OPTIMIZE_CORRECTED_OUT),optimized,1)
	$(call judge-print,$(OPTIMIZE_CORRECTED_OUT),naive,1)
	$(BIN)/metrics --reference $(OPTIMIZE_OUT)/naive_mc.npy --prediction $(OPTIMIZE_CORRECTED_OUT)/naive_mc.npy \
	  --quiet --json $(OPTIMIZE_CORRECTED_OUT)/judge-noise.json
	$(BIN)/optimize-print report --dir $(OPTIMIZE_CORRECTED_OUT) --quiet
	@cat $(OPTIMIZE_CORRECTED_OUT)/report.json; echo; echo "picture: $(OPTIMIZE_CORRECTED_OUT)/optimize.png"
