PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LOCK := requirements.lock

.PHONY: demo test test-all test-latest bench venv lock clean

$(PY):
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (set PYTHON=...)"; exit 2; }
	$(PYTHON) -m venv $(VENV)

# The locked set: exact versions of every package (requirements.lock), then idkit itself without
# resolving anything again, so a fresh clone runs what was tested.
$(STAMP): pyproject.toml $(LOCK) | $(PY)
	$(PY) -m pip install --quiet --disable-pip-version-check "$$(grep '^pip==' $(LOCK))"
	$(PY) -m pip install --quiet --disable-pip-version-check -r $(LOCK)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/idkit run design/pipeline_ehs.toml --out out/demo --force

# the default suite: everything but the tests marked slow (about 9 minutes on 2 cores)
test: $(STAMP)
	$(PY) -m pytest -q

# the whole suite, slow reproductions and accuracy studies included
test-all: $(STAMP)
	$(PY) -m pytest -q -m ""

# the default suite against the newest releases the registry has today (a separate .venv-latest)
test-latest:
	$(PYTHON) -m venv .venv-latest
	.venv-latest/bin/python -m pip install --quiet --upgrade pip
	.venv-latest/bin/python -m pip install --quiet --upgrade -e '.[test]'
	.venv-latest/bin/python -m pytest -q

# regenerate requirements.lock from pyproject.toml in a scratch venv (newest versions allowed)
lock:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install --quiet --upgrade pip setuptools wheel
	.venv-lock/bin/python -m pip install --quiet -e '.[test]'
	{ head -3 $(LOCK); .venv-lock/bin/python -m pip freeze --all --exclude-editable | grep -v '^#'; } > $(LOCK).new
	mv $(LOCK).new $(LOCK) && rm -rf .venv-lock

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

clean:
	rm -rf out .pytest_cache
