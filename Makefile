# `make demo` and `make test` are the two entry points (see README). Everything installs into .venv.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# Debian packages for the Unity package's C# tests (compiled with mono's mcs, NUnit, Newtonsoft.Json; libpython3.11
# for the zenoh-c build the C# client loads in tests, see bridge/csharp_client.py).
CSHARP_PACKAGES := mono-mcs mono-runtime libnewtonsoft-json-cil-dev libnunit-cil-dev nunit-console libpython3.11

.PHONY: setup demo lint test test-fast csharp-toolchain browser-toolchain csharp-client bench bench-csharp table

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# constraints.txt pins torch to the CPU build on disk; the package itself only asks for a range
	$(BIN)/pip install -q -c constraints.txt -e '.[test]'
	touch $@

demo: setup
	$(BIN)/bcssn-sim demo $(ARGS)

csharp-toolchain:
	@dpkg -s $(CSHARP_PACKAGES) >/dev/null 2>&1 \
	  || (apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $(CSHARP_PACKAGES))

# Debian's chromium for the web viewer's browser test (tests/test_recording_browser.py: headless, software WebGL).
BROWSER_PACKAGES := chromium
browser-toolchain:
	@dpkg -s $(BROWSER_PACKAGES) >/dev/null 2>&1 \
	  || (apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $(BROWSER_PACKAGES))

# The Unity package's C# reference client against a running server: make csharp-client CONNECT=tcp/127.0.0.1:7447
CONNECT ?= tcp/127.0.0.1:7447
EPISODES ?= 1
csharp-client: setup csharp-toolchain
	@$(BIN)/bcssn-sim csharp-client --connect $(CONNECT) --episodes $(EPISODES) -- $(ARGS)

# Lint, format and types over the tree (config in pyproject.toml); `make test` runs them first, so CI fails on any.
lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

test: setup csharp-toolchain browser-toolchain lint
	$(BIN)/python -m pytest $(ARGS)

# The fast tier: lint and the tests not marked slow, csharp, browser or l5kit (markers in pyproject.toml), with no
# apt step; a few minutes. `make test` (what CI runs) stays the full suite.
FAST_TESTS := not slow and not csharp and not browser and not l5kit
test-fast: setup lint
	$(BIN)/python -m pytest -m "$(FAST_TESTS)" $(ARGS)

bench: setup
	$(BIN)/python bench/bench_raster.py --json out/bench_raster.json
	$(BIN)/python bench/bench_models.py --json out/bench_models.json
	$(BIN)/python bench/bench_closed_loop.py --json out/bench_closed_loop.json
	$(BIN)/python bench/bench_recording.py --json out/bench_recording.json
	$(BIN)/python bench/bench_planner_guard.py --json out/bench_planner_guard.json
	$(BIN)/python bench/bench_micro_batch.py --json out/bench_micro_batch.json
	$(BIN)/python bench/bench_safety.py --json out/bench_safety.json
	$(BIN)/python bench/bench_eval.py --json out/bench_eval.json

# Lockstep round trip of the Unity package's C# client against the Python reference client (needs mono).
bench-csharp: setup csharp-toolchain
	$(BIN)/python bench/bench_csharp_client.py --json out/bench_csharp_client.json

# The paper's Table 1 on our worlds, every row: expert data (perturbed), every network trained with the same
# data and the same budget (TABLE_MINUTES of one CPU thread each, two trainings at a time on two cores), each row
# evaluated closed loop on held-out seeds (one at a time, each on its many worlds: at least TABLE_MILES miles,
# about 9 episodes per mile, an exact 95 % interval on every rate) and probed for lane keeping.
# Rows: Urban Driver's four regimes of the vectorized network (issue 14; BC-perturb is also our ML Planner),
# the raster networks (BCSSN in two sizes), the rule planners, and the safety layer over the ML Planner
# (SafetyNet) and over BCSSN; then DAgger's before and after (results/dagger.md, below). `make table` starts from
# scratch: on the 2-core CPU that is about 2.5 hours of training and 12 or more of evaluation; the file rules
# below let one row be made at a time, e.g. make out/eval/bcssn-safety.json out/lane_keeping/bcssn-safety.json.
TABLE_MINUTES ?= 20
TABLE_MILES ?= 100
NETWORKS := bcssn bcssn_s resnet50 repvgg_a0 vit_tiny
REGIMES := bc bc-perturb ms-prediction urban-driver
TRAINED := $(addprefix vectorized-,$(REGIMES)) $(NETWORKS)
TABLE_ROWS := $(addprefix vectorized-,$(REGIMES)) resnet50 repvgg_a0 vit_tiny safetynet bcssn bcssn_s \
	bcssn-safety expert constant-velocity
# Row names in the table (a row without one is named by its file).
LABEL.vectorized-bc := BC (vectorized)
LABEL.vectorized-bc-perturb := BC-perturb (vectorized), our ML Planner
LABEL.vectorized-ms-prediction := MS Prediction (vectorized)
LABEL.vectorized-urban-driver := Urban Driver (vectorized)
LABEL.resnet50 := ResNet-50
LABEL.repvgg_a0 := RepVGG-A0
LABEL.vit_tiny := ViT-Tiny
LABEL.safetynet := SafetyNet (ML Planner + safety layer)
LABEL.bcssn := BCSSN (bcssn_t)
LABEL.bcssn_s := BCSSN-S (bcssn_s)
LABEL.bcssn-safety := BCSSN + safety layer
# $(call TRAIN_AT,LR,MINUTES): the table's training command at a peak learning rate and a budget
TRAIN_AT = OMP_NUM_THREADS=1 $(BIN)/bcssn-sim train --data out/data/train.zarr --val out/data/val.zarr \
	--epochs 3 --batch-size 32 --lr $(1) --loss-weights 1 30 300 --patience 3 --seed 0 \
	--max-minutes $(2) --no-progress
TRAIN := $(call TRAIN_AT,1e-3,$(TABLE_MINUTES))
ROW = $(basename $(notdir $@))
EVAL = $(BIN)/bcssn-sim eval --miles $(TABLE_MILES) --seed 0 --no-record --label "$(or $(LABEL.$(ROW)),$(ROW))"
LANE_KEEPING := $(BIN)/bcssn-sim lane-keeping --episodes 10 --seed 0
TABLE_NOTE := Ours, on the bcssn-sim mock world (episodes of the scenario suite from held-out seed 0 on, until each \
	row has at least $(TABLE_MILES) miles; dynamic ego, privileged perception); every network trained on the same 150 perturbed \
	expert episodes (seeds 1000-1149) with the same command, loss weights and budget (3 epochs or $(TABLE_MINUTES) minutes of one \
	CPU thread, whichever comes first; make table). Not the paper's numbers: the paper evaluated on l5kit with its semantic map. Collisions \
	per 1000 miles are front / side / rear / total with exact Poisson 95 % intervals (Garwood); rows whose total \
	intervals overlap are not ranked against each other; ADE/FDE are the plans against the expert's plan on the same \
	observations; lane keeping is bcssn-sim lane-keeping (the plan's lateral end point, m, per m of offset and per \
	rad of heading error from the lane; the expert's answer is the target). Our ML Planner is the vectorized network \
	trained BC-perturb, so its row is that one; SafetyNet and BCSSN + safety layer are those checkpoints behind --safety.

table: setup
	rm -rf out/data out/train out/dagger out/eval out/lane_keeping
	$(MAKE) -j2 $(foreach net,$(TRAINED),out/train/$(net)/best.safetensors)
	$(MAKE) -j1 results/table1.md results/dagger.md

out/data/train.zarr: $(VENV)/.installed
	rm -rf $@
	$(BIN)/bcssn-sim demo --planner expert --episodes 150 --seed 1000 --no-record --record-zarr $@

out/data/val.zarr: $(VENV)/.installed
	rm -rf $@
	$(BIN)/bcssn-sim demo --planner expert --episodes 5 --seed 5000 --no-record --record-zarr $@

# Checkpoints are results (the shipped one is copied from here), not intermediate files to delete.
.PRECIOUS: out/train/%/best.safetensors
out/train/vectorized-%/best.safetensors: | out/data/train.zarr out/data/val.zarr
	rm -rf out/train/vectorized-$*
	$(TRAIN) --model vectorized --regime $* --out out/train/vectorized-$*

out/train/%/best.safetensors: | out/data/train.zarr out/data/val.zarr
	rm -rf out/train/$*
	$(TRAIN) --model $* --out out/train/$*

# What each row plans with: a rule planner, a trained checkpoint, or one behind the safety layer.
ML_PLANNER := out/train/vectorized-bc-perturb/best.safetensors
out/eval/expert.json out/eval/constant-velocity.json: out/eval/%.json: $(VENV)/.installed
	$(EVAL) --planner $* --json $@

out/eval/safetynet.json: $(ML_PLANNER)
	$(EVAL) --planner safetynet --checkpoint $< --json $@

out/eval/bcssn-safety.json: out/train/bcssn/best.safetensors
	$(EVAL) --planner network --checkpoint $< --safety --json $@

# A network row plans with its own training's checkpoint, unless it names another (CHECKPOINT.ROW: DAgger's rows).
CHECKPOINT_OF = $(or $(CHECKPOINT.$(1)),out/train/$(1)/best.safetensors)
.SECONDEXPANSION:
out/eval/%.json: $$(call CHECKPOINT_OF,$$*)
	$(EVAL) --planner network --checkpoint $< --json $@

out/lane_keeping/expert.json out/lane_keeping/constant-velocity.json: out/lane_keeping/%.json: $(VENV)/.installed
	$(LANE_KEEPING) --planner $* --json $@

out/lane_keeping/safetynet.json: $(ML_PLANNER)
	OMP_NUM_THREADS=1 $(LANE_KEEPING) --planner safetynet --checkpoint $< --json $@

out/lane_keeping/bcssn-safety.json: out/train/bcssn/best.safetensors
	OMP_NUM_THREADS=1 $(LANE_KEEPING) --planner network --checkpoint $< --safety --json $@

out/lane_keeping/%.json: $$(call CHECKPOINT_OF,$$*)
	OMP_NUM_THREADS=1 $(LANE_KEEPING) --planner network --checkpoint $< --json $@

# The published figures (collisions per 1000 miles on l5kit, as the issues quote them: Urban Driver's paper for its
# four regimes, SafetyNet's for ML Planner and SafetyNet, BCSSN's for BCSSN), in a column of their own.
PAPER := --paper "BC (vectorized)=1471" --paper "BC-perturb (vectorized), our ML Planner=765 (BC-perturb); 91.5 (ML Planner)" \
	--paper "MS Prediction (vectorized)=198" --paper "Urban Driver (vectorized)=162" \
	--paper "SafetyNet (ML Planner + safety layer)=4.6" --paper "BCSSN (bcssn_t)=3.7"
results/table1.md: $(foreach row,$(TABLE_ROWS),out/eval/$(row).json out/lane_keeping/$(row).json)
	$(BIN)/bcssn-sim report $(foreach row,$(TABLE_ROWS),out/eval/$(row).json) \
	  --lane-keeping $(foreach row,$(TABLE_ROWS),out/lane_keeping/$(row).json) \
	  --by-scenario --out results/table1 --note "$(TABLE_NOTE)" $(PAPER)

# DAgger before and after with the same training minutes (issue 15). Both rows start from the table's BCSSN and train
# 2 x DAGGER_MINUTES more: `bcssn-dagger` is round 0 (DAGGER_MINUTES on the expert data) and one DAgger round (round
# 0 drives DAGGER_EPISODES episodes from seed 2000, the expert labels every 5th state it reaches, then DAGGER_MINUTES
# on the expert data plus those labels); `bcssn-no-dagger` is round 0 and DAGGER_MINUTES more on the expert data alone.
# The rows run one at a time: the collection drives worlds, which would take minutes from a training beside it.
DAGGER_MINUTES ?= 10
DAGGER_EPISODES ?= 40
DAGGER := out/dagger/bcssn-dagger
LABEL.bcssn-dagger := BCSSN + DAgger (1 round)
LABEL.bcssn-no-dagger := BCSSN, same minutes without DAgger
FINE_TUNE := $(call TRAIN_AT,3e-4,$(DAGGER_MINUTES)) --model bcssn
$(DAGGER)/round_1/best.safetensors: out/train/bcssn/best.safetensors
	rm -rf $(DAGGER)
	$(FINE_TUNE) --init-checkpoint $< --out $(DAGGER) --dagger-rounds 1 --dagger-episodes $(DAGGER_EPISODES) \
	  --dagger-label-every 5

# Round 0 is made by the DAgger run above.
out/dagger/bcssn-no-dagger/best.safetensors: $(DAGGER)/round_1/best.safetensors
	rm -rf out/dagger/bcssn-no-dagger
	$(FINE_TUNE) --init-checkpoint $(DAGGER)/round_0/best.safetensors --out out/dagger/bcssn-no-dagger

CHECKPOINT.bcssn-dagger := $(DAGGER)/round_1/best.safetensors
CHECKPOINT.bcssn-no-dagger := out/dagger/bcssn-no-dagger/best.safetensors

DAGGER_ROWS := bcssn bcssn-no-dagger bcssn-dagger
DAGGER_NOTE := Ours, on the bcssn-sim mock world, evaluated as Table 1 (at least $(TABLE_MILES) miles from held-out seed 0). \
	BCSSN (bcssn_t) is Table 1's row; the two rows below it train 2 x $(DAGGER_MINUTES) more minutes from it (lr 3e-4, \
	otherwise the table's command): with one DAgger round ($(DAGGER_EPISODES) episodes driven by round 0, every 5th state \
	labelled by the expert) or on the expert data alone (make results/dagger.md).
results/dagger.md: $(foreach row,$(DAGGER_ROWS),out/eval/$(row).json out/lane_keeping/$(row).json)
	$(BIN)/bcssn-sim report $(foreach row,$(DAGGER_ROWS),out/eval/$(row).json) \
	  --lane-keeping $(foreach row,$(DAGGER_ROWS),out/lane_keeping/$(row).json) --by-scenario --out results/dagger --note "$(DAGGER_NOTE)"

# Urban Driver's four regimes alone (issue 14): `make vectorized` trains their checkpoints with the table's data,
# command and budget (make table trains them too).
.PHONY: vectorized
vectorized: setup
	$(MAKE) -j2 $(foreach regime,$(REGIMES),out/train/vectorized-$(regime)/best.safetensors)