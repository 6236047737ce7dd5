# Each target works on a fresh machine: it creates .venv and installs what it needs (pip and apt).
PY        ?= python3.11
VENV      := .venv
BIN       := $(VENV)/bin
STAMP     := $(VENV)/.installed
APT_STAMP := $(VENV)/.apt
OUT       ?= runs/demo
# pytest workers of make test / test-slow (pytest-xdist): one per core of the 2-core machine the fast
# tier is sized for (288 s with 2, ~525 s with one); TEST_WORKERS=0 runs in one process
TEST_WORKERS ?= 2
ARGS      ?=
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test test-slow bench lint clean

$(APT_STAMP):
	@# Mesa EGL/OSMesa for offscreen MuJoCo rendering (no screen, no GPU needed).
	@if ! dpkg -s libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 >/dev/null 2>&1; then \
	  echo "installing Mesa EGL/OSMesa (apt)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 >/dev/null) \
	  || echo "warning: could not apt-get install Mesa; offscreen rendering may fail"; \
	fi
	@mkdir -p $(VENV) && touch $@

$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e '.[test,bench,ray]'
	@touch $@

demo: $(APT_STAMP) $(STAMP)
	$(BIN)/pixelpilot run illumination --out $(OUT) $(ARGS)

test: $(APT_STAMP) $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS)

test-slow: $(APT_STAMP) $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) -m slow

bench: $(APT_STAMP) $(STAMP)
	$(BIN)/python benchmarks/run_all.py

# the layers contract of pyproject.toml ([tool.importlinter]; tests/test_layers.py runs it too)
lint: $(STAMP)
	$(BIN)/lint-imports

clean:
	rm -rf $(VENV) runs .pytest_cache
