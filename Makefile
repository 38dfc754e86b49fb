# Every target creates or reuses .venv itself.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: sim test bench lint format clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,cluster,viz]'
	touch $(STAMP)

sim: $(STAMP)
	$(BIN)/balancebot sim

test: lint
	$(BIN)/mypy
	$(BIN)/python -m pytest -n 2 -q

bench: $(STAMP)
	$(BIN)/balancebot bench
	$(BIN)/balancebot bench --sim --campaign-trials 16 --rounds 5  # the README's figures

lint: $(STAMP)
	$(BIN)/ruff check balancebot tests cli.py
	$(BIN)/ruff format --check balancebot tests cli.py

format: $(STAMP)
	$(BIN)/ruff format balancebot tests cli.py
	$(BIN)/ruff check --fix balancebot tests cli.py

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis .mypy_cache
