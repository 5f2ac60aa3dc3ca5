# Foundation stages: generated volumes, blur pyramids, surface voxels. The pyramids and the surface
# voxels append their time and peak memory to out/<v>/stages.jsonl (the stage tool), as the configs'
# stages do to their own.

# A volume is data/volumes/<v>.npy (+ .json sidecar) or data/volumes/<v>_discrete_volume.gz.
VOLUME_FILE := $(firstword $(wildcard data/volumes/$(VOLUME).npy data/volumes/$(VOLUME)_discrete_volume.gz))
ifeq ($(VOLUME_FILE),)
  ifneq ($(filter $(GENERATED_VOLUMES) tile%,$(VOLUME)),)
    VOLUME_FILE := data/volumes/$(VOLUME).npy
  endif
endif

## volumes -- the five generated volumes in data/volumes/
volumes: $(foreach v,$(GENERATED_VOLUMES),data/volumes/$(v).npy)

data/volumes/%.npy: | build
	$(BIN)/make-volumes --only $* --out-dir data/volumes --quiet

# The print-sized tiles tile<X>x<Y>x<Z> (mm): white, the colour checker's pattern in the top 0.5 mm.
data/volumes/tile%.npy: | build
	$(BIN)/make-volumes --tile $* --out-dir data/volumes --quiet

## pyramid VOLUME=v KERNEL=gauss|box -- out/v/pyramid-KERNEL.npy
pyramid: $(OUT)/pyramid-$(KERNEL).npy

$(OUT)/pyramid-%.npy: $(VOLUME_FILE) | build
	@test -n "$(VOLUME_FILE)" || { echo "no volume '$(VOLUME)' in data/volumes/"; exit 1; }
	@mkdir -p $(OUT)
	$(BIN)/stage run --log $(OUT)/stages.jsonl --name pyramid-$* -- $(BIN)/blur-pyramid --volume $(VOLUME_FILE) --kernel $* --quiet -o $@

## surface VOLUME=v -- out/v/{positions,faces,normals}.npy
surface: $(OUT)/positions.npy

$(OUT)/positions.npy: $(VOLUME_FILE) | build
	@test -n "$(VOLUME_FILE)" || { echo "no volume '$(VOLUME)' in data/volumes/"; exit 1; }
	@mkdir -p $(OUT)
	$(BIN)/stage run --log $(OUT)/stages.jsonl --name surface -- $(BIN)/surface-voxels --volume $(VOLUME_FILE) --quiet -o $(OUT)

# Settings stamps: $(call settings-stamp,FILE,TEXT) makes a rule for FILE, a file holding the one line
# TEXT (a stage's effective settings). FILE is out of date only when its text differs from TEXT: then
# it has the prerequisite FORCE and its recipe rewrites it, replacing it only when the content changed
# (the usual compare-before-replace). Targets that depend on FILE therefore rerun exactly when a setting
# changed, and `make -q` / `make -n` see it too (the comparison happens when make reads this file).
.PHONY: FORCE
FORCE:

same-text = $(and $(findstring $(1),$(2)),$(findstring $(2),$(1)))

define settings-stamp
$(1): $(if $(call same-text,$(file <$(1)),$(2)),,FORCE)
	@mkdir -p $$(@D)
	@printf '%s\n' '$(2)' > $$@.tmp && if cmp -s $$@.tmp $$@; then rm -f $$@.tmp; else mv -f $$@.tmp $$@; fi
endef
