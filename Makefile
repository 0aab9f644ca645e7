# shiphil: every target installs what it needs into .venv first.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed-$(shell sha1sum pyproject.toml | cut -c1-12)
OUT    ?= out/demo

.PHONY: install bytecode demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test,bench]'
	rm -f $(VENV)/.installed-*; touch $(STAMP)

install: $(STAMP)

## bytecode: compile the project's modules once (cheap when up to date), so each program started
## does not compile them again where the environment forbids writing bytecode (PYTHONDONTWRITEBYTECODE)
bytecode: install
	$(PY) -m compileall -q hil autopilot plant_emulator benchmarks

## demo: the seed route, autopilot and plant-emulator as two processes over MAVLink and CAN, report + plots
demo: bytecode
	$(VENV)/bin/hil run scenarios/seed_route.toml --mode lockstep --out $(OUT)

## test: the whole test suite (unit, protocol, closed loop, multi-process)
test: bytecode
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not serial"
	$(PY) -m pytest -q -m serial

## bench: the performance suite (prints tables; never part of the tests)
bench: bytecode
	$(PY) -m benchmarks

clean:
	rm -rf $(VENV) out .pytest_cache
