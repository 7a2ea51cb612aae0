# knitcap: `make demo` runs the main job end to end, `make test` runs the tests.
# Both create the virtual environment .venv and install what they need.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: demo test lint format bench clean system-deps

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[all,dev]'
	@touch $(STAMP)

# Debian packages the tests need: chromium for the console's browser test, the EGL software
# renderer for MuJoCo's offscreen video. Installed only when missing.
system-deps:
	@bash scripts/system-deps.sh

demo: $(STAMP)
	$(BIN)/knitcap demo --out out

test: $(STAMP) system-deps
	$(BIN)/ruff check knitcap tests benchmarks
	$(BIN)/ruff format --check knitcap tests benchmarks
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check knitcap tests benchmarks
	$(BIN)/ruff format --check knitcap tests benchmarks

format: $(STAMP)
	$(BIN)/ruff format knitcap tests benchmarks
	$(BIN)/ruff check --fix knitcap tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py --out benchmarks/results

clean:
	rm -rf $(VENV) out .pytest_cache
