# The two commands of the README: `make demo` (the headless demo) and `make test` (the suite).
# Each sets up what it needs first: a venv with the pinned wheels, then a colcon build.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
VENV_STAMP := $(VENV)/.installed
BUILD_STAMP := install/.built
BUILD_INPUTS := setup.py setup.cfg package.xml resource/ipc_lmi $(wildcard config/*.yaml urdf/* launch/*.launch.py)
ENV := source ./env.sh >/dev/null &&

.PHONY: setup venv build test demo bench lint report docs docs-demo reliability gains clean

setup: build

venv: $(VENV_STAMP)

$(VENV_STAMP): requirements.txt
	$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 is required"'
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $(VENV)/COLCON_IGNORE $@

build: $(BUILD_STAMP)

# --symlink-install: the installed package points at this tree, so edits to Python code are
# live without a rebuild; a change of entry points, data files or metadata rebuilds.
$(BUILD_STAMP): $(VENV_STAMP) $(BUILD_INPUTS)
	source $(VENV)/bin/activate && colcon --log-base log build --symlink-install \
	    --paths . --build-base build --install-base install --event-handlers console_direct-
	touch build/COLCON_IGNORE install/COLCON_IGNORE log/COLCON_IGNORE $@

# The suite in two parts: everything but the real-time measurements in TEST_JOBS parallel
# workers (pytest-xdist; a whole module per worker, so module fixtures run once; each worker
# claims its own ROS domain), then the `serial` tests alone, so their deadlines see no load but
# the machine's own. `soak` runs are left out (run them with `pytest -m soak`).
# Three workers on two cores: the process tests mostly wait on their nodes (two workers kept
# the CPUs about 65 % busy), and the timing-sensitive ones are in the serial part.
TEST_JOBS ?= 3
# Both parts always run, whatever the first one's result; the target fails if either failed
# (each part's own summary line is printed, then one line for both).
test: $(BUILD_STAMP)
	@$(ENV) parallel=0; serial=0; \
	python -m pytest test -m 'not soak and not serial' -n $(TEST_JOBS) --dist loadfile \
	    || parallel=$$?; \
	python -m pytest test -m 'serial and not soak' || serial=$$?; \
	echo "make test: parallel part exit $$parallel, serial part exit $$serial"; \
	[ $$parallel -eq 0 ] && [ $$serial -eq 0 ]

# `make demo` writes its bag, logs and analysis to the ignored runs/demo/ and checks the run
# against the previous one there (identical, or the demo fails).
demo: $(BUILD_STAMP)
	$(ENV) python -m ipc_control.demo --out runs/demo

bench: $(BUILD_STAMP)
	$(ENV) python -m bench.run_all

# `make report` writes a fresh run to the ignored runs/report/; `make docs` regenerates the
# committed reference copies in docs/ (the only target that rewrites them).
# Fault and bad-input probes (the fault ones start processes); rewrites docs/reliability.md.
reliability: $(BUILD_STAMP)
	$(ENV) python -m bench.reliability

report: $(BUILD_STAMP)
	$(ENV) python -m ipc_control.cli.report

docs: $(BUILD_STAMP)
	$(ENV) python -m ipc_control.cli.report --out docs

# The demo's committed analysis: a fresh demo run (it must pass), its report copied to docs/demo/.
DEMO_DOCS := report.json report.md response.png timing.png
docs: docs-demo
docs-demo: $(BUILD_STAMP)
	$(ENV) python -m ipc_control.demo --out runs/demo
	cp $(addprefix runs/demo/,$(DEMO_DOCS)) docs/demo/

# The committed gain files config/gain.yaml (the paper's design) and config/gain_spec.yaml
# (the spec design): the only target that rewrites them. Both are the same on any machine
# (K, status, poles; the spec file says which of its figures are exact and which are not).
# Each then gets its nonlinear region_of_attraction (ipc_control.cli.attraction: the LMI
# certificate, then 10,000 nonlinear runs from its boundary; a few minutes each).
gains: $(BUILD_STAMP)
	$(ENV) python -m ipc_control.cli.design --output config/gain.yaml
	$(ENV) python -m ipc_control.cli.design --config config/design_spec.yaml \
	    --output config/gain_spec.yaml --quiet
	$(ENV) python -m ipc_control.cli.attraction --gain-file config/gain.yaml
	$(ENV) python -m ipc_control.cli.attraction --gain-file config/gain_spec.yaml

lint: $(BUILD_STAMP)
	$(ENV) python -m pytest test/test_flake8.py test/test_pep257.py test/test_mypy.py

clean:
	rm -rf build install log
