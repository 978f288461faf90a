# The two Quick-start commands of README.md: `make demo` and `make test`.
# Each creates .venv and installs the workbench into it on first use.
PYTHON ?= python3
VENV ?= .venv
STAMP := $(VENV)/.installed

.PHONY: demo test lint venv
venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/lwb demo $(ARGS)

# The pytest script, not `python -m pytest`: -m would put the repository root on sys.path, and
# `import datasets` would then find ./datasets instead of the installed packages.
test: $(STAMP)
	$(VENV)/bin/pytest $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python .ci/check_layers.py
