# rabbit_cbf - the front door. Every target creates what it needs (venv, generated code).
#   make demo     main demo (see README)
#   make test     the whole test suite (what CI runs)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The codegen inputs: keep in sync with rabbit_cbf.generated.codegen_input_files().
CODEGEN_INPUTS := $(filter-out codegen/gait_design.py,$(wildcard codegen/*.py)) rabbit_cbf/parameters.py rabbit_cbf/state.py
MANIFEST := generated/manifest.json
OUT ?= out

.PHONY: setup codegen gait demo figures test bench bench-model clean distclean

## setup: create the virtual environment in .venv/ and install rabbit_cbf (editable) with the
##        codegen and test extras (casadi pinned in pyproject.toml).
setup: $(STAMP)
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[codegen,test]'
	touch $@

## codegen: derive the model with CasADi, write C into generated/, compile, write the manifest.
codegen: $(MANIFEST)
$(MANIFEST): $(STAMP) $(CODEGEN_INPUTS)
	$(PY) -m codegen

## gait: rerun the HZD gait optimisation (CasADi + IPOPT, about 30 s) and write the shipped
##       gait file rabbit_cbf/gaits/nominal.json.
gait: codegen
	$(PY) -m codegen.gait_design --quiet --out rabbit_cbf/gaits/nominal.json

## demo: the main demo (for now: the model's numbers, then 10 io-pd steps of the nominal gait).
demo: codegen
	$(VENV)/bin/rabbit-cbf model --out $(OUT)/demo
	$(VENV)/bin/rabbit-cbf walk --scenario nominal --controller io-pd --steps 10 --out $(OUT)/demo/walk

## figures: regenerate the figures shown in the README (docs/).
figures: codegen
	$(VENV)/bin/rabbit-cbf convention --out docs/angle_convention.png

## test: run the whole test suite (builds what it needs first).
test: codegen
	$(PY) -m pytest

## bench: time the clf-qp control tick (>= 10,000 ticks of a real walk) against a naive
##        baseline; writes $(OUT)/bench/bench.json (about a minute).
bench: codegen
	$(VENV)/bin/rabbit-cbf bench --out $(OUT)/bench

## bench-model: per-call time of each generated model function called from Python.
bench-model: codegen
	$(VENV)/bin/rabbit-cbf bench-model --out $(OUT)/bench-model

## clean: remove build outputs (generated/, out/); distclean also removes the venv.
clean:
	rm -rf generated $(OUT) .pytest_cache
distclean: clean
	rm -rf $(VENV) *.egg-info
