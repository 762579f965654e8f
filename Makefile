# Two commands do all set-up on a fresh machine with python3 and a C compiler:
#   make demo   create .venv, install gpcgen, run the main job
#   make test   create .venv, install gpcgen with its test tools, run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow test-embedded bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,plot,bench]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/gpcgen demo

# --durations=15: every run (and so CI's log) ends with the 15 slowest tests, to see where the time goes
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=15 -m "not slow and not embedded"

# pytest exits 5 when nothing is collected: that is a failure here (the slow checks went missing)
test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=15 -m slow

# the ARM cross builds and the qemu runs (docs/embedded.md): the toolchains are Debian packages
test-embedded: $(STAMP)
	$(BIN)/python -m pytest -q --durations=15 -m embedded

bench: $(STAMP)
	$(BIN)/gpcgen bench model
	$(BIN)/gpcgen bench controller --backend python --no-robot
	$(BIN)/gpcgen bench controller --backend c
	$(BIN)/gpcgen bench export

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
