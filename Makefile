# The two set-up commands of the README: `make demo` and `make test`.
# .venv holds exactly what requirements/*.txt pin (docs/dependencies.md): hashed requirements
# compiled by uv from pyproject.toml, one file per extra, installed by pip.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
UV := $(BIN)/uv
STAMP := $(VENV)/.installed
# The machine's Python only: uv never downloads an interpreter of its own.
export UV_PYTHON_DOWNLOADS := never

# One requirements file per extra (and the base install), plus the tools make venv needs.
# LOCK_<name>: what requirements/<name>.txt is compiled from.
LOCKS := base dashboard franka cluster foxglove test tools
LOCK_base := pyproject.toml
LOCK_dashboard := pyproject.toml --extra dashboard
LOCK_franka := pyproject.toml --extra franka
LOCK_cluster := pyproject.toml --extra cluster
LOCK_foxglove := pyproject.toml --extra foxglove
LOCK_test := pyproject.toml --extra test
LOCK_tools := requirements/tools.in
# --no-config: no uv.toml or [tool.uv] of this machine or user; --no-emit-*: the files name no
# index, find-links or host (the lock must not carry registry addresses), only versions and hashes.
LOCK_FLAGS := --no-config --universal --python-version 3.11 --generate-hashes --no-emit-index-url --no-emit-find-links
# $(call compile,NAME,OUTPUT-DIR[,MORE-FLAGS]): compile requirements/NAME.txt into OUTPUT-DIR,
# keeping the pins of the file already there. The header names the command as run in the repository.
compile = $(UV) pip compile $(LOCK_$(1)) $(LOCK_FLAGS) --quiet $(3) \
    --custom-compile-command 'uv pip compile $(LOCK_$(1)) $(LOCK_FLAGS) -o requirements/$(1).txt' \
    -o $(2)/$(1).txt
# pip with no configuration (PIP_CONFIG_FILE=/dev/null, --isolated): none of this machine's
# find-links, local indexes or constraints, whose locally built wheels can carry other hashes.
PIP := PIP_CONFIG_FILE=/dev/null $(BIN)/python -m pip --isolated --disable-pip-version-check

.PHONY: venv demo test lint typecheck lock-check relock unit clean system-deps

venv: $(STAMP)

# A .venv whose python or pip does not run is made anew. make demo installs the same set as
# make test (the test extra holds every other extra): one venv for both.
$(STAMP): pyproject.toml $(LOCKS:%=requirements/%.txt)
	$(BIN)/python -m pip --version >/dev/null 2>&1 || { rm -rf $(VENV) && $(PY) -m venv $(VENV); }
	$(PIP) install -q --require-hashes --no-deps --only-binary :all: \
	    -r requirements/tools.txt -r requirements/test.txt
	$(PIP) install -q --no-deps --no-build-isolation -e .
	$(BIN)/python requirements/check_venv.py requirements/tools.txt requirements/test.txt
	touch $(STAMP)

# CI fails when pyproject.toml was edited without re-locking: every file is compiled again
# (same command, the committed pins kept) into a temporary folder and must come out identical.
lock-check: venv
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && cp requirements/*.txt "$$tmp"/ && \
	$(foreach n,$(LOCKS),$(call compile,$(n),"$$tmp") && \
	{ cmp -s requirements/$(n).txt "$$tmp"/$(n).txt || { \
	    diff -u requirements/$(n).txt "$$tmp"/$(n).txt | grep -v -e '--hash='; \
	    echo "lock-check: requirements/$(n).txt does not match $(firstword $(LOCK_$(n))) (diff above, hash lines left out)." >&2; \
	    echo "lock-check: re-lock every file with: make relock  (commit pyproject.toml and requirements/ together)" >&2; \
	    exit 1; }; } && ) echo "lock-check: requirements/*.txt match pyproject.toml and requirements/tools.in"
	$(BIN)/python requirements/check_venv.py requirements/tools.txt requirements/test.txt

# Re-lock every file after an edit of pyproject.toml, keeping every other pin;
# make relock PKG=mujoco (or PKG=mujoco==4.0.1) upgrades one package in every file,
# make relock ALL=1 every package to the newest that pyproject.toml allows.
relock: venv
	$(foreach n,$(LOCKS),$(call compile,$(n),requirements,$(if $(PKG),--upgrade-package '$(PKG)') $(if $(ALL),--upgrade)) && ) true

system-deps:
	./deploy/install-system-deps.sh

demo: venv
	$(BIN)/rabic up

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: venv
	$(BIN)/mypy

test: venv system-deps lock-check lint typecheck
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
