# Comparing Configs A–D of one volume (`make compare VOLUME=v`: out/<v>/compare.{json,md,png}) and the
# report over the five test volumes (`make report`: REPORT.md, pictures in docs/report/, the sides
# figure of SIDES_VOLUMES too).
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

## compare VOLUME=v -- Tables 5.9, 5.10, A/B/C vs D, speed against error, ΔE maps: out/v/compare.{json,md,png}
compare: $(OUT)/compare.json $(OUT)/compare.png

# log.json is written together with appearance.npy (finish-config in configs.mk).
$(foreach c,a b c d,$(OUT)/config-$(c)/log.json): $(OUT)/config-%/log.json: $(OUT)/config-%/appearance.npy ;

# The optional inputs (the pyramid's time, Table 5.9's stencil metrics, the fine-tuned variants where
# they ran) rerun it when they change.
$(OUT)/compare.json: $(foreach c,$(COMPARE_CONFIGS),$(OUT)/config-$(c)/appearance.npy $(OUT)/config-$(c)/log.json) \
                     $(wildcard $(OUT)/pyramid-gauss.json $(OUT)/config-c/representation.json) \
                     $(wildcard $(OUT)/config-b-tuned/appearance.npy $(OUT)/config-c-tuned/appearance.npy) | build
	$(BIN)/compare --dir $(OUT) --name $(VOLUME) --quiet -o $(OUT)/compare

# The comparison figure (picture compare): each config's appearance seen from +z, enlarged to at least
# 400 px, and under each of A, B, C its ΔE2000 against D per surface voxel with the colour bar (0 to
# 10, larger drawn as 10); D last. Made from the configs' appearance.npy, so it reruns no config.
# Without D in COMPARE_CONFIGS only the appearance row is drawn.
$(OUT)/compare.png: $(foreach c,$(COMPARE_CONFIGS),$(OUT)/config-$(c)/appearance.npy) $(OUT)/positions.npy | build
	$(BIN)/picture compare --positions $(OUT)/positions.npy --shape-like $(VOLUME_FILE) \
	  $(if $(filter d,$(COMPARE_CONFIGS)),--reference "$(COMPARE_LABEL_d)=$(OUT)/config-d/appearance.npy") \
	  $(foreach c,$(filter-out d,$(COMPARE_CONFIGS)),--config "$(COMPARE_LABEL_$(c))=$(OUT)/config-$(c)/appearance.npy") \
	  --title "$(VOLUME), seen from +z" --quiet -o $@

# One volume from several sides (picture sides), a row per config of SIDES_CONFIGS: out/<v>/sides.png.
# `make report` makes it for SIDES_VOLUMES; the report copies it to docs/report/<v>-sides.png.
SIDES_CONFIGS ?= d a
SIDES ?= +x,-x,+y,-y,+z
SIDES_VOLUMES ?= sphere5mm9
$(OUT)/sides.png: $(foreach c,$(SIDES_CONFIGS),$(OUT)/config-$(c)/appearance.npy) $(OUT)/positions.npy | build
	$(BIN)/picture sides --positions $(OUT)/positions.npy --shape-like $(VOLUME_FILE) \
	  $(foreach c,$(SIDES_CONFIGS),--config "$(COMPARE_LABEL_$(c))=$(OUT)/config-$(c)/appearance.npy") \
	  --sides=$(SIDES) --min-size 360 --title "$(VOLUME) seen from $(subst $(REPORT_COMMA),$(REPORT_COMMA) ,$(SIDES))" --quiet -o $@

# Every volume is compared (a failure is reported and the others go on), then REPORT.md is written
# from the compare.json files there are (a volume without one is listed as not run), and make fails
# if any comparison did. Only the first line runs under `make -n` (it calls $(MAKE), which then
# only prints); the report itself is a separate line so that `make -n report` writes nothing.
REPORT_FAILED := out/.report-failed
# D's spp per volume at full quality, as VOLUME=SPP words (a volume not listed gets SPP, 512). The
# slabs' D runs at 4 096 spp or more: at 512 its noise alone was 2.6-4.6 ΔE2000, above the 2.5 that
# the predictions are held to, so it could neither meet nor miss it (README). Where A's ΔE2000
# against D at 4 096 was within D's noise of 2.5, D runs longer: colorchecker at 16 384 (24 min),
# edge at 8 192 (42 min). The sphere at 4 096 (37 min): at 512 its A was 2.498 from D.
REPORT_D_SPP ?= edge=8192 checker=4096 stripes=4096 colorchecker=16384 sphere5mm9=4096
REPORT_D_SPP_USED := $(if $(filter full,$(QUALITY)),$(REPORT_D_SPP))
## report -- compare for all five volumes and REPORT.md (pictures in docs/report/)
report: | build
	@mkdir -p out && rm -f $(REPORT_FAILED); \
	for v in $(REPORT_VOLUMES); do \
	  spp=$$(for w in $(REPORT_D_SPP_USED); do case $$w in "$$v="*) echo "$${w#*=}";; esac; done); \
	  $(MAKE) --no-print-directory compare VOLUME=$$v $${spp:+SPP=$$spp} || echo $$v >> $(REPORT_FAILED); \
	  case " $(SIDES_VOLUMES) " in *" $$v "*) \
	    $(MAKE) --no-print-directory out/$$v/sides.png VOLUME=$$v $${spp:+SPP=$$spp} || echo $$v >> $(REPORT_FAILED);; \
	  esac; \
	done
	$(BIN)/report --out out --volumes $(subst $() ,$(REPORT_COMMA),$(strip $(REPORT_VOLUMES))) --images-dir $(REPORT_IMAGES) --quiet -o REPORT.md
	@if [ -s $(REPORT_FAILED) ]; then echo "make compare failed for: $$(tr '\n' ' ' < $(REPORT_FAILED))(REPORT.md has their earlier compare.json, if any)"; rm -f $(REPORT_FAILED); exit 1; fi
