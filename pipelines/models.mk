# The appearance models: the shipped m34 and its fine-tuned variants (thesis §5.4, §6: the RPNN is
# sensitive to small input errors, so tune it on the inputs Configs B and C give it).
#
# - `make rpnn-model`: training data from make-training-set (never the five test volumes), box
#   stencils (Config A's), m34 trained with MSE and Adam from the reference initialisation;
# - `make rpnn-model-gauss`: m34 fine-tuned on the same voxels' Gaussian stencils (Config B's);
# - `make rpnn-model-repnet`: m34 fine-tuned on representation-network stencils (Config C's): a
#   representation of the kind Config C uses (REPRESENTATION, configs.mk) per training volume
#   (`training-repnets`): the grid with Config C's settings (one model for the three channels,
#   REPNET_TRAINING_SAMPLES_grid samples), or the MLP's Table 5.6 networks, one per channel
#   (REPNET_TRAINING_SAMPLES_mlp samples each, about 15 s at 19–20 k samples/s on 2 cores); budgets
#   in samples, so reproducible; queried at the same voxels;
# - `make rpnn-heldout`: every model's error on a second training set (another seed: volumes no
#   model saw), against its Monte Carlo ground truth (eval-rpnn).

RPNN_TRAINING := out/training
# m34's first cycle from the reference initialisation; the second cycle starts from it, and the
# fine-tuned variants (relative loss: the default RPNN_MODEL of configs.mk; Gaussian and
# representation-network stencils; prints) start from the second.
RPNN_MODEL_CYCLE1 := data/models/m34
RPNN_HELDOUT := out/heldout
TRAINING_REPNETS := out/training-repnets-$(REPRESENTATION)
REPNET_TRAINING_SAMPLES_grid ?= $(REPNET_SAMPLES_grid_full)
REPNET_TRAINING_SAMPLES_mlp ?= 300000
FINETUNE_EPOCHS ?= 3
# A tenth of the training rate: Adam starts with empty moments, and at 1e-3 its first steps move
# every weight by about the rate, which undid m34 (training RMSE 0.05 -> 0.15 in the first epoch).
FINETUNE_LR ?= 1e-4

# The training set: RPNN_PARTS parts of RPNN_PART_VOLUMES volumes (one seed, disjoint index ranges,
# so `make -j` makes them in parallel and a part that exists is never made again), each volume with
# up to RPNN_SAMPLES_PER_VOLUME surface voxels at RPNN_SPP samples per voxel and channel: 320
# volumes, about 1.5 M (voxel, channel) samples. Monte Carlo costs far less than training per
# sample here (README, "the training set"), so the set takes many voxels and many samples each.
RPNN_PARTS ?= 8
RPNN_PART_VOLUMES ?= 40
RPNN_SAMPLES_PER_VOLUME ?= 1600
RPNN_SPP ?= 128
RPNN_EPOCHS ?= 16
# The loss that won the study (make rpnn-study: lowest held-out ΔE2000, linear RMSE not worse).
RPNN_LOSS ?= log
RPNN_PART_NAMES := $(shell seq -f 'part-%02g' 0 $$(( $(RPNN_PARTS) - 1 )))
RPNN_TRAINING_SETS := $(addprefix $(RPNN_TRAINING)/,$(RPNN_PART_NAMES))
RPNN_TRAINING_DATA := $(foreach s,$(RPNN_TRAINING_SETS),--data $(s))
# Fine-tuning uses the first two parts (80 volumes).
RPNN_FINETUNE_DATA := $(foreach s,$(wordlist 1,2,$(RPNN_TRAINING_SETS)),--data $(s))

.PHONY: rpnn-model-relative rpnn-print-set rpnn-model-prints rpnn-model-prints-relative rpnn-heldout-prints rpnn-model rpnn-model-resume rpnn-curves rpnn-model-gauss rpnn-model-repnet training-repnets rpnn-heldout rpnn-training-set

## rpnn-training-set -- the appearance model's training set: 8 parts of 40 volumes in out/training/ (make -j2 for two at once; SCHEDULER=slurm: a job array)
ifneq ($(SCHEDULER),slurm)
rpnn-training-set: $(addsuffix /manifest.json,$(RPNN_TRAINING_SETS))
endif

# With SCHEDULER=slurm the parts are one SLURM job array (pipelines/slurm-array.sh), each task
# making its part with these rules; the target waits for the array.
ifeq ($(SCHEDULER),slurm)
rpnn-training-set: | build
	bash pipelines/slurm-array.sh --tasks $(RPNN_PARTS) --target '$(RPNN_TRAINING)/part-{i}/manifest.json' --index-format %02d --logs $(RPNN_TRAINING)/slurm $(SLURM_FLAGS) -- RPNN_TRAINING=$(RPNN_TRAINING) RPNN_PARTS=$(RPNN_PARTS) RPNN_PART_VOLUMES=$(RPNN_PART_VOLUMES) RPNN_SAMPLES_PER_VOLUME=$(RPNN_SAMPLES_PER_VOLUME) RPNN_SPP=$(RPNN_SPP) BIN=$(BIN)
endif

$(RPNN_TRAINING)/part-%/manifest.json: | build
	$(BIN)/make-training-set --count $(RPNN_PART_VOLUMES) --first $$(expr $* \* $(RPNN_PART_VOLUMES)) --samples-per-volume $(RPNN_SAMPLES_PER_VOLUME) --spp $(RPNN_SPP) --seed 1 --quiet -o $(@D)

# Prints (issue 15): RPNN_PRINT_PARTS parts of RPNN_PART_VOLUMES volumes of the generator's
# `print` kind alone (lib/src/generate/training.rs: a white slab of 4-10 mm with a halftoned colour
# layer 0.1-1.5 mm deep whose coverage may change with depth, the faces optimize-print makes), seed 1
# at indices from 2000 (no other part's); and 16 held-out prints (seed 2, indices from 3000) at the
# held-out set's spp. None of optimize-print's targets is drawn: the designs are the generator's.
RPNN_PRINT_PARTS ?= 2
RPNN_PRINT_OPTIONS := {"print_share": 1, "pattern_share": 0, "textured_slab_share": 0, "wall_share": 0, "max_voxels": 4000000}
RPNN_PRINT_SETS := $(addprefix $(RPNN_TRAINING)/,$(shell seq -f 'prints-%02g' 0 $$(( $(RPNN_PRINT_PARTS) - 1 ))))
RPNN_HELDOUT_PRINTS := out/heldout-prints

## rpnn-print-set -- the print parts of the training set: out/training/prints-*/ (make -j2 for two at once)
rpnn-print-set: $(addsuffix /manifest.json,$(RPNN_PRINT_SETS))

$(RPNN_TRAINING)/prints-%/manifest.json: | build
	$(BIN)/make-training-set --count $(RPNN_PART_VOLUMES) --first $$(expr 2000 + $* \* $(RPNN_PART_VOLUMES)) --samples-per-volume $(RPNN_SAMPLES_PER_VOLUME) --spp $(RPNN_SPP) --seed 1 --options '$(RPNN_PRINT_OPTIONS)' --quiet -o $(@D)

$(RPNN_HELDOUT_PRINTS)/manifest.json: | build
	$(BIN)/make-training-set --count 16 --seed 2 --first 3000 --samples-per-volume 600 --spp $(RPNN_HELDOUT_SPP) --options '$(RPNN_PRINT_OPTIONS)' --quiet -o $(RPNN_HELDOUT_PRINTS)

# m34 from the reference initialisation: box stencils, the RPNN_LOSS loss, Adam at 1e-3 falling on
# a cosine to 1e-5 over RPNN_EPOCHS epochs; then its learning curves. An interrupted run continues
# with `make rpnn-model-resume`, to the same weights.
## rpnn-model -- the training set and the appearance model data/models/m34 (with its learning curves)
rpnn-model: rpnn-training-set | build
	$(BIN)/train-rpnn $(RPNN_TRAINING_DATA) --loss $(RPNN_LOSS) --epochs $(RPNN_EPOCHS) --cosine-epochs $(RPNN_EPOCHS) --seed 1 --quiet -o $(RPNN_MODEL_CYCLE1)
	$(MAKE) --no-print-directory rpnn-curves

## rpnn-model-resume -- continue an interrupted make rpnn-model from its latest checkpoint (same weights as one run)
rpnn-model-resume: rpnn-training-set | build
	$(BIN)/train-rpnn $(RPNN_TRAINING_DATA) --resume $(RPNN_MODEL_CYCLE1) --epochs $(RPNN_EPOCHS) --quiet
	$(MAKE) --no-print-directory rpnn-curves

# A second cosine cycle from the finished m34 (a warm restart, SGDR's idea: m34's weights, Adam's
# moments fresh, the rate from RPNN_CYCLE2_LR down to 1e-5 over RPNN_CYCLE2_EPOCHS epochs, all the
# volumes, seed 2 for another data order), every epoch scored on the held-out set. m34's own cosine
# had converged for its length, and the data-size study says steps limit it, not volumes (README).
# 2e-4 is m34's rate around its epoch 12, below the 1e-3 at which its early epochs jumped about.
# About 2 h 15 min on the 2-core machines; an interrupted run continues with rpnn-model-cycle2-resume.
RPNN_CYCLE2_EPOCHS ?= 12
RPNN_CYCLE2_LR ?= 2e-4
RPNN_MODEL_CYCLE2 ?= data/models/m34-cycle2
.PHONY: rpnn-model-cycle2 rpnn-model-cycle2-resume
## rpnn-model-cycle2 -- a second cosine cycle of m34 from data/models/m34: data/models/m34-cycle2 and its curves
rpnn-model-cycle2: rpnn-training-set $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/train-rpnn $(RPNN_TRAINING_DATA) --loss $(RPNN_LOSS) --init $(RPNN_MODEL_CYCLE1) --learning-rate $(RPNN_CYCLE2_LR) --epochs $(RPNN_CYCLE2_EPOCHS) --cosine-epochs $(RPNN_CYCLE2_EPOCHS) --seed 2 --heldout $(RPNN_HELDOUT) --quiet -o $(RPNN_MODEL_CYCLE2)
	$(MAKE) --no-print-directory rpnn-curves-cycle2

## rpnn-model-cycle2-resume -- continue an interrupted make rpnn-model-cycle2 (same weights as one run)
rpnn-model-cycle2-resume: rpnn-training-set $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/train-rpnn $(RPNN_TRAINING_DATA) --resume $(RPNN_MODEL_CYCLE2) --epochs $(RPNN_CYCLE2_EPOCHS) --heldout $(RPNN_HELDOUT) --quiet
	$(MAKE) --no-print-directory rpnn-curves-cycle2

.PHONY: rpnn-curves-cycle2
## rpnn-curves-cycle2 -- the second cycle's learning curves, held-out error too: docs/images/m34-cycle2-curves.png
rpnn-curves-cycle2: | build
	$(BIN)/picture curves --log $(RPNN_MODEL_CYCLE2)/log.jsonl --y train_rmse,validation_rmse,heldout_e_true,heldout_de2000 -o docs/images/m34-cycle2-curves.png

## rpnn-curves -- the learning curves of data/models/m34: docs/images/m34-learning-curves.png
rpnn-curves: | build
	$(BIN)/picture curves --log $(RPNN_MODEL_CYCLE1)/log.jsonl --y train_rmse,validation_rmse,train_de2000,validation_de2000 -o docs/images/m34-learning-curves.png

# m34-cycle2 fine-tuned on prints too (issue 15: it was 4.7 ΔE2000 from Monte Carlo on the
# optimiser's prints, 10-15 % too dark, though 2.2 on the held-out set): the first
# RPNN_PRINTS_GENERIC_PARTS parts of the training set and the print parts, FINETUNE_EPOCHS epochs
# from FINETUNE_LR down a cosine, scored on the held-out set after every epoch.
RPNN_PRINTS_GENERIC_PARTS ?= 4
RPNN_MODEL_PRINTS ?= data/models/m34-prints
RPNN_PRINTS_DATA := $(foreach s,$(wordlist 1,$(RPNN_PRINTS_GENERIC_PARTS),$(RPNN_TRAINING_SETS)) $(RPNN_PRINT_SETS),--data $(s))

## rpnn-model-prints -- m34-cycle2 fine-tuned on the training set's print parts as well: data/models/m34-prints
rpnn-model-prints: $(addsuffix /manifest.json,$(wordlist 1,$(RPNN_PRINTS_GENERIC_PARTS),$(RPNN_TRAINING_SETS)) $(RPNN_PRINT_SETS)) $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/train-rpnn $(RPNN_PRINTS_DATA) --loss $(RPNN_LOSS) --init $(RPNN_MODEL_CYCLE2) --learning-rate $(FINETUNE_LR) --epochs $(FINETUNE_EPOCHS) --cosine-epochs $(FINETUNE_EPOCHS) --seed 3 --heldout $(RPNN_HELDOUT) --quiet -o $(RPNN_MODEL_PRINTS)

# m34-cycle2 fine-tuned with the relative loss (train-rpnn --loss relative: the log loss's relative
# weighting as least squares at each step's weights, so the 128-spp targets' noise does not pull
# the dark values down as the log loss's concavity does), 2 epochs from 1e-4 on a cosine, all the
# volumes, seed 4. About 24 min of training on the 2-core AMD EPYC. The control, the same run with the log loss,
# is `make rpnn-model-relative RPNN_RELATIVE_LOSS=log RPNN_MODEL_RELATIVE=out/models/m34-log-control`.
RPNN_MODEL_RELATIVE ?= data/models/m34-relative
RPNN_RELATIVE_LOSS ?= relative
RPNN_RELATIVE_EPOCHS ?= 2
## rpnn-model-relative -- m34-cycle2 fine-tuned with the relative loss: data/models/m34-relative (the default model)
rpnn-model-relative: rpnn-training-set $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/train-rpnn $(RPNN_TRAINING_DATA) --loss $(RPNN_RELATIVE_LOSS) --init $(RPNN_MODEL_CYCLE2) --learning-rate $(FINETUNE_LR) --epochs $(RPNN_RELATIVE_EPOCHS) --cosine-epochs $(RPNN_RELATIVE_EPOCHS) --seed 4 --heldout $(RPNN_HELDOUT) --quiet -o $(RPNN_MODEL_RELATIVE)

# m34-relative fine-tuned on prints with the relative loss, as m34-prints was from m34-cycle2 with
# the log loss (same parts, epochs, rate and seed): m34-prints was still too dark on the
# optimiser's print (Monte Carlo less prediction +0.019, +0.019, +0.008), the log loss's bias.
# Measured on 24 December 2026 (36 min beside other jobs, peak 1.6 GiB): held-out prints e_true
# 0.0173 and ΔE2000 1.79 against m34-prints's 0.0177 and 1.81, the generator's held-out volumes
# 0.0235 and 2.25 against 0.0238 and 2.27. Too small a gain to ship a fourth model for: not shipped.
RPNN_MODEL_PRINTS_RELATIVE ?= out/models/m34-prints-relative
## rpnn-model-prints-relative -- m34-relative fine-tuned on the print parts too, relative loss: out/models/m34-prints-relative (measured, not shipped)
rpnn-model-prints-relative: $(addsuffix /manifest.json,$(wordlist 1,$(RPNN_PRINTS_GENERIC_PARTS),$(RPNN_TRAINING_SETS)) $(RPNN_PRINT_SETS)) $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/train-rpnn $(RPNN_PRINTS_DATA) --loss relative --init $(RPNN_MODEL_RELATIVE) --learning-rate $(FINETUNE_LR) --epochs $(FINETUNE_EPOCHS) --cosine-epochs $(FINETUNE_EPOCHS) --seed 3 --heldout $(RPNN_HELDOUT) --quiet -o $(RPNN_MODEL_PRINTS_RELATIVE)

# The optimiser's own prints (issue 15, docs/optimize.md §8): m34-prints is 4.75 ΔE2000 from Monte
# Carlo on the print optimize-print makes, 1.81 on the generator's held-out prints; the descent
# leans on its errors. So optimize-print (with m34-prints, RPNN_MODEL_PRINTS, whatever
# OPTIMIZE_MODEL is) makes ONPOLICY_COUNT prints of random targets (make-targets, seed 5; never
# the test image) on a 4 × 4 × 3 mm tile, and their +z face's voxels become a training part
# (make-training-set --volumes, 128 spp), on which m34-prints is fine-tuned with the parts it
# was tuned on: data/models/m34-onpolicy.
ONPOLICY ?= out/onpolicy
ONPOLICY_COUNT ?= 24
ONPOLICY_INDICES := $(shell seq -f '%05g' 0 $$(( $(ONPOLICY_COUNT) - 1 )))
ONPOLICY_TILE := $(ONPOLICY)/tile4x4x3_discrete_volume.gz
ONPOLICY_PRINTS := $(foreach i,$(ONPOLICY_INDICES),$(ONPOLICY)/print-$(i)/optimized_discrete_volume.gz)
ONPOLICY_SET := $(RPNN_TRAINING)/onpolicy-00
ONPOLICY_SAMPLES ?= 2400
RPNN_MODEL_ONPOLICY ?= data/models/m34-onpolicy
RPNN_ONPOLICY_EPOCHS ?= 2
# Held out (eval-rpnn, make rpnn-heldout-onpolicy): the prints of 8 other targets (indices 100-107), at 4 096 spp on 600 voxels each.
ONPOLICY_HELDOUT_INDICES := $(shell seq -f '%05g' 100 107)
ONPOLICY_HELDOUT_PRINTS := $(foreach i,$(ONPOLICY_HELDOUT_INDICES),$(ONPOLICY)/print-$(i)/optimized_discrete_volume.gz)
ONPOLICY_HELDOUT := out/heldout-onpolicy
.PHONY: rpnn-onpolicy-prints rpnn-onpolicy-set rpnn-model-onpolicy rpnn-heldout-onpolicy

.PRECIOUS: $(ONPOLICY)/targets/target-%.png
$(ONPOLICY)/targets/target-%.png: | build
	$(BIN)/make-targets --count 1 --first $$(expr $* + 0) --seed 5 --size 48 --quiet -o $(@D)
$(ONPOLICY_TILE): | build
	$(BIN)/make-volumes --tile 4x4x3 --out-dir $(ONPOLICY) --quiet
# 12 steps and 2 rounds: about 45 s a print on the 2 cores.
$(ONPOLICY)/print-%/optimized_discrete_volume.gz: $(ONPOLICY)/targets/target-%.png $(ONPOLICY_TILE) | build
	$(BIN)/optimize-print --volume $(ONPOLICY_TILE) --target $< --model $(RPNN_MODEL_PRINTS) --mixtures $(MIXTURES) \
	  --iterations 12 --refine 2 --quiet -o $(@D) 2> $(@D).log

## rpnn-onpolicy-prints -- optimize-print's prints of ONPOLICY_COUNT random targets and 8 held out: out/onpolicy/print-*/
rpnn-onpolicy-prints: $(ONPOLICY_PRINTS) $(ONPOLICY_HELDOUT_PRINTS)

## rpnn-onpolicy-set -- the optimiser's prints as a training part: out/training/onpolicy-00/
rpnn-onpolicy-set: $(ONPOLICY_SET)/manifest.json
$(ONPOLICY_SET)/manifest.json: $(ONPOLICY_PRINTS) | build
	$(BIN)/make-training-set --volumes $(ONPOLICY_PRINTS) --faces +z --samples-per-volume $(ONPOLICY_SAMPLES) --spp $(RPNN_SPP) --seed 6 --quiet -o $(@D)

$(ONPOLICY_HELDOUT)/manifest.json: $(ONPOLICY_HELDOUT_PRINTS) | build
	$(BIN)/make-training-set --volumes $(ONPOLICY_HELDOUT_PRINTS) --faces +z --samples-per-volume 600 --spp $(RPNN_HELDOUT_SPP) --seed 8 --quiet -o $(@D)

# A second round (DAgger-like): m34-onpolicy's own prints of 16 more targets (indices 24-39), a
# second part, and m34-onpolicy fine-tuned on both parts: out/models/m34-onpolicy2. Measured on 24
# December 2026 (18 min): on the tile's make optimize the same print within the judge's noise
# (Monte Carlo 8.17, prediction against it 4.33 against m34-onpolicy's 4.31); not shipped.
ONPOLICY2_PRINTS := $(foreach i,$(shell seq -f '%05g' 24 39),$(ONPOLICY)/round-2/print-$(i)/optimized_discrete_volume.gz)
ONPOLICY2_SET := $(RPNN_TRAINING)/onpolicy-01
RPNN_MODEL_ONPOLICY2 ?= out/models/m34-onpolicy2
.PHONY: rpnn-onpolicy2-set rpnn-model-onpolicy2
$(ONPOLICY)/round-2/print-%/optimized_discrete_volume.gz: $(ONPOLICY)/targets/target-%.png $(ONPOLICY_TILE) | build
	@mkdir -p $(ONPOLICY)/round-2
	$(BIN)/optimize-print --volume $(ONPOLICY_TILE) --target $< --model $(RPNN_MODEL_ONPOLICY) --mixtures $(MIXTURES) \
	  --iterations 12 --refine 2 --quiet -o $(@D) 2> $(@D).log
## rpnn-onpolicy2-set -- m34-onpolicy's prints as a second training part: out/training/onpolicy-01/
rpnn-onpolicy2-set: $(ONPOLICY2_SET)/manifest.json
$(ONPOLICY2_SET)/manifest.json: $(ONPOLICY2_PRINTS) | build
	$(BIN)/make-training-set --volumes $(ONPOLICY2_PRINTS) --faces +z --first 24 --samples-per-volume $(ONPOLICY_SAMPLES) --spp $(RPNN_SPP) --seed 6 --quiet -o $(@D)
## rpnn-model-onpolicy2 -- m34-onpolicy fine-tuned on both rounds' prints: out/models/m34-onpolicy2 (measured, not shipped)
rpnn-model-onpolicy2: $(addsuffix /manifest.json,$(wordlist 1,$(RPNN_PRINTS_GENERIC_PARTS),$(RPNN_TRAINING_SETS)) $(RPNN_PRINT_SETS)) $(ONPOLICY_SET)/manifest.json $(ONPOLICY2_SET)/manifest.json $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/train-rpnn $(RPNN_PRINTS_DATA) --data $(ONPOLICY_SET) --data $(ONPOLICY2_SET) --loss $(RPNN_LOSS) --init $(RPNN_MODEL_ONPOLICY) --learning-rate $(FINETUNE_LR) --epochs $(RPNN_ONPOLICY_EPOCHS) --cosine-epochs $(RPNN_ONPOLICY_EPOCHS) --seed 8 --heldout $(RPNN_HELDOUT) --quiet -o $(RPNN_MODEL_ONPOLICY2)

## rpnn-heldout-onpolicy -- m34-prints and m34-onpolicy on the held-out prints of the optimiser
rpnn-heldout-onpolicy: $(ONPOLICY_HELDOUT)/manifest.json | build
	$(call heldout-eval,$(RPNN_MODEL_PRINTS),box,$(ONPOLICY_HELDOUT))
	$(call heldout-eval,$(RPNN_MODEL_ONPOLICY),box,$(ONPOLICY_HELDOUT))
	$(call heldout-eval,$(RPNN_MODEL_ONPOLICY2),box,$(ONPOLICY_HELDOUT))

## rpnn-model-onpolicy -- m34-prints fine-tuned on the optimiser's own prints too: data/models/m34-onpolicy
rpnn-model-onpolicy: $(addsuffix /manifest.json,$(wordlist 1,$(RPNN_PRINTS_GENERIC_PARTS),$(RPNN_TRAINING_SETS)) $(RPNN_PRINT_SETS)) $(ONPOLICY_SET)/manifest.json $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/train-rpnn $(RPNN_PRINTS_DATA) --data $(ONPOLICY_SET) --loss $(RPNN_LOSS) --init $(RPNN_MODEL_PRINTS) --learning-rate $(FINETUNE_LR) --epochs $(RPNN_ONPOLICY_EPOCHS) --cosine-epochs $(RPNN_ONPOLICY_EPOCHS) --seed 7 --heldout $(RPNN_HELDOUT) --quiet -o $(RPNN_MODEL_ONPOLICY)

## rpnn-heldout-prints -- the models' error on 16 held-out prints against Monte Carlo
rpnn-heldout-prints: $(RPNN_HELDOUT_PRINTS)/manifest.json | build
	$(call heldout-eval,$(RPNN_MODEL_CYCLE2),box,$(RPNN_HELDOUT_PRINTS))
	$(call heldout-eval,$(RPNN_MODEL_PRINTS),box,$(RPNN_HELDOUT_PRINTS))
	$(call heldout-eval,$(RPNN_MODEL),box,$(RPNN_HELDOUT_PRINTS))
	$(call heldout-eval,$(RPNN_MODEL_PRINTS_RELATIVE),box,$(RPNN_HELDOUT_PRINTS))

## rpnn-model-gauss -- m34 fine-tuned on the training set's Gaussian stencils: data/models/m34-gauss
rpnn-model-gauss: rpnn-training-set | build
	$(BIN)/train-rpnn $(RPNN_FINETUNE_DATA) --loss $(RPNN_LOSS) --source gauss --init $(RPNN_MODEL_CYCLE2) --epochs $(FINETUNE_EPOCHS) --learning-rate $(FINETUNE_LR) --seed 1 --quiet -o $(RPNN_MODEL_GAUSS)

# A representation per volume of a small subset of the training set (its first RPNN_REPNET_VOLUMES
# volumes, made again as a set of their own), trained on the voxels its stencils reach (the
# volume's sampled surface voxels), as config-c trains one for a test volume: the grid (about 80 s
# a volume) or the MLP's three networks (45 s).
RPNN_REPNET_VOLUMES ?= 16
RPNN_REPNET_SET := $(RPNN_TRAINING)/repnet-subset
$(RPNN_REPNET_SET)/manifest.json: | build
	$(BIN)/make-training-set --count $(RPNN_REPNET_VOLUMES) --samples-per-volume $(RPNN_SAMPLES_PER_VOLUME) --spp $(RPNN_SPP) --seed 1 --quiet -o $(@D)

# train-training-repnet(pyramid, surface, model folder): one volume's representation.
train-training-repnet = $(if $(filter grid,$(REPRESENTATION)),\
  $(call train-repnet-run,$(1),$(2),all,$(REPNET_CONFIG_grid),$(REPNET_SAMPLING_grid) --samples $(REPNET_TRAINING_SAMPLES_grid),$(3)) 2>/dev/null,\
  for c in 0 1 2; do $(call train-repnet-run,$(1),$(2),$$c,data/configs/repnet/table-5.6.json,--samples $(REPNET_TRAINING_SAMPLES_mlp),$(3)/$$c) 2>/dev/null || exit 1; done)

## training-repnets -- a representation (REPRESENTATION) per training volume: out/training-repnets-<kind>/
training-repnets: $(RPNN_REPNET_SET)/manifest.json | build
	@mkdir -p $(TRAINING_REPNETS)
	for v in $(RPNN_REPNET_SET)/volumes/*.npy; do \
	  id=$$(basename $$v .npy); \
	  test -f $(TRAINING_REPNETS)/$$id/weights.safetensors -o -f $(TRAINING_REPNETS)/$$id/2/weights.safetensors && continue; \
	  $(BIN)/blur-pyramid --volume $$v --quiet -o $(TRAINING_REPNETS)/$$id-pyramid.npy || exit 1; \
	  $(call train-training-repnet,$(TRAINING_REPNETS)/$$id-pyramid.npy,$(RPNN_REPNET_SET)/$${id}_positions.npy,$(TRAINING_REPNETS)/$$id) || exit 1; \
	  rm -f $(TRAINING_REPNETS)/$$id-pyramid.npy $(TRAINING_REPNETS)/$$id-pyramid.json; \
	done

## rpnn-model-repnet -- m34 fine-tuned on representation-network stencils (trains training-repnets first)
rpnn-model-repnet: training-repnets | build
	$(BIN)/train-rpnn --data $(RPNN_REPNET_SET) --loss $(RPNN_LOSS) --source repnet --repnet-models $(TRAINING_REPNETS) --init $(RPNN_MODEL_CYCLE2) --epochs $(FINETUNE_EPOCHS) --learning-rate $(FINETUNE_LR) --seed 1 --quiet -o $(RPNN_MODEL_REPNET)

# 24 volumes no model saw (another seed), at 4096 spp: the ground truth's own noise (RMSE 0.006)
# then adds little to a ΔE2000 that eval-rpnn cannot correct for it (at 256 spp its RMSE of 0.024
# was as large as the model's error, and the ΔE2000 of m34 read 4.37 instead of 2.38). About
# 4.5 min of Monte Carlo on 2 cores.
RPNN_HELDOUT_SPP ?= 4096
$(RPNN_HELDOUT)/manifest.json: | build
	$(BIN)/make-training-set --count 24 --seed 2 --first 1000 --samples-per-volume 600 --spp $(RPNN_HELDOUT_SPP) --quiet -o $(RPNN_HELDOUT)

## rpnn-heldout -- the models' error on 24 held-out volumes (another seed) against Monte Carlo
# Each score is written to $(RPNN_HELDOUT)/eval-<model folder>-<stencils>.json.
heldout-eval = test ! -f $(1)/weights.safetensors || $(BIN)/eval-rpnn --data $(or $(3),$(RPNN_HELDOUT)) --model $(1) --source $(2) --json $(or $(3),$(RPNN_HELDOUT))/eval-$(notdir $(1))-$(2).json --quiet
rpnn-heldout: $(RPNN_HELDOUT)/manifest.json | build
	$(call heldout-eval,$(RPNN_MODEL_CYCLE1),box)
	$(call heldout-eval,$(RPNN_MODEL_CYCLE2),box)
	$(call heldout-eval,$(RPNN_MODEL),box)
	$(call heldout-eval,$(RPNN_MODEL_PRINTS),box)
	$(call heldout-eval,$(RPNN_MODEL_PRINTS_RELATIVE),box)
	$(call heldout-eval,$(RPNN_MODEL),gauss)
	$(call heldout-eval,$(RPNN_MODEL_GAUSS),gauss)
	$(call heldout-eval,$(RPNN_MODEL_GAUSS),box)

# A fine-tuned variant's model is made on purpose (minutes of training), never as a side effect.
$(RPNN_MODEL_GAUSS)/weights.safetensors:
	@echo "no fine-tuned model in $(RPNN_MODEL_GAUSS): make rpnn-model-gauss (or give RPNN_MODEL_GAUSS=DIR)"; exit 1
$(RPNN_MODEL_REPNET)/weights.safetensors:
	@echo "no fine-tuned model in $(RPNN_MODEL_REPNET): make rpnn-model-repnet (or give RPNN_MODEL_REPNET=DIR)"; exit 1

# Studies on the first 40 training volumes (issue 11), each model scored on the held-out set:
# - spp against voxels at equal Monte Carlo time: 1600 voxels at 32 spp or 400 at 128 spp per
#   volume, trained for the same number of sample-steps (2 and 8 epochs);
# - the loss: mse, srgb and log on the 32-spp set.
RPNN_STUDY := out/rpnn-study
.PHONY: rpnn-study
RPNN_STUDY_MODELS := low-mse high-mse low-srgb low-log
.SECONDARY: $(foreach m,$(RPNN_STUDY_MODELS),$(RPNN_STUDY)/$(m)/weights.safetensors)
$(RPNN_STUDY)/low/manifest.json: | build
	$(BIN)/make-training-set --count 40 --samples-per-volume 1600 --spp 32 --seed 1 --quiet -o $(@D)
$(RPNN_STUDY)/high/manifest.json: | build
	$(BIN)/make-training-set --count 40 --samples-per-volume 400 --spp 128 --seed 1 --quiet -o $(@D)
$(RPNN_STUDY)/low-%/weights.safetensors: $(RPNN_STUDY)/low/manifest.json | build
	$(BIN)/train-rpnn --data $(RPNN_STUDY)/low --loss $* --epochs 2 --cosine-epochs 2 --seed 1 --quiet -o $(@D)
$(RPNN_STUDY)/high-mse/weights.safetensors: $(RPNN_STUDY)/high/manifest.json | build
	$(BIN)/train-rpnn --data $(RPNN_STUDY)/high --epochs 8 --cosine-epochs 8 --seed 1 --quiet -o $(@D)
$(RPNN_STUDY)/%/heldout.json: $(RPNN_STUDY)/%/weights.safetensors $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/eval-rpnn --data $(RPNN_HELDOUT) --model $(<D) --json $@ --quiet > $(@D)/heldout.md
## rpnn-study -- spp against voxels at equal Monte Carlo time, and the losses, scored on the held-out set
rpnn-study: $(foreach m,$(RPNN_STUDY_MODELS),$(RPNN_STUDY)/$(m)/heldout.json)
	@for m in $(RPNN_STUDY_MODELS); do printf '%s\t' $$m; tail -1 $(RPNN_STUDY)/$$m/heldout.md; done

# Data size at equal training (issue 11: would more data close the gap?): m34 from the reference
# initialisation on the first 1, 2, 4 and 8 parts of the training set (40, 80, 160 and 320
# volumes), each for the same number of sample-steps (16, 8, 4 and 2 epochs, each with a cosine
# over its own length: about 2.8 M steps), scored on the held-out set. The last epoch's RMSE on the
# training subset and on the run's own validation volumes is in each log.jsonl.
RPNN_SIZE_STUDY := out/rpnn-size-study
RPNN_SIZE_PARTS ?= 1 2 4 8
RPNN_SIZE_EPOCHS_OF_ALL ?= 2
.PHONY: rpnn-size-study
.SECONDARY: $(foreach n,$(RPNN_SIZE_PARTS),$(RPNN_SIZE_STUDY)/parts-$(n)/weights.safetensors)
$(RPNN_SIZE_STUDY)/parts-%/weights.safetensors: $(addsuffix /manifest.json,$(RPNN_TRAINING_SETS)) | build
	epochs=$$(( $(RPNN_SIZE_EPOCHS_OF_ALL) * $(RPNN_PARTS) / $* )); \
	$(BIN)/train-rpnn $(foreach s,$(wordlist 1,$*,$(RPNN_TRAINING_SETS)),--data $(s)) --loss $(RPNN_LOSS) --epochs $$epochs --cosine-epochs $$epochs --seed 1 --quiet -o $(@D)
$(RPNN_SIZE_STUDY)/%/heldout.json: $(RPNN_SIZE_STUDY)/%/weights.safetensors $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/eval-rpnn --data $(RPNN_HELDOUT) --model $(<D) --json $@ --quiet > $(@D)/heldout.md
## rpnn-size-study -- the held-out error of m34 trained on 40, 80, 160 and 320 volumes for the same number of steps
rpnn-size-study: $(foreach n,$(RPNN_SIZE_PARTS),$(RPNN_SIZE_STUDY)/parts-$(n)/heldout.json)
	@for n in $(RPNN_SIZE_PARTS); do printf 'parts %s\t' $$n; tail -1 $(RPNN_SIZE_STUDY)/parts-$$n/heldout.md; done
