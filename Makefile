# vsss-league: `make demo` serves a demo league as it plays, `make test` runs the tests.
# Both set up .venv first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint format bench clean

# torch is installed first and pinned, so that pip never resolves a newer (CUDA) build for it
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev,ray,postgres]'
	$(PY) -c 'import agents.scripted; agents.scripted.warm()'  # numba compiles the kernels once
	touch $(STAMP)

# the web service at once, the demo league playing in it in the background (Ctrl-C stops it)
# (DEMO_ARGS: more options, e.g. DEMO_ARGS="--port 8080 --matches-per-pair 2")
demo: $(STAMP)
	$(VENV)/bin/vsss demo --serve $(DEMO_ARGS)

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: $(STAMP)
	$(PY) bench/arena_speed.py
	$(PY) bench/tournament_speed.py
	$(PY) bench/train_speed.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
