# torc: `make demo` runs the demo episode, `make test` runs lint + the whole test suite.
PY ?= $(shell command -v python3.11 || echo python3.11)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The GPU server's segmenter stack (torch, transformers, sam2; ~5 GB). GPU_STACK=0 leaves it
# out: the segmenter then starts unready and its tests are skipped, saying why.
GPU_STACK ?= 1
SAM2 := sam2==1.1.0
export MUJOCO_GL ?= egl
export PYTHONUNBUFFERED := 1

.PHONY: setup browser demo test test-hosts lint bench-bus clean

setup: $(STAMP)

$(STAMP): pyproject.toml requirements.lock requirements-gpu.lock
	@$(PY) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || \
		{ echo "torc needs Python 3.11 (set PY=/path/to/python3.11)"; exit 1; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -r requirements.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	if [ "$(GPU_STACK)" = 1 ]; then \
		$(BIN)/python -m pip install -q -c requirements.lock -r requirements-gpu.lock && \
		SAM2_BUILD_CUDA=0 $(BIN)/python -m pip install -q --no-deps --no-build-isolation $(SAM2); \
	fi
	touch $(STAMP)

demo: setup
	$(BIN)/torc demo

lint: setup
	$(BIN)/ruff check protocol services tests benchmarks
	$(BIN)/ruff format --check protocol services tests benchmarks
	$(BIN)/mypy

# The console's browser tests drive Debian's chromium (Playwright cannot download one here).
browser:
	@command -v chromium >/dev/null || { \
		if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
			echo "installing Debian's chromium for the console's browser tests"; \
			apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; \
		else \
			echo "the console's browser tests need chromium: sudo apt-get install chromium"; exit 1; \
		fi; }

test: lint browser
	$(BIN)/python -m pytest -q

# Two hosts for real (root): network namespaces, a secured router, the robot-PC and
# GPU-server manifests, an episode across them with the link cut for 5 s. `make test`
# runs these too; this target runs them alone.
test-hosts: setup
	$(BIN)/python -m pytest -q tests/security/test_two_host_episode.py tests/security/test_two_hosts.py

bench-bus: setup
	$(BIN)/python -m benchmarks.bus_roundtrip

clean:
	rm -rf $(VENV) out .pytest_cache
