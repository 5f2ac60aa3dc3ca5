# Configs A–D of the thesis (§5.4, Fig. 5.17), each writing out/<v>/config-<x>/: appearance.npy
# (N, 3) linear RGB in the order of positions.npy, appearance.vdb, appearance.png, and log.json
# (every stage's command and wall time). A–C need a trained appearance model (RPNN_MODEL).

SPP_full  := 512
SPP_draft := 16
SPP ?= $(SPP_$(QUALITY))

# The default appearance model: m34-cycle2 fine-tuned for 2 epochs with the relative loss, which
# noisy Monte Carlo targets do not bias dark (pipelines/models.mk): the lowest held-out error of the
# shipped models (README, "the appearance network").
RPNN_MODEL ?= data/models/m34-relative
RPNN_MODEL_GAUSS ?= data/models/m34-gauss
RPNN_MODEL_REPNET ?= data/models/m34-repnet
# The appearance network's arithmetic: f32 (the same outputs on every machine) or bf16 (Intel AMX,
# about 5x faster; held-out error unchanged, README). Recorded in settings.txt unless f32.
RPNN_PRECISION ?= f32
RPNN_PRECISION_SETTING := $(if $(filter-out f32,$(RPNN_PRECISION)), precision=$(RPNN_PRECISION))
# Config C's representation (issue 14): `grid`, a prefiltered multiresolution feature grid with a
# small decoder, one model for the three colour channels (data/configs/repnet/grid.json), or `mlp`,
# the thesis's networks, one per channel (Table 5.8 for the complex sphere, Table 5.6 for the
# slabs). The default is the one with the lower C vs D error on the test volumes: grid, within
# 0.99–1.07× of B's error on all five (the MLP 1.01–1.15× on the slabs) and 2–3× faster
# (docs/repnet.md, section 7).
REPRESENTATION ?= grid
REPNET_CONFIG_grid := data/configs/repnet/grid.json
REPNET_CONFIG_mlp  := data/configs/repnet/$(if $(filter sphere5mm9,$(VOLUME)),table-5.8,table-5.6).json
REPNET_CONFIG ?= $(REPNET_CONFIG_$(REPRESENTATION))
# Training samples (per channel for mlp, for all three for grid): a budget in samples, so that the
# same seed gives the same networks on any machine and at any load (REPNET_TIME_BUDGET=S adds a
# limit in seconds, which does not). The thesis trained 15 epochs (slabs, 35 for colorchecker) and
# 100 (sphere) on a GPU; an epoch of ours is 7–25 M samples, hours on 2 cores. The mlp counts take
# about as long as the former budgets in seconds on this 2-core machine (docs/repnet.md): slabs
# 19,100 samples/s (Table 5.6 network, --surface region, edge) × 120 s ≈ 2.3 M, the sphere 6,700
# samples/s (Table 5.8) × 300 s ≈ 2.0 M; draft about 5 s. The grid's, 20 M (docs/repnet.md, section
# 7): at 10 M a slab's Config C takes half the time, but C vs D rises to 1.08–1.29× B's.
REPNET_SAMPLES_mlp_full   := $(if $(filter sphere5mm9,$(VOLUME)),2000000,2300000)
REPNET_SAMPLES_mlp_draft  := $(if $(filter sphere5mm9,$(VOLUME)),32768,100000)
REPNET_SAMPLES_grid_full  := 20000000
REPNET_SAMPLES_grid_draft := 500000
REPNET_SAMPLES ?= $(REPNET_SAMPLES_$(REPRESENTATION)_$(QUALITY))
# The grid trains with bandwidth-matched counts per level (docs/repnet.md, section 2).
REPNET_SAMPLING_grid := --bandwidth-sampling
REPNET_TIME_BUDGET ?=

# A stage's record goes to its config's stages.jsonl, or, for a shard's target, to the shard's own
# log beside it (the merge gathers them).
STAGE = $(BIN)/stage run --log $(if $(findstring /shards/,$@),$(basename $@).stages.jsonl,$(@D)/stages.jsonl) --name

# Shards (issue 13): SHARDS=n runs Configs A, B, B tuned and D as n shards of their surface voxels,
# each a target of its own (out/<v>/config-<x>/shards/<i>-of-<n>.npy, so `make -j` runs them side by
# side), and merges them (merge-shards) into what one run writes, byte for byte: seeds are per voxel.
# The config's time is the sum of its shards' and the merge's (the work, not the wall time).
# SCHEDULER=slurm submits the shards as a SLURM job array and the merge as a job that depends on it
# (pipelines/slurm-array.sh; README "SLURM"). SHARDS does not change the output, so it is not a
# setting, and C (which trains its networks once) is never sharded.
SHARDS ?= 1
SCHEDULER ?= local
ifneq ($(shell echo '$(SHARDS)' | grep -xE '[1-9][0-9]{0,3}'),$(SHARDS))
  $(error SHARDS=$(SHARDS): give a whole number of shards from 1 to 9999)
endif
ifneq ($(filter-out local slurm,$(SCHEDULER))$(words $(SCHEDULER)),1)
  $(error SCHEDULER=$(SCHEDULER): give SCHEDULER=local (this machine, the default) or SCHEDULER=slurm)
endif
SHARDED_CONFIGS := a b b-tuned d
SHARD_INDICES := $(shell seq 0 $$(( $(SHARDS) - 1 )))
shard-files = $(foreach i,$(SHARD_INDICES),$(OUT)/config-$(1)/shards/$(i)-of-$(SHARDS).npy)
# Where and how the SLURM jobs run (README "Large prints"): partition, time limit per job, CPUs and
# memory per job, at most this many array tasks at once, more sbatch flags.
SLURM_PARTITION ?=
SLURM_TIME ?=
SLURM_CPUS ?=
SLURM_MEM ?=
SLURM_MAX_RUNNING ?=
SLURM_OPTIONS ?=
SLURM_FLAGS = $(if $(SLURM_PARTITION),--partition $(SLURM_PARTITION)) $(if $(SLURM_TIME),--time $(SLURM_TIME)) $(if $(SLURM_CPUS),--cpus $(SLURM_CPUS)) $(if $(SLURM_MEM),--mem $(SLURM_MEM)) $(if $(SLURM_MAX_RUNNING),--max-running $(SLURM_MAX_RUNNING)) $(if $(SLURM_OPTIONS),--options '$(SLURM_OPTIONS)')
# What the SLURM jobs' make is given: the settings that decide the outputs, and the tools to use.
SLURM_MAKE_VARS = VOLUME=$(VOLUME) QUALITY=$(QUALITY) SPP=$(SPP) SHARDS=$(SHARDS) RPNN_MODEL=$(RPNN_MODEL) RPNN_MODEL_GAUSS=$(RPNN_MODEL_GAUSS) RPNN_PRECISION=$(RPNN_PRECISION) BIN=$(BIN)

## config-a|b|c VOLUME=v [QUALITY=draft] [RPNN_MODEL=DIR] -- box / Gaussian / representation-network stencils -> RPNN
## config-c VOLUME=v REPRESENTATION=grid|mlp -- C's representation: the feature grid (default) or the thesis's MLP
## a config reruns when its inputs or its settings change (out/v/config-x/settings.txt)
config-a: $(OUT)/config-a/appearance.vdb $(OUT)/config-a/appearance.png
config-b: $(OUT)/config-b/appearance.vdb $(OUT)/config-b/appearance.png
config-c: $(OUT)/config-c/appearance.vdb $(OUT)/config-c/appearance.png
## config-d VOLUME=v [QUALITY=draft] [SPP=n] -- Monte Carlo ground truth: out/v/config-d/
config-d: $(OUT)/config-d/appearance.vdb $(OUT)/config-d/appearance.png
.PHONY: config-b-tuned config-c-tuned

# Fails early, with the reason, when there is no appearance model to run. The check is a file rule:
# a phony with a recipe is always out of date, and `make -q` could never say the outputs are not.
rpnn-model-present: $(RPNN_MODEL)/weights.safetensors
$(RPNN_MODEL)/weights.safetensors:
	@echo "no appearance model in $(RPNN_MODEL): train one (make rpnn-model) or give RPNN_MODEL=DIR"; exit 1

# Each config's effective settings, kept in out/<v>/config-<x>/settings.txt (pipelines/foundation.mk:
# settings-stamp), rewritten only when they change: a changed QUALITY, SPP, REPNET_SAMPLES,
# REPNET_CONFIG or RPNN_MODEL reruns the configs it concerns and no other. A retrained model or an
# edited network config reruns them too.
CONFIG_SETTINGS_a = quality=$(QUALITY) volume=$(VOLUME_FILE) rpnn_model=$(RPNN_MODEL)$(RPNN_PRECISION_SETTING)
CONFIG_SETTINGS_b = $(CONFIG_SETTINGS_a)
CONFIG_SETTINGS_c = $(CONFIG_SETTINGS_a) representation=$(REPRESENTATION) repnet_config=$(REPNET_CONFIG) repnet_samples=$(REPNET_SAMPLES)$(if $(REPNET_TIME_BUDGET), repnet_time_budget=$(REPNET_TIME_BUDGET))
CONFIG_SETTINGS_d = quality=$(QUALITY) volume=$(VOLUME_FILE) spp=$(SPP)
CONFIG_SETTINGS_b-tuned = quality=$(QUALITY) volume=$(VOLUME_FILE) rpnn_model=$(RPNN_MODEL_GAUSS)$(RPNN_PRECISION_SETTING)
CONFIG_SETTINGS_c-tuned = quality=$(QUALITY) volume=$(VOLUME_FILE) rpnn_model=$(RPNN_MODEL_REPNET)$(RPNN_PRECISION_SETTING)
ALL_CONFIGS := a b b-tuned c c-tuned d
$(foreach x,$(ALL_CONFIGS),$(eval $(call settings-stamp,$(OUT)/config-$(x)/settings.txt,$(CONFIG_SETTINGS_$(x)))))
$(foreach x,$(ALL_CONFIGS),$(OUT)/config-$(x)/appearance.npy): $(OUT)/config-%/appearance.npy: $(OUT)/config-%/settings.txt
$(OUT)/config-c/appearance.npy: $(wildcard $(RPNN_MODEL)/weights.safetensors)
$(OUT)/config-c/appearance.npy: $(REPNET_CONFIG)

# Stencils piped into the appearance network, $(call stencils-to-appearance,SOURCE ARGS,MODEL): the
# stencils (35 kB a surface voxel, 1.4 GB for sphere5mm9) are never stored; the pipe holds a few
# blocks. One stage, "stencils-rpnn": its time is both tools' together, its peak memory the larger
# of the two. pipefail, so that a failure of query-stencils fails the stage too.
define stencils-to-appearance
	$(STAGE) stencils-rpnn -- bash -o pipefail -c '$(BIN)/query-stencils $(1) --volume $(VOLUME_FILE) --positions $(OUT)/positions.npy --quiet -o - | $(BIN)/rpnn-predict --precision $(RPNN_PRECISION) --model $(2) --stencils - --quiet -o $@'
endef

# The work of the configs that can be sharded, as recipe lines: $(call config-work-x) for the
# whole config, $(call config-work-x,--shard i/n) for one shard; their inputs and order-only needs.
config-work-a = $(call stencils-to-appearance,--source box $(1),$(RPNN_MODEL))
# B's Gaussian stencils come from a compact pyramid that query-stencils builds from the volume (about
# 17 B a voxel, within 1e-4 of the full pyramid at every cell: README "At print size"); C still
# trains on the full pyramid-gauss.npy.
config-work-b = $(call stencils-to-appearance,--source gauss-compact $(1),$(RPNN_MODEL))
config-work-b-tuned = $(call stencils-to-appearance,--source gauss-compact $(1),$(RPNN_MODEL_GAUSS))
config-work-d = $(STAGE) mc-render -- $(BIN)/mc-render --volume $(VOLUME_FILE) --positions $(OUT)/positions.npy --faces $(OUT)/faces.npy --spp $(SPP) $(1) --quiet -o $@
CONFIG_INPUTS_a = $(VOLUME_FILE) $(OUT)/positions.npy $(wildcard $(RPNN_MODEL)/weights.safetensors)
CONFIG_INPUTS_b = $(CONFIG_INPUTS_a)
CONFIG_INPUTS_b-tuned = $(VOLUME_FILE) $(OUT)/positions.npy $(RPNN_MODEL_GAUSS)/weights.safetensors
CONFIG_INPUTS_d = $(VOLUME_FILE) $(OUT)/positions.npy
CONFIG_NEEDS_a = build rpnn-model-present
CONFIG_NEEDS_b = build rpnn-model-present
CONFIG_NEEDS_b-tuned = build
CONFIG_NEEDS_d = build
MERGE_KIND_a = plain --positions $(OUT)/positions.npy
MERGE_KIND_b = $(MERGE_KIND_a)
MERGE_KIND_b-tuned = $(MERGE_KIND_a)
MERGE_KIND_d = appearance

# $(call config-rules,x): config x's appearance.npy, in one run, or in SHARDS shards merged, or with
# SCHEDULER=slurm in SHARDS SLURM jobs and a merge job.
define config-rules
ifeq ($(SHARDS),1)
$(OUT)/config-$(1)/appearance.npy: $(CONFIG_INPUTS_$(1)) | $(CONFIG_NEEDS_$(1))
	@mkdir -p $$(@D) && rm -f $$(@D)/stages.jsonl
	$$(call config-work-$(1))
	$$(call finish-config)
else
$(call shard-files,$(1)): $(OUT)/config-$(1)/shards/%-of-$(SHARDS).npy: $(CONFIG_INPUTS_$(1)) $(OUT)/config-$(1)/settings.txt | $(CONFIG_NEEDS_$(1))
	@mkdir -p $$(@D) && rm -f $$(basename $$@).stages.jsonl
	$$(call config-work-$(1),--shard $$*/$(SHARDS))
ifeq ($(SCHEDULER),slurm)
$(OUT)/config-$(1)/appearance.npy: $(CONFIG_INPUTS_$(1)) | $(CONFIG_NEEDS_$(1))
	bash pipelines/slurm-array.sh --tasks $(SHARDS) --target '$(OUT)/config-$(1)/shards/{i}-of-$(SHARDS).npy' --then $$@ --logs $(OUT)/config-$(1)/slurm $$(SLURM_FLAGS) -- $$(SLURM_MAKE_VARS)
else
$(OUT)/config-$(1)/appearance.npy: $(call shard-files,$(1))
	@mkdir -p $$(@D) && cat $$(addsuffix .stages.jsonl,$$(basename $$(call shard-files,$(1)))) > $$(@D)/stages.jsonl
	$$(STAGE) merge-shards -- $$(BIN)/merge-shards --kind $$(MERGE_KIND_$(1)) --quiet -o $$@ $$(call shard-files,$(1))
	$$(call finish-config)
endif
endif
endef
$(foreach x,$(SHARDED_CONFIGS),$(eval $(call config-rules,$(x))))

# $(call train-repnet-run,PYRAMID,SURFACE,CHANNEL,CONFIG,SAMPLING AND BUDGET FLAGS,MODEL DIR): one
# train-repnet run on a volume's stencil region, as Config C and the training volumes' (models.mk) train.
train-repnet-run = $(BIN)/train-repnet volume --pyramid $(1) --channel $(3) --config $(4) --surface $(2) $(5) --eval-every 60 --eval-cells 8192 --quiet -o $(6)
# $(call train-representation,STAGE NAME,CHANNEL,MODEL DIR): one train-repnet run of Config C.
train-representation = $(STAGE) $(1) -- $(call train-repnet-run,$(OUT)/pyramid-gauss.npy,$(OUT)/positions.npy,$(2),$(REPNET_CONFIG),$(REPNET_SAMPLING_$(REPRESENTATION)) --samples $(REPNET_SAMPLES)$(if $(REPNET_TIME_BUDGET), --time-budget $(REPNET_TIME_BUDGET)),$(3))

# Config C also measures thesis Table 5.9 (eval-* stages, not counted in its time): the representation
# networks' stencils against the Gaussian pyramid's at every cell, representation.json (metrics).
$(OUT)/config-c/appearance.npy: $(VOLUME_FILE) $(OUT)/positions.npy $(OUT)/pyramid-gauss.npy | build rpnn-model-present
	@mkdir -p $(@D) && rm -f $(@D)/stages.jsonl
	rm -rf $(@D)/repnet
	$(if $(filter grid,$(REPRESENTATION)),$(call train-representation,repnet,all,$(@D)/repnet),for c in 0 1 2; do $(call train-representation,repnet-$$c,$$c,$(@D)/repnet/$$c) || exit 1; done)
	$(STAGE) stencils -- $(BIN)/query-stencils --source repnet --model $(@D)/repnet --volume $(VOLUME_FILE) --positions $(OUT)/positions.npy --quiet -o $(@D)/repnet-stencils
	$(STAGE) eval-stencils-gauss -- $(BIN)/query-stencils --source gauss --volume $(VOLUME_FILE) --positions $(OUT)/positions.npy --pyramid $(OUT)/pyramid-gauss.npy --quiet -o $(@D)/gauss
	$(STAGE) eval-representation -- $(BIN)/metrics --reference $(@D)/gauss_stencils.npy --prediction $(@D)/repnet-stencils_stencils.npy --json $(@D)/representation.json --quiet > /dev/null
	rm -f $(@D)/gauss_stencils.npy $(@D)/gauss_positions.npy $(@D)/gauss_out_shape.npy
	$(STAGE) rpnn -- $(BIN)/rpnn-predict --precision $(RPNN_PRECISION) --model $(RPNN_MODEL) --stencils $(@D)/repnet-stencils --quiet -o $@
	$(call finish-config)

# The fine-tuned variants (thesis §6): B's Gaussian stencils through m34 fine-tuned on Gaussian
# stencils, and C's representation-network stencils (kept by config-c as repnet-stencils_*.npy, the
# expensive part) through m34 fine-tuned on representation-network stencils (pipelines/models.mk).
# config-c-tuned's log lists C's stages that it reuses, so its time is that of the whole pipeline.
## config-b-tuned VOLUME=v -- B's Gaussian stencils through m34 fine-tuned on Gaussian stencils (m34-gauss)
config-b-tuned: $(OUT)/config-b-tuned/appearance.vdb $(OUT)/config-b-tuned/appearance.png
## config-c-tuned VOLUME=v -- C's representation-network stencils through m34 fine-tuned on them (m34-repnet)
config-c-tuned: $(OUT)/config-c-tuned/appearance.vdb $(OUT)/config-c-tuned/appearance.png

$(OUT)/config-c-tuned/appearance.npy: $(OUT)/config-c/appearance.npy $(RPNN_MODEL_REPNET)/weights.safetensors | build
	@mkdir -p $(@D) && rm -f $(@D)/stages.jsonl
	@test -f $(OUT)/config-c/repnet-stencils_stencils.npy || { echo "$(OUT)/config-c/repnet-stencils_stencils.npy is gone: rerun config-c (rm $(OUT)/config-c/appearance.npy)"; exit 1; }
	$(BIN)/stage reuse --from $(OUT)/config-c/stages.jsonl --skip rpnn --skip 'eval*' --log $(@D)/stages.jsonl
	$(STAGE) rpnn -- $(BIN)/rpnn-predict --precision $(RPNN_PRECISION) --model $(RPNN_MODEL_REPNET) --stencils $(OUT)/config-c/repnet-stencils --quiet -o $@
	$(call finish-config)

# After a config's appearance: its positions, and log.json from the stages' times.
define finish-config
	cp $(OUT)/positions.npy $(@D)/positions.npy
	$(BIN)/stage finish --log $(@D)/stages.jsonl --volume $(VOLUME_FILE) --quality "$(QUALITY)" -o $(@D)/log.json
endef

$(OUT)/config-%/appearance.vdb: $(OUT)/config-%/appearance.npy
	$(BIN)/to-vdb --values $< --positions $(@D)/positions.npy --like $(VOLUME_FILE) --grid-name prediction --quiet -o $@

$(OUT)/config-%/appearance.png: $(OUT)/config-%/appearance.npy
	$(BIN)/picture surface --values $< --positions $(@D)/positions.npy --shape-like $(VOLUME_FILE) --axis +z -o $@
