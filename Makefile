# One-command set-up, test, run and bench for the forging cell.
#   make run    set up everything, then run the paper's experiments in the simulated cell
#   make test   set up everything, then run the whole test suite
#   make setup  only the set-up (.venv, pinned requirements, colcon build into install/)
#   make bench  set up, then run the benchmarks into results/bench.json
#   make faults set up, then run the fault campaign into results/latest/faults.json
# Every step is skipped when it is already up to date.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
VPY := $(VENV)/bin/python
SRC_PATH := src/hammer_msgs_py:src/hammer_plant:src/hammer_sensors:src/hammer_control
REQ_STAMP := $(VENV)/.requirements-installed
BUILD_STAMP := install/.colcon-built
SOURCES := $(shell find src -type f \( -name '*.py' -o -name 'package.xml' -o -name 'setup.cfg' -o -name '*.yaml' -o -path '*/static/*' \) -not -path '*/__pycache__/*' 2>/dev/null) $(wildcard src/*/resource/*)
# Localhost-only discovery for anything make starts, unless the environment or the command
# line says otherwise: make run ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (docs/DEPLOYMENT.md).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export MPLBACKEND ?= Agg

.PHONY: setup browser postgres layers test run bench faults docs results-doc tune robustness clean help hmi-screenshots

help:
	@sed -n '2,8p' Makefile

setup: $(BUILD_STAMP)

# The operator page's test (test/test_hmi_browser.py) drives Debian's Chromium through its
# driver, and the cross-host test (test/test_cell_across_hosts.py) makes network namespaces
# with iproute2's `ip` (as root only: elsewhere it skips).  make test (not make run) installs
# what is missing when make runs as root (as CI does), else a clear stop for the browser.
BROWSER_FILES := /usr/bin/chromium /usr/bin/chromedriver
browser:
	@pkgs=""; for f in $(BROWSER_FILES); do [ -x $$f ] || pkgs="chromium chromium-driver"; done; \
	if [ "$$(id -u)" = 0 ] && ! command -v ip >/dev/null && [ ! -x /usr/sbin/ip ] && [ ! -x /sbin/ip ]; then \
		pkgs="$$pkgs iproute2"; \
	fi; \
	if [ -z "$$pkgs" ]; then exit 0; fi; \
	if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "apt-get install $$pkgs (for the browser and cross-host tests)"; \
		mkdir -p build; \
		(apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$pkgs) \
			>build/apt.out 2>&1 || { cat build/apt.out; exit 1; }; \
	else \
		echo "make: the operator page's test needs Chromium and its driver ($(BROWSER_FILES))." >&2; \
		echo "  Install them as root, then run make again:  apt-get install -y chromium chromium-driver" >&2; \
		exit 1; \
	fi

# The records tests (test/test_records_*.py) run against SQLite and a real PostgreSQL server:
# as root (as CI runs), make test installs postgresql when it is missing and starts a private
# cluster in build/pg, run by the postgres user, on a Unix socket in build/pg-run only (no TCP
# port), and writes its URL to build/postgres-url.  Where the postgres user cannot reach build/
# (a checkout under /root) or the socket's path would be too long, the cluster lives in
# /tmp/hammer-pg-<hash of this directory> instead.  Idempotent: a running cluster is kept.
# Not root: nothing is started, and the tests use a server only if build/postgres-url names one.
PG_URL_FILE := build/postgres-url
PG_DATABASE := records
postgres:
	@if [ "$$(id -u)" != 0 ]; then exit 0; fi; \
	bin=$$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1); \
	if [ ! -x "$$bin/initdb" ]; then \
		echo "apt-get install postgresql (for the records tests)"; mkdir -p build; \
		(apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q postgresql) \
			>build/apt-postgres.out 2>&1 || { cat build/apt-postgres.out; exit 1; }; \
		bin=$$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1); \
	fi; \
	as_pg() { (cd / && su postgres -s /bin/sh -c "$$1"); }; \
	mkdir -p build; base="$(CURDIR)/build"; \
	if ! as_pg "test -x '$$base'" || [ $${#base} -gt 80 ]; then \
		base="/tmp/hammer-pg-$$(echo '$(CURDIR)' | md5sum | cut -c1-8)"; mkdir -p "$$base"; \
	fi; \
	data="$$base/pg"; run="$$base/pg-run"; \
	mkdir -p "$$data" "$$run" && chown postgres "$$data" "$$run" && chmod 700 "$$data"; \
	if [ ! -f "$$data/PG_VERSION" ]; then \
		as_pg "$$bin/initdb -D '$$data' -U postgres -A trust --no-sync" >"$$run/initdb.out" 2>&1 \
			|| { cat "$$run/initdb.out"; exit 1; }; \
	fi; \
	if ! as_pg "$$bin/pg_ctl -D '$$data' status" >/dev/null 2>&1; then \
		echo "postgres: starting the tests' cluster ($$data, socket in $$run)"; \
		as_pg "$$bin/pg_ctl -D '$$data' -l '$$run/server.log' -w -t 60 \
			-o \"-c listen_addresses='' -c unix_socket_directories='$$run'\" start" >/dev/null \
			|| { cat "$$run/server.log"; exit 1; }; \
	fi; \
	if [ -z "$$(as_pg "psql -h '$$run' -U postgres -tAc \"SELECT 1 FROM pg_database WHERE datname = '$(PG_DATABASE)'\"")" ]; then \
		as_pg "$$bin/createdb -h '$$run' -U postgres $(PG_DATABASE)" || exit 1; \
	fi; \
	echo "postgresql+psycopg://postgres@/$(PG_DATABASE)?host=$$run" >$(PG_URL_FILE)

$(VPY):
	$(PYTHON) -m venv $(VENV)

$(REQ_STAMP): requirements.txt | $(VPY)
	$(VPY) -m pip install --disable-pip-version-check -q --upgrade pip
	$(VPY) -m pip install --disable-pip-version-check -q -r requirements.txt
	@touch $@

$(BUILD_STAMP): $(REQ_STAMP) $(SOURCES)
	@echo "colcon build (install/)"
	@mkdir -p build && . $(VENV)/bin/activate && colcon --log-base build/log build --base-paths src \
		--build-base build --install-base install --event-handlers console_cohesion- summary+ \
		>build/colcon.out 2>&1 || (mkdir -p build; cat build/colcon.out; exit 1)
	@mkdir -p install && touch $@

# pytest exits 5 when it collects no test; make treats any non-zero exit as failure.  Each
# test has a hard time limit (HAMMER_TEST_TIMEOUT_S, default 600 s) and, with CI set, a
# skipped test fails (test/conftest.py).  No standard input: nothing may wait on it.
test: setup browser postgres layers
	$(VPY) -m pytest -q $(PYTEST_ARGS) </dev/null

run: setup
	@. install/setup.sh && install/hammer_control/lib/hammer_control/cell $(RUN_ARGS)

# The layers (docs/ARCHITECTURE.md, "Layers and folders"): the import contracts of .importlinter
# (imports inside functions count), then mypy over the runtime with mypy.ini. make test runs it
# first and fails when either fails.
MYPY_RUNTIME := src/hammer_msgs_py/hammer_msgs_py src/hammer_plant/hammer_plant src/hammer_sensors/hammer_sensors \
	src/hammer_control/hammer_control/controller src/hammer_control/hammer_control/planner \
	src/hammer_control/hammer_control/hmi src/hammer_control/hammer_control/records
layers: setup
	@echo "lint-imports (.importlinter)"
	@PYTHONPATH=$(SRC_PATH) $(VENV)/bin/lint-imports --no-cache .importlinter
	@echo "mypy (mypy.ini) over the runtime"
	@$(VENV)/bin/mypy --config-file mypy.ini --cache-dir build/mypy-cache $(MYPY_RUNTIME)

bench: setup
	PYTHONPATH=$(SRC_PATH) $(VPY) bench/run.py $(BENCH_ARGS)

# Fault campaign (docs/RELIABILITY.md): results/latest/faults.json and the doc's table.
faults: setup
	PYTHONPATH=$(SRC_PATH) $(VPY) -m hammer_control.lab.fault_campaign $(FAULTS_ARGS)

docs: setup
	PYTHONPATH=$(SRC_PATH) $(VPY) -m hammer_msgs_py.docgen docs/INTERFACES.md

# docs/RESULTS.md from results/latest (after make run).
results-doc: setup
	PYTHONPATH=$(SRC_PATH) $(VPY) -m hammer_control.lab.results_doc results/latest --doc docs/RESULTS.md

# config/{pid,pid_ff,fuzzy_pid,fuzzy_pid_ff}_tuned.yaml of hammer_control, all four under the
# same rules (hammer_control.lab.tuning: optimiser, budget, training set and plants, seeds);
# several minutes per controller.
TUNED := pid_tuned pid_ff_tuned fuzzy_pid_tuned fuzzy_pid_ff_tuned
tune: setup
	PYTHONPATH=$(SRC_PATH) $(VPY) -m hammer_control.lab.tuning $(TUNED)

# The robustness campaign alone, into results/latest (make run also runs it).
robustness: setup
	PYTHONPATH=$(SRC_PATH) $(VPY) -m hammer_control.lab.robustness $(ROBUSTNESS_ARGS)

# docs/img/hmi*.png: screenshots of the operator's page, taken by its browser test.
hmi-screenshots: setup browser
	HAMMER_HMI_SCREENSHOTS=$(CURDIR)/docs/img $(VPY) -m pytest -q test/test_hmi_browser.py

clean:
	rm -rf build install log
