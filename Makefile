# cslam-hil: `make demo` and `make test` set up everything that is missing (Debian packages,
# .venv, the package with its C++ core) and then run. Both are idempotent: the C++ build
# directory (build/py) persists, so a second run with nothing changed rebuilds nothing.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip --disable-pip-version-check -q
BUILD_DIR := build/py
export CMAKE_BUILD_PARALLEL_LEVEL ?= 2
# A shell may tell Python not to write bytecode (PYTHONDONTWRITEBYTECODE). The test suite
# starts hundreds of Python processes (daemons, emulators, the CLI); without the caches each
# compiles the package and pytest rewrites every test module again. They go to __pycache__,
# which git ignores.
unexport PYTHONDONTWRITEBYTECODE

CPP_SOURCES := $(shell find cpp -name '*.cc' -o -name '*.h' -o -name 'CMakeLists.txt') CMakeLists.txt
PY_SOURCES := python drivers tests bench
CLANG_FORMAT_FILES := $(shell find cpp -name '*.cc' -o -name '*.h')

# The editable install maps the Python modules it saw when installed: when the set of
# module files changes (added, moved, removed), build/.pyfiles changes and make reinstalls.
$(shell mkdir -p build && find python drivers -name '*.py' | sort > build/.pyfiles.new && \
  (cmp -s build/.pyfiles.new build/.pyfiles || mv build/.pyfiles.new build/.pyfiles))

.PHONY: all setup demo test test-cpp test-py lint stubs stubs-check bench clean distclean

all: setup

# --- set-up ---------------------------------------------------------------------------

$(VENV)/.apt: .ci/apt-deps
	bash .ci/apt-deps
	@mkdir -p $(VENV) && touch $@

$(PY): | $(VENV)/.apt
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip

$(VENV)/.deps: pyproject.toml .ci/python-deps.py $(VENV)/.apt | $(PY)
	$(PY) .ci/python-deps.py pyproject.toml test > $(VENV)/requirements.txt
	$(PIP) install -r $(VENV)/requirements.txt
	touch $@

# The package itself, editable, built without isolation into the persistent build/py.
$(VENV)/.installed: $(VENV)/.deps $(CPP_SOURCES) pyproject.toml build/.pyfiles
	$(PIP) install --no-build-isolation --no-deps \
	  -Ccmake.define.CSLAM_BUILD_TESTS=ON -e .
	touch $@

setup: $(VENV)/.installed

# --- the two commands -------------------------------------------------------------------

# The main job: the emulated two-boat harbour rig end to end, then its report.
demo: setup
	$(VENV)/bin/cslam-hil doctor
	$(VENV)/bin/cslam-hil demo --out demo-out

test: setup lint stubs-check test-cpp test-py

test-cpp: setup
	ctest --test-dir $(BUILD_DIR) --output-on-failure --no-tests=error -j2

# The CPU-bound tests first, spread over every core (a file's tests stay on one worker,
# so its module fixtures are computed once); then the wall-clock ones (marked realtime by
# tests/conftest.py) one at a time, so no other test competes with their rates and
# timeouts. pytest exits 5 when it collected nothing; make treats that like any failure.
test-py: setup
	$(PY) -m pytest -m "not realtime" -n auto --dist loadfile
	$(PY) -m pytest -m realtime

# --- quality ----------------------------------------------------------------------------

lint: setup
	$(VENV)/bin/ruff check $(PY_SOURCES)
	$(VENV)/bin/ruff format --check $(PY_SOURCES)
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports
	clang-format --dry-run --Werror $(CLANG_FORMAT_FILES)

format: setup
	$(VENV)/bin/ruff format $(PY_SOURCES)
	$(VENV)/bin/ruff check --fix $(PY_SOURCES)
	clang-format -i $(CLANG_FORMAT_FILES)

# _core.pyi is generated from the built module and committed; stubs-check fails on drift.
stubs: setup
	rm -rf build/stubs
	$(VENV)/bin/pybind11-stubgen cslam_hil._core -o build/stubs --numpy-array-use-type-var
	cp build/stubs/cslam_hil/_core.pyi python/cslam_hil/_core.pyi

stubs-check: setup
	rm -rf build/stubs
	$(VENV)/bin/pybind11-stubgen cslam_hil._core -o build/stubs --numpy-array-use-type-var
	@diff -u python/cslam_hil/_core.pyi build/stubs/cslam_hil/_core.pyi || \
	  (echo "python/cslam_hil/_core.pyi is out of date: run 'make stubs' and commit it"; exit 1)

# --- benchmarks (speed goals live here, never in tests) ---------------------------------

# Reference tools only the benchmarks use (pyproject's `bench` extra).
$(VENV)/.bench-deps: pyproject.toml .ci/python-deps.py | $(VENV)/.deps
	$(PY) .ci/python-deps.py pyproject.toml bench > $(VENV)/requirements-bench.txt
	$(PIP) install -r $(VENV)/requirements-bench.txt
	touch $@

bench: setup $(VENV)/.bench-deps
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build

distclean: clean
	rm -rf $(VENV)
