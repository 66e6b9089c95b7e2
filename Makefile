# The one entry point for people and CI. `make demo` and `make test` build .venv first if it is missing.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export OMP_NUM_THREADS ?= 1

.PHONY: setup demo test check lint typecheck unit integration e2e-netns bench schemas clean

setup: $(STAMP)

$(STAMP): pyproject.toml setup.py constraints.txt schemas/mavlink/rssiloc.xml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) (Python 3.11) on PATH"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@# uv installs the same pinned set as pip would, several times faster (parallel downloads and unpacking):
	@# `make demo` on a fresh machine is mostly this step. It comes from PyPI like everything else.
	$(PY) -m pip install --quiet --disable-pip-version-check $$(grep '^uv==' constraints.txt)
	$(VENV)/bin/uv pip install --quiet --python $(PY) -c constraints.txt -e '.[dev]'
	@# pip's editable build step already generated the dialect into services/runtime/_generated (git-ignored);
	@# running it again is cheap and covers a setuptools that skips build_py for editable installs
	$(PY) -m rssiloc.services.runtime.mavlink.dialect
	touch $(STAMP)

demo: setup
	$(VENV)/bin/rssiloc demo

lint: setup
	$(VENV)/bin/ruff check --no-cache rssiloc schemas services tests bench scripts setup.py
	$(VENV)/bin/mypy
	$(PY) scripts/check_walls.py

typecheck: lint

# three workers for most of the suite (services and flights mostly wait on source time: two kept ~1.4 of the 2
# cores busy), niced, and beside them
# the network namespace tests in order at normal priority: their radio is real time and a loaded neighbour starved
# it once (a history query over the 57.6 kbit/s link timed out); scripts/run_suite.sh
TEST_WORKERS ?= 3

test: setup lint
	scripts/ensure_net_tools.sh
	scripts/ensure_chromium.sh
	scripts/ensure_mavproxy.sh $(PY)
	scripts/run_suite.sh $(VENV) $(TEST_WORKERS)

unit: setup
	scripts/ensure_mavproxy.sh $(PY)
	$(VENV)/bin/pytest -q tests/unit tests/contract

# the edit loop: lint, types, unit and contract tests on the test workers, the hypothesis fuzzers left to `make test`
# (CONTRIBUTING.md gives its duration)
check: setup lint
	scripts/ensure_mavproxy.sh $(PY)
	$(VENV)/bin/pytest -q -n $(TEST_WORKERS) --durations=5 -m "not slow" tests/unit tests/contract

integration: setup
	scripts/ensure_mavproxy.sh $(PY)
	$(VENV)/bin/pytest -q -m integration

# Onboard + ground station as two hosts: network namespaces, a veth pair, tbf at 57600 bit/s (root; a few minutes).
e2e-netns: setup
	scripts/e2e_netns.sh

bench: setup
	$(PY) -m bench

schemas: setup
	$(PY) -m rssiloc.schemas.export

clean:
	rm -rf $(VENV) services/runtime/_generated .pytest_cache .mypy_cache .ruff_cache
