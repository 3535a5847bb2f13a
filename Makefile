# Every target installs into .venv first, so a fresh clone needs nothing else. Two stamps:
# the package with its runtime dependencies and the compiled kernels (demo, bench), and on top
# of it what the tests add (pytest and the other test extras, MAVProxy).
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
# pip writes the bytecode at install: a process started with PYTHONDONTWRITEBYTECODE would
# otherwise compile every module it imports at each start (2.5 s against 1 s for the autopilot).
PIP     = $(PY) -m pip install -q --disable-pip-version-check
STAMP   = $(VENV)/.installed
TEST_STAMP = $(VENV)/.installed-test

.PHONY: install demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PIP) -e .
	$(VENV)/bin/airship warm
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(PIP) -e '.[test]'
	$(PIP) --no-deps 'mavproxy==1.8.75'
	touch $(TEST_STAMP)

install: $(TEST_STAMP)

demo: $(STAMP)
	$(VENV)/bin/airship demo --out out/demo

# Two phases: the tests on one worker per core (pytest-xdist), then, alone on the machine,
# those that measure pace, jitter or a speed ratio (marker serial).
test: $(TEST_STAMP)
	$(PY) -m pytest -q -n auto -m "not serial"
	$(PY) -m pytest -q -m serial

bench: $(STAMP)
	$(VENV)/bin/airship bench

clean:
	rm -rf $(VENV) out build *.egg-info
