# Two commands on a fresh machine with Python 3.11:  `make run`  and  `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
PY      = $(VENV)/bin/python
OUT    ?= out

.PHONY: setup run test hover bench clean

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e ".[test]"
	touch $@

setup: $(VENV)/.installed

# The main job: the constant-thrust hover check (prints drift, writes a plot).
run: setup
	$(PY) -m agents.constant_thrust --plot $(OUT)/hover_check.png

hover: run

# The unit suite (slow checks are excluded and live in benchmarks/).
test: setup
	$(PY) -m pytest -n 2 -q

bench: setup
	$(PY) benchmarks/bench_physics.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
