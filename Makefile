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

.DEFAULT_GOAL := help
.PHONY: help build run volumes pyramid surface config-a config-b config-c config-d rpnn-model rpnn-model-present test bench update-golden venv clean

help:
	@echo "make run [VOLUME=v]          build, generate the volumes, Configs A, B, D of v (default sphere5mm9) and their comparison table"
	@echo "make test                    all tests (creates .venv with numpy/scipy for the independent checks)"
	@echo "make volumes                 the five generated volumes in data/volumes/"
	@echo "make pyramid VOLUME=v KERNEL=gauss|box   out/v/pyramid-KERNEL.npy"
	@echo "make surface VOLUME=v        out/v/{positions,faces,normals}.npy"
	@echo "make config-d VOLUME=v [QUALITY=draft] [SPP=n]   Monte Carlo ground truth: out/v/config-d/"
	@echo "make config-a|b|c VOLUME=v [QUALITY=draft] [RPNN_MODEL=DIR]   box / Gaussian / representation-network stencils -> RPNN"
	@echo "                             a config reruns when its inputs or its settings change (out/v/config-x/settings.txt)"
	@echo "make compare VOLUME=v        Tables 5.9, 5.10, A/B/C vs D, speed against error: out/v/compare.{json,md,png}"
	@echo "make report                  compare for all five volumes and REPORT.md (pictures in docs/report/)"
	@echo "make config-b-tuned VOLUME=v  B's Gaussian stencils through m34 fine-tuned on Gaussian stencils (m34-gauss)"
	@echo "make config-c-tuned VOLUME=v  C's representation-network stencils through m34 fine-tuned on them (m34-repnet)"
	@echo "make rpnn-model-gauss        m34 fine-tuned on the training set's Gaussian stencils: data/models/m34-gauss"
	@echo "make rpnn-model-repnet       m34 fine-tuned on representation-network stencils (trains training-repnets first)"
	@echo "make training-repnets        one representation network per channel and training volume: out/training-repnets/"
	@echo "make rpnn-heldout            the models' error on 24 held-out volumes (another seed) against Monte Carlo"
	@echo "make rpnn-training-set       the appearance model's training set: 8 parts of 40 volumes in out/training/ (make -j2 for two at once)"
	@echo "make rpnn-model              the training set and the appearance model data/models/m34 (with its learning curves)"
	@echo "make rpnn-model-resume       continue an interrupted make rpnn-model from its latest checkpoint (same weights as one run)"
	@echo "make rpnn-curves             the learning curves of data/models/m34: docs/images/m34-learning-curves.png"
	@echo "make rpnn-study              spp against voxels at equal Monte Carlo time, and the losses, scored on the held-out set"
	@echo "make bench                   benchmarks (pyramid voxels/s against scipy)"
	@echo "make update-golden           regenerate the golden files on purpose"
	@echo "make build                   the tools (cargo build --release); every target above builds them first"
	@echo "make venv                    .venv with numpy, scipy, flip-evaluator for the independent checks"
	@echo "make clean                   remove out/"
	@echo "BIN=DIR                      with any target: run the tools already built in DIR, build nothing"

# `build` brings the tools in target/release up to date. BIN=DIR on the command line runs the tools
# already built in DIR and builds nothing (the tests pass cargo's own), so `make -q` can say whether
# the outputs are up to date.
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

# The main job on the bundled default: Configs A, B and D of VOLUME and their comparison, ending with
# the comparison table and the picture's path (Config C trains networks for minutes: make config-c).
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

venv: $(PYTHON)

test: $(PYTHON)
	PRINTVOL_PYTHON=$(abspath $(PYTHON)) cargo test --release --workspace

update-golden:
	UPDATE_GOLDEN=1 cargo test --release --workspace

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

clean:
	rm -rf out
