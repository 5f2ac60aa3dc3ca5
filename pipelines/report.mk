# Comparing Configs A–D of one volume (`make compare VOLUME=v`: out/<v>/compare.{json,md,png}) and the
# report over the five test volumes (`make report`: REPORT.md, pictures in docs/report/).
# Needs BIN, OUT, VOLUME, GENERATED_VOLUMES and `build` from the Makefile, and the configs' file
# targets from pipelines/configs.mk.

.PHONY: compare report

# The configs compared; compare reports any config whose folder is missing as not run, so
# `make compare COMPARE_CONFIGS="a b d"` compares without running C first.
COMPARE_CONFIGS ?= a b c d
COMPARE_LABEL_a := A box
COMPARE_LABEL_b := B Gauss
COMPARE_LABEL_c := C repnet
COMPARE_LABEL_d := D Monte Carlo
REPORT_VOLUMES ?= $(GENERATED_VOLUMES)
REPORT_IMAGES  ?= docs/report
REPORT_COMMA   := ,

compare: $(OUT)/compare.json $(OUT)/compare.png

# log.json is written together with appearance.npy (finish-config in configs.mk).
$(foreach c,a b c d,$(OUT)/config-$(c)/log.json): $(OUT)/config-%/log.json: $(OUT)/config-%/appearance.npy ;

# The optional inputs (the pyramid's time, Table 5.9's stencil metrics, the fine-tuned variants where
# they ran) rerun it when they change.
$(OUT)/compare.json: $(foreach c,$(COMPARE_CONFIGS),$(OUT)/config-$(c)/appearance.npy $(OUT)/config-$(c)/log.json) \
                     $(wildcard $(OUT)/pyramid-gauss.json $(OUT)/config-c/representation.json) \
                     $(wildcard $(OUT)/config-b-tuned/appearance.npy $(OUT)/config-c-tuned/appearance.npy) | build
	$(BIN)/compare --dir $(OUT) --name $(VOLUME) --quiet -o $(OUT)/compare

$(OUT)/compare.png: $(foreach c,$(COMPARE_CONFIGS),$(OUT)/config-$(c)/appearance.png) | build
	$(BIN)/picture panel $(foreach c,$(COMPARE_CONFIGS),--label "$(COMPARE_LABEL_$(c))" --image $(OUT)/config-$(c)/appearance.png) --quiet -o $@

# Every volume is compared (a failure is reported and the others go on), then REPORT.md is written
# from the compare.json files there are (a volume without one is listed as not run), and make fails
# if any comparison did. Only the first line runs under `make -n` (it calls $(MAKE), which then
# only prints); the report itself is a separate line so that `make -n report` writes nothing.
REPORT_FAILED := out/.report-failed
report: | build
	@mkdir -p out && rm -f $(REPORT_FAILED); \
	for v in $(REPORT_VOLUMES); do \
	  $(MAKE) --no-print-directory compare VOLUME=$$v || echo $$v >> $(REPORT_FAILED); \
	done
	$(BIN)/report --out out --volumes $(subst $() ,$(REPORT_COMMA),$(strip $(REPORT_VOLUMES))) --images-dir $(REPORT_IMAGES) --quiet -o REPORT.md
	@if [ -s $(REPORT_FAILED) ]; then echo "make compare failed for: $$(tr '\n' ' ' < $(REPORT_FAILED))(REPORT.md has their earlier compare.json, if any)"; rm -f $(REPORT_FAILED); exit 1; fi
