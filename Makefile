# Two commands on a fresh machine with Python 3.11:  `make run`  and  `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
PY      = $(VENV)/bin/python
OUT    ?= out
PRETRAINED ?= agents/pretrained/shared_n3

.PHONY: setup run hover train eval eval-pretrained test test-all bench docs clean

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e ".[test]"
	touch $@

setup: $(VENV)/.installed

# The main job: hover check, then the reference PPO run (which checks the hover
# equilibrium again before it trains), then its evaluation against the baselines.
run: hover train eval

# The constant-thrust hover check alone (prints the drift, writes a plot).
hover: setup
	$(PY) -m agents.constant_thrust --plot $(OUT)/hover_check.png

train: setup
	$(PY) train.py --out $(OUT)/reference

eval: setup
	$(PY) train.py eval $(OUT)/reference

# Evaluate the shipped pretrained policy (no training).
eval-pretrained: setup
	$(PY) train.py eval $(PRETRAINED) --json $(OUT)/pretrained_eval.json

# The unit suite (the slow checks are excluded: `make test-all` runs them too).
test: setup
	$(PY) -m pytest -n 2 -q

test-all: setup
	HYPOTHESIS_PROFILE=thorough $(PY) -m pytest -n 2 -q -m ""

# The docs site (mkdocs.yml): tables generated from the code, warnings are errors.
$(VENV)/.docs-installed: $(VENV)/.installed pyproject.toml constraints.txt
	$(PY) -m pip install -q -c constraints.txt -e ".[docs]"
	touch $@

docs: $(VENV)/.docs-installed
	$(VENV)/bin/mkdocs build --strict

bench: setup
	$(PY) benchmarks/bench_physics.py
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_vector.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache site
