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

MIXTURES ?= data/mixtures/thesis-table-3.1.json
TARGET ?= data/images/astronaut128.png
OPTIMIZE_FACE ?= +z
OPTIMIZE_DEPTH_MM ?= 1.0
OPTIMIZE_ITERATIONS ?= 24
OPTIMIZE_LEARNING_RATE ?= 0.8
OPTIMIZE_JUDGE_STRIDE ?= 1
OPTIMIZE_STRAIGHT_THROUGH ?= 0
OPTIMIZE_JUDGE_SPP ?= 1024
OPTIMIZE_OUT ?= $(OUT)/optimize

.PHONY: mixtures optimize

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
	$(BIN)/optimize-print --volume $(VOLUME_FILE) --target $(TARGET) --faces $(OPTIMIZE_FACE) --depth-mm $(OPTIMIZE_DEPTH_MM) \
	  --iterations $(OPTIMIZE_ITERATIONS) --learning-rate $(OPTIMIZE_LEARNING_RATE) --straight-through $(OPTIMIZE_STRAIGHT_THROUGH) --judge-stride $(OPTIMIZE_JUDGE_STRIDE) \
	  --model $(RPNN_MODEL) --mixtures $(MIXTURES) --quiet -o $(OPTIMIZE_OUT) 2> $(OPTIMIZE_OUT).log
	for print in optimized naive; do \
	  $(BIN)/mc-render --volume $(OPTIMIZE_OUT)/$${print}_discrete_volume.gz --positions $(OPTIMIZE_OUT)/judged_positions.npy \
	    --spp $(OPTIMIZE_JUDGE_SPP) --quiet -o $(OPTIMIZE_OUT)/$${print}_mc.npy || exit 1; \
	done
	$(BIN)/optimize-print report --dir $(OPTIMIZE_OUT) --quiet
	@cat $(OPTIMIZE_OUT)/report.json; echo; echo "picture: $(OPTIMIZE_OUT)/optimize.png"
