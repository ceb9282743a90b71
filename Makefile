# One virtualenv for everything; re-installed whenever pyproject.toml changes.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast lint flaky bench clean system-deps

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

## make demo: the main job on the embedded default configuration
demo: $(STAMP)
	$(BIN)/gcs demo

## make system-deps: Debian packages the tests run for real (MQTT broker, headless browser, openssl for the test
## CA), installed only if
## missing, with apt-get (with sudo when not root).  If they cannot be installed the suite still runs: the MQTT
## tests fall back to amqtt, and the browser tests fail saying that Chromium is missing.
SYSTEM_DEPS := mosquitto:/usr/sbin/mosquitto chromium:/usr/bin/chromium openssl:/usr/bin/openssl
system-deps:
	@missing=""; for dep in $(SYSTEM_DEPS); do pkg=$${dep%%:*}; bin=$${dep#*:}; \
	  if [ ! -x "$$bin" ]; then missing="$$missing $$pkg"; fi; done; \
	if [ -n "$$missing" ]; then \
	  echo "system-deps: installing$$missing with apt-get"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  { $$SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -q && \
	    $$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends$$missing; } || \
	  echo "system-deps: could not install$$missing (see above); the tests that need them will say so"; \
	else echo "system-deps: mosquitto, chromium and openssl present"; fi

## make test: the whole test suite, every layer (unit, integration, e2e, browser, sitl), four test files at a time:
## most end-to-end tests wait on simulated flights, not on the CPU, so four share the two cores (loadfile keeps
## a module's fixtures in one worker; the longest files first, in tests/conftest.py's order)
TEST_WORKERS ?= 4
test: $(STAMP) system-deps lint
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder --durations=15

## make lint: ruff's checks and its formatting (pyproject.toml [tool.ruff]); `ruff format .` fixes the latter
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

## make test-fast: the unit layer only (pure code: no sockets, no processes), on both cores: about a minute (63 s here)
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m unit -n 2 --dist loadfile --no-loadscope-reorder

## make flaky: each layer (or LAYER=...) RUNS times with as many CPU hogs as cores beside it
RUNS  ?= 5
LAYER ?= all
flaky: $(STAMP) system-deps
	$(BIN)/python bench/flaky.py --runs $(RUNS) --layer $(LAYER)

## make bench: measurements (not part of the test suite): the planner and whole offline step tables (ours
## beside a plain-numpy step), the live table, the timing of `gcs experiments all --runs 100`, g with 0, 1, 2
## spares beside the constant-A run (bench_relief.py), and FUZZ_COUNT
## hostile datagrams (10^5 by default, about 20 s at 5000/s; docs/security.md quotes FUZZ_COUNT=1000000)
FUZZ_COUNT ?= 100000
bench: $(STAMP)
	$(BIN)/python bench/bench_step.py
	$(BIN)/python bench/bench_serve.py
	$(BIN)/python bench/bench_experiments.py --only all
	$(BIN)/python bench/bench_relief.py
	$(BIN)/python bench/bench_fuzz.py --count $(FUZZ_COUNT)

## make docs: the user guide as a site, built in strict mode into build/site (any warning fails it). The CLI,
## config, MQTT-message and exit-code references are generated at every build from the code (docs/gen_reference.py);
## nothing generated is committed. Browse it with: $(BIN)/python -m mkdocs serve
.PHONY: docs
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 DISABLE_MKDOCS_2_WARNING=true $(BIN)/python -m mkdocs build --strict -d build/site

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis
