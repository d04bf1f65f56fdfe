# Every target creates the environment it needs (a virtualenv in .venv) on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cksum pyproject.toml | cut -d' ' -f1)

.PHONY: demo test test-slow bench lint clean vendor-plotly

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

## demo: reproduce both experiments of the paper (tables, verdicts, figures in out/reproduce)
demo: $(STAMP)
	$(VENV)/bin/counterfault reproduce all --out out/reproduce
	@echo "open out/reproduce/overheating/report.html"

## test: the default suite (well under 10 minutes on 2 cores: two worker processes, a test
## file each at a time; most of a cold run is numba compiling kernels, one process a core)
test: $(STAMP)
	$(PY) -m pytest -m "not slow" -n 2 --dist loadfile

## test-slow: the long numerical checks (dt halving of both experiments, full studies)
test-slow: $(STAMP)
	$(PY) -m pytest -m slow

## bench: the engine benchmark (prints figures; see docs/performance.md)
bench: $(STAMP)
	$(PY) benchmarks/engine.py

## vendor-plotly: refresh the plotly.js basic bundle the HTML report inlines (needs npm)
vendor-plotly:
	python3 tools/vendor_plotly.py $(PLOTLY_JS)

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks examples

clean:
	rm -rf $(VENV) out .pytest_cache
