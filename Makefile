# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench setup clean blender

$(STAMP): pyproject.toml
	@bash scripts/ensure-system-packages.sh
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test,gui,vision,bridges,postgres,dataset]"
	@# numba compiles on first use: compile now, so the first demo does not start minutes late
	$(BIN)/vhand warmup
	@touch $(STAMP)

setup: $(STAMP)

# `make demo` ends 30 s after its first pose (the two-handed BOOK in 2 s, recorded with both
# hands, one 22.8 s pass through A ... GREEN, BOOK again and the first letters of the next pass;
# the warm-up before it is not counted); `make demo ARGS=` runs until Ctrl-C,
# `make demo ARGS="--seconds 120 --headless"` passes any flags.
DEMO_ARGS := $(if $(filter undefined,$(origin ARGS)),--seconds 30,$(ARGS))

demo: $(STAMP)
	$(BIN)/vhand demo $(DEMO_ARGS)

# The Khronos glTF-Validator for the glTF export test (skipped where npm is missing).
GLTF_VALIDATOR := .cache/node/node_modules/gltf-validator/package.json
$(GLTF_VALIDATOR):
	@command -v npm >/dev/null && npm install -s --no-audit --no-fund --prefix .cache/node \
		gltf-validator@2.0.0-dev.3.10 || echo "gltf-validator not installed (no npm?): its test is skipped" >&2

test: $(STAMP) $(GLTF_VALIDATOR)
	$(BIN)/python -m pytest -q $(TEST_ARGS)

# Blender's bpy (pyproject's `blender` extra) in its own venv, for the BVH import test: bpy
# pins its own numpy. The test finds .venv-bpy, or the interpreter in $VHAND_BPY_PYTHON.
blender:
	@test -x .venv-bpy/bin/python || $(PYTHON) -m venv .venv-bpy
	.venv-bpy/bin/python -m pip install -q "bpy>=4.0,<6"

lint: $(STAMP)
	$(BIN)/ruff check vhand_live tests bench
	$(BIN)/ruff format --check vhand_live tests bench
	$(BIN)/mypy

# every bench's JSON line is also kept in .cache/bench.jsonl, which bench/table.py turns into
# the README's performance table
bench: $(STAMP)
	@mkdir -p .cache && : > .cache/bench.jsonl
	@for f in $(filter-out bench/table.py bench/baseline_module.py,$(wildcard bench/*.py)); do echo "== $$f" >&2; \
		$(BIN)/python $$f > .cache/bench.out || exit 1; \
		cat .cache/bench.out; cat .cache/bench.out >> .cache/bench.jsonl; done
	@$(BIN)/python bench/table.py .cache/bench.jsonl

clean:
	rm -rf $(VENV) .venv-bpy .cache .pytest_cache .mypy_cache .ruff_cache
