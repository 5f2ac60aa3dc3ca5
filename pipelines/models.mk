# The appearance models: the shipped m34 and its fine-tuned variants (thesis §5.4, §6: the RPNN is
# sensitive to small input errors, so tune it on the inputs Configs B and C give it).
#
# - `make rpnn-model`: training data from make-training-set (never the five test volumes), box
#   stencils (Config A's), m34 trained with MSE and Adam from the reference initialisation;
# - `make rpnn-model-gauss`: m34 fine-tuned on the same voxels' Gaussian stencils (Config B's);
# - `make rpnn-model-repnet`: m34 fine-tuned on representation-network stencils (Config C's): one
#   network per channel and training volume (`training-repnets`, Table 5.6, REPNET_TRAINING_BUDGET
#   seconds each), queried at the same voxels;
# - `make rpnn-heldout`: every model's error on a second training set (another seed: volumes no
#   model saw), against its Monte Carlo ground truth (eval-rpnn).

RPNN_TRAINING := out/training
RPNN_HELDOUT := out/heldout
TRAINING_REPNETS := out/training-repnets
REPNET_TRAINING_BUDGET ?= 15
FINETUNE_EPOCHS ?= 10
# A tenth of the training rate: Adam starts with empty moments, and at 1e-3 its first steps move
# every weight by about the rate, which undid m34 (training RMSE 0.05 -> 0.15 in the first epoch).
FINETUNE_LR ?= 1e-4

.PHONY: rpnn-model rpnn-model-gauss rpnn-model-repnet training-repnets rpnn-heldout

rpnn-model: $(RPNN_TRAINING)/manifest.json | build
	$(BIN)/train-rpnn --data $(RPNN_TRAINING) --epochs 30 --seed 1 --quiet -o data/models/m34

$(RPNN_TRAINING)/manifest.json: | build
	$(BIN)/make-training-set --count 24 --samples-per-volume 600 --spp 128 --seed 1 --quiet -o $(RPNN_TRAINING)

rpnn-model-gauss: $(RPNN_TRAINING)/manifest.json | build
	$(BIN)/train-rpnn --data $(RPNN_TRAINING) --source gauss --init $(RPNN_MODEL) --epochs $(FINETUNE_EPOCHS) --learning-rate $(FINETUNE_LR) --seed 1 --quiet -o $(RPNN_MODEL_GAUSS)

# One representation network per channel and training volume, trained on the voxels its stencils
# reach (the volume's sampled surface voxels), as config-c trains them for a test volume.
training-repnets: $(RPNN_TRAINING)/manifest.json | build
	@mkdir -p $(TRAINING_REPNETS)
	for v in $(RPNN_TRAINING)/volumes/*.npy; do \
	  id=$$(basename $$v .npy); \
	  test -f $(TRAINING_REPNETS)/$$id/2/weights.safetensors && continue; \
	  $(BIN)/blur-pyramid --volume $$v --quiet -o $(TRAINING_REPNETS)/$$id-pyramid.npy || exit 1; \
	  for c in 0 1 2; do \
	    $(BIN)/train-repnet volume --pyramid $(TRAINING_REPNETS)/$$id-pyramid.npy --channel $$c --config data/configs/repnet/table-5.6.json --surface $(RPNN_TRAINING)/$${id}_positions.npy --time-budget $(REPNET_TRAINING_BUDGET) --eval-every 60 --eval-cells 8192 --quiet -o $(TRAINING_REPNETS)/$$id/$$c 2>/dev/null || exit 1; \
	  done; \
	  rm -f $(TRAINING_REPNETS)/$$id-pyramid.npy $(TRAINING_REPNETS)/$$id-pyramid.json; \
	done

rpnn-model-repnet: training-repnets | build
	$(BIN)/train-rpnn --data $(RPNN_TRAINING) --source repnet --repnet-models $(TRAINING_REPNETS) --init $(RPNN_MODEL) --epochs $(FINETUNE_EPOCHS) --learning-rate $(FINETUNE_LR) --seed 1 --quiet -o $(RPNN_MODEL_REPNET)

$(RPNN_HELDOUT)/manifest.json: | build
	$(BIN)/make-training-set --count 12 --seed 2 --first 1000 --samples-per-volume 600 --spp 128 --quiet -o $(RPNN_HELDOUT)

rpnn-heldout: $(RPNN_HELDOUT)/manifest.json | build
	$(BIN)/eval-rpnn --data $(RPNN_HELDOUT) --model $(RPNN_MODEL) --source box --json $(RPNN_HELDOUT)/eval-m34-box.json --quiet
	$(BIN)/eval-rpnn --data $(RPNN_HELDOUT) --model $(RPNN_MODEL) --source gauss --json $(RPNN_HELDOUT)/eval-m34-gauss.json --quiet
	test ! -f $(RPNN_MODEL_GAUSS)/weights.safetensors || $(BIN)/eval-rpnn --data $(RPNN_HELDOUT) --model $(RPNN_MODEL_GAUSS) --source gauss --json $(RPNN_HELDOUT)/eval-m34-gauss-gauss.json --quiet
	test ! -f $(RPNN_MODEL_GAUSS)/weights.safetensors || $(BIN)/eval-rpnn --data $(RPNN_HELDOUT) --model $(RPNN_MODEL_GAUSS) --source box --json $(RPNN_HELDOUT)/eval-m34-gauss-box.json --quiet

# A fine-tuned variant's model is made on purpose (minutes of training), never as a side effect.
$(RPNN_MODEL_GAUSS)/weights.safetensors:
	@echo "no fine-tuned model in $(RPNN_MODEL_GAUSS): make rpnn-model-gauss (or give RPNN_MODEL_GAUSS=DIR)"; exit 1
$(RPNN_MODEL_REPNET)/weights.safetensors:
	@echo "no fine-tuned model in $(RPNN_MODEL_REPNET): make rpnn-model-repnet (or give RPNN_MODEL_REPNET=DIR)"; exit 1
