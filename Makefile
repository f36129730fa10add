# Two commands do all the set-up (see README): `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
BIN     = $(VENV)/bin
OUT    ?= out/demo

.PHONY: demo test lint venv clean docs readme-figure performance-table notebooks

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $@

venv: $(BIN)/.installed

demo: $(BIN)/.installed
	$(BIN)/isp-jax fit --out $(OUT)

test: $(BIN)/.installed
	$(BIN)/python -m pytest -n 2 -q

# The documentation site (mkdocs-material): executes every guide, fails on any warning.
$(BIN)/.docs-installed: $(BIN)/.installed pyproject.toml
	$(BIN)/python -m pip install -q -e ".[docs]"
	touch $@

docs: $(BIN)/.docs-installed
	NO_MKDOCS_2_WARNING=1 MPLBACKEND=Agg $(BIN)/mkdocs build --strict --site-dir site

# The README's and the docs home page's figure: the one `make demo` writes, copied.
README_FIGURE = docs/figures/demo_azimuth_compensation.svg
readme-figure: $(BIN)/.installed
	rm -rf out/readme-figure
	$(BIN)/isp-jax fit --out out/readme-figure
	cp out/readme-figure/azimuth_compensation.svg $(README_FIGURE)

# The performance page's table, from the committed bench JSON.
performance-table: $(BIN)/.installed
	$(BIN)/python docs/performance_table.py

# The tutorial notebooks in JupyterLab (installs the `notebooks` extra first).
$(BIN)/.notebooks-installed: $(BIN)/.installed pyproject.toml
	$(BIN)/python -m pip install -q -e ".[notebooks]"
	touch $@

notebooks: $(BIN)/.notebooks-installed
	$(BIN)/jupyter lab notebooks/

lint: $(BIN)/.installed
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

clean:
	rm -rf $(VENV) out .pytest_cache
