# Quick start: `make serve` and `make test` (each sets up .venv first when needed).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: install serve test lint typecheck clean system-deps browser-deps soak

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first and pinned: any other version pulls several GB of CUDA wheels.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,ray]'
	@touch $(STAMP)

# The lab serves with jemalloc (Debian's libjemalloc2) preloaded: under glibc's per-thread arenas
# its memory crept up job after job (freed pages kept in the arenas); jemalloc's decay gives them
# back. Looked up when a recipe runs, after system-deps installed it; empty (glibc) without it.
JEMALLOC = $(firstword $(wildcard /usr/lib/*-linux-gnu/libjemalloc.so.2))
export MALLOC_CONF ?= background_thread:true,dirty_decay_ms:1000,muzzy_decay_ms:0

system-deps:
	@# MuJoCo renders offscreen through EGL (Debian's libegl1 and libegl-mesa0); the server's allocator.
	@dpkg -s libegl1 libegl-mesa0 libjemalloc2 >/dev/null 2>&1 || { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q libegl1 libegl-mesa0 libjemalloc2; }

browser-deps:
	@# The dashboard's browser tests drive Debian's chromium (never a downloaded browser).
	@dpkg -s chromium >/dev/null 2>&1 || { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; }

install: $(STAMP) system-deps

serve: install
	LD_PRELOAD=$(JEMALLOC) $(VENV)/bin/jenga serve

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: install
	$(VENV)/bin/mypy

# the dashboard's browser test writes a screenshot of each page here
export JENGA_SCREENSHOTS ?= $(CURDIR)/data/screenshots

test: lint typecheck browser-deps
	$(VENV)/bin/pytest

# 4 sessions exploring for 10 minutes under 20 clients: throughput, errors, samples lost, memory
soak: install
	LD_PRELOAD=$(JEMALLOC) $(VENV)/bin/jenga soak --sessions 4 --clients 20 --minutes 10

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
