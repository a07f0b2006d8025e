# VLC Critic. `make demo` and `make test` install what they need themselves.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: install demo test test-all lint proto lock bench-datagen clean

install: $(STAMP)

# Re-runs when the lock or a package definition changes; otherwise a no-op.
$(STAMP): requirements.lock client/pyproject.toml service/pyproject.toml trainer/pyproject.toml scripts/install-system-deps.sh
	scripts/install-system-deps.sh
	@$(PYTHON) -c 'import sys; assert (3, 10) <= sys.version_info[:2] < (3, 14), "need Python 3.10-3.13 (metaworld), found " + sys.version' 
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip uv
	$(VENV)/bin/uv pip install --python $(PY) -q -r requirements.lock
	touch $@

demo: install
	$(VENV)/bin/vlc-datagen --tasks reach-v3,drawer-open-v3 --successes 2 --failures 2 --out runs/demo-data
	$(PY) -m vlc_trainer.data.preview runs/demo-data
	@echo "demo data: runs/demo-data (format: README.md); look at the frames in runs/demo-data/preview.png"

test: install
	$(PY) -m pytest -m "not slow" tests

test-all: install
	$(PY) -m pytest tests

lint: install
	$(VENV)/bin/ruff check client service trainer tests scripts
	$(VENV)/bin/ruff format --check client service trainer tests scripts

# Regenerate the committed protobuf code from proto/ (test: tests/proto/test_generated.py).
proto: install
	$(PY) scripts/gen_proto.py

# Re-pin requirements.lock from requirements.in (then `make install`).
lock: install
	$(VENV)/bin/uv pip compile -q requirements.in -o requirements.lock --python $(PY)

bench-datagen: install
	$(VENV)/bin/vlc-bench datagen

clean:
	rm -rf $(VENV) runs .pytest_cache
