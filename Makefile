# VLC Critic. `make demo` and `make test` install what they need themselves.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: install install-browser install-lerobot screenshot demo demo-data test test-all lint proto lock bench-datagen bench-train bench-tower bench-serve bench-actor bench-optimize serve model model-hardened model-cards device-wheels clean

install: $(STAMP)

# Re-runs when the lock or a package definition changes; otherwise a no-op.
$(STAMP): requirements.lock client/pyproject.toml service/pyproject.toml trainer/pyproject.toml scripts/install-system-deps.sh scripts/apt-install.sh
	scripts/install-system-deps.sh
	@$(PYTHON) -c 'import sys; assert (3, 10) <= sys.version_info[:2] < (3, 14), "need Python 3.10-3.13 (metaworld), found " + sys.version' 
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip uv
	$(VENV)/bin/uv pip install --python $(PY) -q -r requirements.lock
	touch $@

# The whole product for a few minutes: vlc-server + two SAC actors over the bus, runs/demo.rrd.
demo: install
	$(PY) scripts/demo.py

# A small dataset (8 episodes) and a contact sheet of its frames.
demo-data: install
	$(VENV)/bin/vlc-datagen --tasks reach-v3,drawer-open-v3 --successes 2 --failures 2 --out runs/demo-data
	$(PY) -m vlc_trainer.data.preview runs/demo-data
	@echo "demo data: runs/demo-data (format: docs/data.md); look at the frames in runs/demo-data/preview.png"

# The quick tier: every test not marked `slow` (real actor runs, benches, the demo, DDP, the browser),
# in TEST_WORKERS pytest-xdist processes (much of a test's time is spent waiting on the processes and
# sessions it starts, so two overlap well on two cores); `make test TEST_WORKERS=0` runs it in one.
TEST_WORKERS ?= 2
test: install
	$(PY) -m pytest -m "not slow" -n $(TEST_WORKERS) tests

# Debian's chromium and playwright-core (tests/browser), for the browser check of the Rerun view.
install-browser:
	scripts/install-browser-deps.sh

# The browser check, keeping its screenshot of the live Rerun view for the README.
screenshot: install install-browser
	VLC_SCREENSHOT_OUT=docs/rerun-view.png $(PY) -m pytest tests/browser -p no:cacheprovider

# LeRobot 0.4.4 in .lerobot/, on top of the venv (its pins clash with ours), for the LeRobot round-trip test.
install-lerobot: install
	scripts/install-lerobot.sh

test-all: install install-browser install-lerobot
	$(PY) -m pytest tests

lint: install
	$(VENV)/bin/ruff check client service trainer tests scripts examples
	$(VENV)/bin/ruff format --check client service trainer tests scripts examples

# Regenerate the committed protobuf code from proto/ (test: tests/proto/test_generated.py).
proto: install
	$(PY) scripts/gen_proto.py

# Re-pin requirements.lock from requirements.in (then `make install`).
lock: install
	$(VENV)/bin/uv pip compile -q requirements.in -o requirements.lock --python $(PY)

bench-datagen: install
	$(VENV)/bin/vlc-bench datagen

bench-train: install
	$(VENV)/bin/vlc-bench train

bench-tower: install
	$(VENV)/bin/vlc-bench tower

bench-serve: install
	$(VENV)/bin/vlc-bench serve

bench-actor: install
	$(VENV)/bin/vlc-bench actor

# What a planner makes of the shipped in-domain critic on the evaluation scenes (hours; docs/optimize.md).
bench-optimize: install
	$(VENV)/bin/vlc-bench optimize --checkpoint models/vlc-mw50 --summary docs/bench-optimize.json

# The critic with its defaults (models/vlc-mw50, CPU, loopback); Ctrl-C stops it.
serve: install
	$(VENV)/bin/vlc-server

# The shipped checkpoints, from scratch (CPU-sized recipe; BENCHMARKS.md has the time of each step).
# models/vlc-mw50: all 50 tasks, for serving. models/vlc-mw40: MW10 held out, for the held-out figures.
# The frozen EfficientNet-Lite0 tower runs once per frame of each dataset (vlc-features, the two
# datasets side by side on one core each); the trainings then run only the temporal model on the
# cached features, side by side. MW50 shows its progress bar; MW40 writes runs/train-mw40.log.
TRAIN_DATA ?= data/mw50-paper
EVAL_DATA ?= data/mw50-eval10
BIN := $(VENV)/bin
TOWER := efficientnet-lite0
# vlc-train's defaults are the recipe (the paper's loss with the noisy policy's failures as
# negatives: the expert-stopped episodes cost 11 points of held-out selection, models/README.md;
# the data still makes them, as the paper's counts), so it takes only the data and one thread.
# One definition of each command's arguments, for make model and the recipe the cards quote.
TRAIN_DATAGEN := --tasks mw50 --successes 40 --failures 32 --stopped 8 --seed 0 --out $(TRAIN_DATA)
EVAL_DATAGEN := --tasks mw50 --scenes 10 --successes 10 --failures 50 --frame-stride 4 --seed 1 --out $(EVAL_DATA)
TRAIN_ARGS := --data $(TRAIN_DATA) --threads 1
eval_args = --checkpoint models/vlc-$(1) --data $(EVAL_DATA) --tasks $(2) --out models/vlc-$(1) --name eval-$(2)
TRAIN := $(BIN)/vlc-train $(TRAIN_ARGS)
model: install
	$(BIN)/vlc-datagen $(TRAIN_DATAGEN)
	$(BIN)/vlc-datagen $(EVAL_DATAGEN)
	$(BIN)/vlc-features --data $(EVAL_DATA) --image-encoder $(TOWER) --threads 1 --no-progress & ev=$$!; \
	  $(BIN)/vlc-features --data $(TRAIN_DATA) --image-encoder $(TOWER) --threads 1 || { kill $$ev; exit 1; }; \
	  wait $$ev || { echo "make model: vlc-features on $(EVAL_DATA) failed"; exit 1; }
	@mkdir -p runs && echo "make model: training MW40 in the background (tail -f runs/train-mw40.log) beside MW50"
	$(TRAIN) --tasks mw40 --out runs/train-mw40 > runs/train-mw40.log 2>&1 & mw40=$$!; \
	  $(TRAIN) --tasks mw50 --out runs/train-mw50 || { kill $$mw40; exit 1; }; \
	  wait $$mw40 || { echo "make model: the MW40 training failed: runs/train-mw40.log"; exit 1; }
	for set in mw50 mw40; do \
	  mkdir -p models/vlc-$$set && rm -rf models/vlc-$$set/hardening; \
	  cp runs/train-$$set/best/{config.json,model.safetensors,captions.safetensors} runs/train-$$set/train.json models/vlc-$$set/; \
	  $(BIN)/vlc-eval $(call eval_args,$$set,$$set) || exit 1; \
	done
	$(BIN)/vlc-eval $(call eval_args,mw40,mw10)
	$(MAKE) --no-print-directory model-cards

# The shipped vlc-mw50, after make model: its critic hardened against its own optimum (docs/optimize.md).
# Two caption-tuned rounds of vlc-harden on 3 fresh mining scenes per round of 6 tasks, each round's
# per-caption gate putting back every caption whose own gate-set figures fell by more than 0.1; then
# the start retrained once on everything the rounds mined with the deep caption adapter (more room per
# caption), and scripts/caption_gate.py keeps each caption's deep rows where they hold on the gate
# set, else the rounds' token offset where that holds, else none; the evaluation and the card as
# make model's (BENCHMARKS.md: about 1.5 h of rounds on two cores).
# The rounds' search is not bit-for-bit repeatable (spawned workers), so a rerun makes a critic of
# this recipe, not necessarily the shipped version.
HARDEN_START := runs/train-mw50/best
LOOP_DATA := data/mw50-loop
GATE_DATA := data/mw50-gate2
LOOP_DATAGEN := --tasks mw50 --successes 4 --failures 4 --stopped 0 --seed 0 --out $(LOOP_DATA)
GATE_DATAGEN := --tasks mw50 --scenes 2 --successes 2 --failures 10 --frame-stride 4 --seed 2 --out $(GATE_DATA)
HARDEN_TASKS := door-close-v3 drawer-open-v3 drawer-close-v3 window-open-v3 handle-press-v3 coffee-button-v3
HARDEN_ARGS := --checkpoint $(HARDEN_START) --data $(LOOP_DATA) --out runs/harden-ship --rounds 2 \
  --scenes-per-round 3 --mine-tasks $(HARDEN_TASKS) --objectives critic critic+sparse --generations 5 --workers 2 \
  --round.steps-per-round 300 --round.tune captions --round.caption-lr 0.01 \
  --round.gate-data $(GATE_DATA) --round.gate-selection-margin 1.0 --round.caption-gate-margin 0.1
DEEP_RETRAIN_ARGS := --retrain-steps 600 --round.tune captions-deep --round.caption-gate-margin None
CAPTION_GATE_ARGS := runs/harden-ship/retrained --start $(HARDEN_START) --gate-data $(GATE_DATA) \
  --margin 0.1 --fallback runs/harden-ship/published/round-0002 --save runs/caption-gate/ship
model-hardened: install
	@test -f $(HARDEN_START)/model.safetensors || { echo "make model-hardened: run make model first (it needs $(HARDEN_START))"; exit 1; }
	$(BIN)/vlc-datagen $(LOOP_DATAGEN)
	$(BIN)/vlc-datagen $(GATE_DATAGEN)
	for data in $(LOOP_DATA) $(GATE_DATA); do $(BIN)/vlc-features --data $$data --image-encoder $(TOWER) || exit 1; done
	$(BIN)/vlc-harden $(HARDEN_ARGS)
	$(BIN)/vlc-harden $(HARDEN_ARGS) $(DEEP_RETRAIN_ARGS)
	rm -rf runs/caption-gate/ship && $(PY) scripts/caption_gate.py $(CAPTION_GATE_ARGS)
	cp runs/caption-gate/ship/{config.json,model.safetensors,captions.safetensors} models/vlc-mw50/
	mkdir -p models/vlc-mw50/hardening && cp runs/harden-ship/rounds.jsonl runs/harden-ship/retrained.json runs/caption-gate/ship/caption-gate.json models/vlc-mw50/hardening/
	$(BIN)/vlc-eval $(call eval_args,mw50,mw50)
	$(MAKE) --no-print-directory model-cards

# The model cards from the checkpoints, evaluations and runs above (models/notes-*.md: the remarks).
model-cards: install
	for set in mw50 mw40; do \
	  recipe=$$(sed "s/SET/$$set/g" <<< "$$MODEL_RECIPE"); \
	  [ $$set = mw40 ] && recipe+=$$'\n'"$$MW10_RECIPE"; \
	  [ -d models/vlc-$$set/hardening ] && recipe+=$$'\n'"$$HARDEN_RECIPE"; \
	  $(PY) -m vlc_trainer.model_card models/vlc-$$set --run runs/train-$$set --recipe "$$recipe" --notes models/notes-$$set.md; \
	done

# What the model cards quote as their recipe (SET: mw50 or mw40).
define MODEL_RECIPE
# make model runs all of this, the two trainings side by side (BENCHMARKS.md: its time here)
vlc-datagen $(TRAIN_DATAGEN)
vlc-datagen $(EVAL_DATAGEN)
vlc-features --data $(TRAIN_DATA) --image-encoder $(TOWER)
vlc-features --data $(EVAL_DATA) --image-encoder $(TOWER)
vlc-train $(TRAIN_ARGS) --tasks SET --out runs/train-SET
vlc-eval $(call eval_args,SET,SET)
endef
MW10_RECIPE := vlc-eval $(call eval_args,mw40,mw10)
define HARDEN_RECIPE
# then make model-hardened (BENCHMARKS.md: its time here)
vlc-datagen $(LOOP_DATAGEN)
vlc-datagen $(GATE_DATAGEN)
vlc-features --data $(LOOP_DATA) --image-encoder $(TOWER)
vlc-features --data $(GATE_DATA) --image-encoder $(TOWER)
vlc-harden $(HARDEN_ARGS)
vlc-harden $(HARDEN_ARGS) $(DEEP_RETRAIN_ARGS)
python scripts/caption_gate.py $(CAPTION_GATE_ARGS)
vlc-eval $(call eval_args,mw50,mw50)
endef
export MODEL_RECIPE MW10_RECIPE HARDEN_RECIPE

# The wheels and GL libraries scripts/device-rl.sh and device-serve.sh carry to a GPU machine (see those scripts).
device-wheels: install
	scripts/device-wheels.sh

clean:
	rm -rf $(VENV) runs .pytest_cache
