# The two commands of the README: `make run` and `make test`. Each creates .venv and installs the
# package into it on first use; later calls reuse it (the stamp tracks pyproject.toml).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DATA   ?= ../shared/data/cwru

.PHONY: run test bench soak exit-stress validate setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/bearing-monitor run --embedded $(if $(DURATION),--duration $(DURATION))

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/bearing-monitor bench

# Not part of `make test`: 16 channels of sustained load with faults injected (deploy/soak.py).
soak: $(STAMP)
	SOAK_MINUTES=$(or $(SOAK_MINUTES),10) $(BIN)/python deploy/soak.py

# Not part of `make test`: every command that opens a zenoh session, started and stopped many times under
# load, counting the exits that are not clean (issue 16: SIGABRT at exit). deploy/exit_stress.py.
exit-stress: $(STAMP)
	EXIT_STRESS_ROUNDS=$(or $(EXIT_STRESS_ROUNDS),20) $(BIN)/python deploy/exit_stress.py

validate: $(STAMP)
	$(BIN)/bearing-monitor validate $(DATA)

clean:
	rm -rf $(VENV) build *.egg-info
