# Development entry points. `make test` and `make demo` do all set-up
# themselves: they create .venv from requirements.txt when it is missing or
# out of date.

PYTHON ?= python3
VENV   := .venv
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.aerostate-installed
OUT    := out

# The demo: the pitch-up bag replayed through the estimator node (summary on
# stdout, plot in out/); synthesized into out/ first when no bag is bundled.
DEMO_BAG := $(if $(wildcard bags/pitch_up_60.mcap),bags/pitch_up_60.mcap,$(OUT)/pitch_up_60.mcap)
DEMO_CMD ?= $(VENV)/bin/aerostate replay $(DEMO_BAG) --out $(OUT)/demo_replay.mcap \
            --csv $(OUT)/demo.csv --plot $(OUT)/demo.png

.PHONY: all venv test test-fast demo bench doc clean

all: test

venv: $(STAMP)

# Re-installs only when requirements.txt, setup.py or setup.cfg change (or the
# venv is new). The package goes in editable (PEP 660), so its console scripts
# land in .venv/bin; colcon builds put them in lib/aerostate_ros (setup.cfg).
$(STAMP): requirements.txt setup.py setup.cfg
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(VPY) -m pip install --disable-pip-version-check -q --no-deps -e .
	touch $@

# pytest exits 5 when it collected no test; that is a failure here too.
test: venv
	@echo "$(VPY) -m pytest -q test"
	@rc=0; $(VPY) -m pytest -q test || rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests (exit 5)" >&2; fi; \
	exit $$rc

# The ROS-free core: every test without the markers ros, jsbsim or slow (pytest.ini).
test-fast: venv
	$(VPY) -m pytest -q -m 'not ros and not jsbsim and not slow' test

demo: venv
	mkdir -p $(OUT)
	test -f $(DEMO_BAG) || $(VENV)/bin/aerostate synth pitch_up_60 --out $(DEMO_BAG)
	$(DEMO_CMD)

bench: venv
	$(VPY) -m benchmarks

clean:
	rm -rf $(OUT) build install log .pytest_cache .hypothesis *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

# doc/parameters.md from EstimatorSettings' field metadata (test/test_docs.py checks it).
doc: venv
	$(VPY) doc/generate.py
