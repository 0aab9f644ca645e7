# shiphil: every target installs what it needs into .venv first.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed-$(shell sha1sum pyproject.toml | cut -c1-12)
OUT    ?= out/demo

.PHONY: install demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test,bench]'
	rm -f $(VENV)/.installed-*; touch $(STAMP)

install: $(STAMP)

## demo: the seed route, autopilot and plant-emulator as two processes over MAVLink and CAN, report + plots
demo: install
	$(VENV)/bin/hil run scenarios/seed_route.toml --mode lockstep --out $(OUT)

## test: the whole test suite (unit, protocol, closed loop, multi-process)
test: install
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not serial"
	$(PY) -m pytest -q -m serial

## bench: the performance suite (prints tables; never part of the tests)
bench: install
	$(PY) -m benchmarks

clean:
	rm -rf $(VENV) out .pytest_cache
