# rabbit_cbf - the front door. Every target creates what it needs (venv, generated code).
#   make demo     main demo (see README)
#   make test     the whole test suite (what CI runs)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: setup codegen gait gait-library gait-library-wide crouch-library library-check campaigns ceiling-campaigns robustness-campaigns mujoco-campaigns robustness-map results demo figures test test-quick bench bench-model clean distclean

## setup: create the virtual environment in .venv/ and install rabbit_cbf (editable) with the
##        codegen, test and mujoco extras (casadi and mujoco pinned in pyproject.toml).
setup: $(STAMP)
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	@# (setuptools' editable install warns, as a UserWarning, that folders named like the
	@#  packages take precedence: they are the packages; errors still print)
	PYTHONWARNINGS=ignore::UserWarning $(PY) -m pip install --quiet -e '.[codegen,test,mujoco,dask]'
	touch $@

## codegen: derive the model with CasADi, write C into generated/, compile, write the manifest.
##        Always runs the runtime loader's own check first (manifest, library hash, codegen
##        inputs, function shapes; about a second) and rebuilds only if it fails, so a deleted
##        or edited file in generated/ or any changed codegen input is rebuilt.
codegen: $(STAMP)
	$(PY) -m codegen --if-stale

## gait: rerun the HZD gait optimisation (gaitopt/design.py: CasADi + IPOPT, about 30 s) and
##       write the shipped gait file rabbit_cbf/gaits/nominal.json.
gait: codegen
	$(PY) -m gaitopt.design --quiet --out rabbit_cbf/gaits/nominal.json

## gait-library: rebuild the step-to-step gait library (gaitopt/library.py: IPOPT on 2 cores,
##       about 40 min; resumable: every finished solve is cached in $(OUT)/gait-library-cache/
##       and never redone) and write the shipped rabbit_cbf/gaits/library.json.
gait-library: codegen
	$(PY) -m gaitopt.library --jobs 2 --cache $(OUT)/gait-library-cache --out rabbit_cbf/gaits/library.json

## gait-library-wide: the same library over 0.15-0.75 m (terrain beyond the paper's; walk and
##       campaign --library wide) and writes rabbit_cbf/gaits/library-wide.json; about 75 min
##       with JOBS=1 (leaves a core free), resumable in the same cache.
JOBS ?= 2
gait-library-wide: codegen
	$(PY) -m gaitopt.library --jobs $(JOBS) --grid 0.15:0.75 --cache $(OUT)/gait-library-cache --out rabbit_cbf/gaits/library-wide.json

## crouch-library: rebuild the crouched gait families (gaitopt/crouch.py; walking under a
##       ceiling or an obstacle; IPOPT on 2 cores, about 45 min; resumable, cached in
##       $(OUT)/crouch-library-cache/); needs the gait library it enters from and leaves to.
crouch-library: codegen
	$(PY) -m gaitopt.crouch --jobs 2 --cache $(OUT)/crouch-library-cache --out rabbit_cbf/gaits/crouch.json

## library-check: the library's figure and 200 random off-grid step pairs, one step each,
##       with and without barriers (about 3 min); writes $(OUT)/library-check/.
library-check: codegen
	$(VENV)/bin/rabbit-cbf library-check --pairs 200 --out $(OUT)/library-check

## Campaigns: every results table in docs/results.md comes from a campaign.json shipped in
## docs/results/campaigns/<row>/, written by these targets (--force: each replaces the row it
## rebuilds); each target ends by rebuilding docs/results.md from the shipped files
## (rabbit-cbf results), never by hand.
RESULTS := docs/results/campaigns
RUN_CAMPAIGN := $(VENV)/bin/rabbit-cbf campaign --scenario footholds --jobs 2 --force

## campaigns: the foothold tables: 50 seeds x 30 steps per row, 2 worker processes (about
##       1-3 min per row, 25 min in all).
CAMPAIGN := $(RUN_CAMPAIGN) --seeds 0-49 --steps 30
campaigns: codegen
	-$(CAMPAIGN) --gaits nominal --out $(RESULTS)/nominal
	-$(CAMPAIGN) --gaits library --no-foothold-barriers --out $(RESULTS)/library-no-barriers
	-$(CAMPAIGN) --gaits library --out $(RESULTS)/library
	-$(CAMPAIGN) --gaits library --no-reanchor --out $(RESULTS)/library-no-reanchor
	-$(CAMPAIGN) --gaits library-periodic --out $(RESULTS)/library-periodic
	-$(CAMPAIGN) --gaits library --width 0.02 --out $(RESULTS)/library-width-0.02
	-$(CAMPAIGN) --gaits nominal --min-step 0.15 --max-step 0.75 --out $(RESULTS)/nominal-0.15-0.75
	-$(CAMPAIGN) --gaits library --min-step 0.15 --max-step 0.75 --out $(RESULTS)/library-0.15-0.75
	-$(CAMPAIGN) --gaits library --library wide --out $(RESULTS)/library-wide
	-$(CAMPAIGN) --gaits library --library wide --min-step 0.15 --max-step 0.75 --out $(RESULTS)/library-wide-0.15-0.75
	$(MAKE) results

## ceiling-campaigns: footholds under a 1.39 m ceiling over 3 random steps, 20 seeds x 30
##       steps, with the library (crouched under the ceiling) and, for comparison, the
##       nominal gait (about 5 min).
CEILING_CAMPAIGN := $(RUN_CAMPAIGN) --seeds 0-19 --steps 30 --ceiling-height 1.39 --ceiling-steps random:3
ceiling-campaigns: codegen
	-$(CEILING_CAMPAIGN) --gaits library --out $(RESULTS)/ceiling-library
	-$(CEILING_CAMPAIGN) --gaits library --controller clf-qp --out $(RESULTS)/ceiling-library-clf-qp
	-$(CEILING_CAMPAIGN) --gaits nominal --out $(RESULTS)/ceiling-nominal
	$(MAKE) results

## robustness-campaigns: the model-error tables: 20 seeds x 30 library steps over footholds
##       per row, each row with the estimator (the footholds default, momentum-friction-torso) and without
##       it (--estimator none), and the MuJoCo rows (about 35 min in all).
ROBUST_CAMPAIGN := $(RUN_CAMPAIGN) --seeds 0-19 --steps 30
robust = $(ROBUST_CAMPAIGN) $(2) --out $(RESULTS)/robust-$(1); \
	$(ROBUST_CAMPAIGN) $(2) --estimator none --out $(RESULTS)/robust-$(1)-no-estimator
robustness-campaigns: codegen
	-$(call robust,nominal,)
	-$(call robust,mass-0.8,--mass-scale 0.8)
	-$(call robust,mass-0.9,--mass-scale 0.9)
	-$(call robust,mass-1.1,--mass-scale 1.1)
	-$(call robust,mass-1.2,--mass-scale 1.2)
	-$(call robust,payload-5,--torso-payload 5)
	-$(call robust,payload-3-high,--torso-payload 3 --payload-offset 0.44)
	-$(call robust,friction-0.5,--friction-scale 0.5)
	-$(call robust,friction-0.7,--friction-scale 0.7)
	-$(call robust,friction-1.3,--friction-scale 1.3)
	-$(call robust,friction-1.5,--friction-scale 1.5)
	-$(call robust,delay-1,--delay-ticks 1)
	-$(call robust,delay-2,--delay-ticks 2)
	-$(call robust,noise-2,--noise 0.002 0.02)
	-$(call robust,combined,--mass-scale 1.1 --friction-scale 1.3 --delay-ticks 1 --noise 0.001 0.01)
	-$(call robust,mass-1.5,--mass-scale 1.5)
	-$(call robust,payload-10,--torso-payload 10)
	-$(call robust,friction-2.0,--friction-scale 2.0)
	-$(call robust,delay-3,--delay-ticks 3)
	-$(call robust,payload-3-high-noise-1,--torso-payload 3 --payload-offset 0.44 --noise 0.001 0.01)
	$(MAKE) mujoco-campaigns

## mujoco-campaigns: the MuJoCo rows of the model-error tables (20 seeds x 30 steps each,
##       with and without the estimator).
mujoco-campaigns: codegen
	-$(call robust,mujoco-nominal,--simulator mujoco)
	-$(call robust,mujoco-friction-0.7,--simulator mujoco --friction-scale 0.7)
	-$(call robust,mujoco-friction-1.3,--simulator mujoco --friction-scale 1.3)
	-$(call robust,mujoco-mass-1.1,--simulator mujoco --mass-scale 1.1)
	-$(call robust,mujoco-payload-5,--simulator mujoco --torso-payload 5)
	$(MAKE) results

## robustness-map: steps landed over mass x friction errors, 7 x 5 points of 10 seeds x 30
##       steps, with the estimator and without it (about 30 min; resumable: run it again).
robustness-map: codegen
	-$(VENV)/bin/rabbit-cbf robustness-map --x mass-scale=0.7:1.3:7 --y friction-scale=0.5:1.5:5 --seeds 0-9 --steps 30 --jobs 2 --compare estimator=none --out docs/results/maps/mass-friction
	$(MAKE) results

## demo: the main demo: the CLF-CBF-QP with the gait library over 30 random 4 cm footholds
##       (seed 0, spacing [0.25, 0.60] m: Figs. 6-8, torques, barriers, GIF), Fig. 6 for seeds
##       0-2, and the paper's single-gait method on the same terrain for comparison (it ends
##       early: the demo says so and goes on). Writes $(OUT)/demo/{footholds,seeds,nominal}/.
demo: codegen
	$(VENV)/bin/rabbit-cbf walk --scenario footholds --steps 30 --seed 0 --out $(OUT)/demo/footholds
	$(VENV)/bin/rabbit-cbf step-lengths --seeds 0 1 2 --steps 30 --out $(OUT)/demo/seeds
	$(VENV)/bin/rabbit-cbf walk --scenario footholds --gaits nominal --steps 30 --seed 0 --out $(OUT)/demo/nominal; \
	status=$$?; \
	if [ $$status -eq 1 ]; then nominal="the paper's one-gait method ended early on the same footholds, as it should"; \
	elif [ $$status -eq 0 ]; then nominal="the paper's one-gait method walked them too"; \
	else exit $$status; fi; \
	echo "demo: done. The gait library walked 30 random 4 cm footholds (seed 0) and seeds 0-2; $$nominal. Open $(OUT)/demo/footholds/step_lengths.png first, then walk.gif; README.md says what each output shows."

## results: rebuild docs/results.md (and the README's headline table) from the campaign files
##       shipped in docs/results/campaigns/, and draw their campaign.png again (about 10 s;
##       the campaign targets call it).
results: $(STAMP)
	$(VENV)/bin/rabbit-cbf results --figures --out docs/results.md

## figures: regenerate the figures shown in the README (docs/).
figures: codegen
	$(VENV)/bin/rabbit-cbf convention --out docs/angle_convention.png
	$(VENV)/bin/rabbit-cbf walk --scenario footholds --steps 30 --seed 0 --out $(OUT)/figures/footholds
	$(VENV)/bin/rabbit-cbf step-lengths --seeds 0 1 2 --steps 30 --out $(OUT)/figures/seeds
	-$(VENV)/bin/rabbit-cbf step-lengths --seeds 0 1 2 --steps 30 --gaits nominal --out $(OUT)/figures/seeds-nominal
	$(VENV)/bin/rabbit-cbf step-lengths --seeds 0 1 2 --steps 30 --library wide --min-step 0.15 --max-step 0.75 --out $(OUT)/figures/seeds-wide
	$(VENV)/bin/rabbit-cbf fig5 --steps 10 --out $(OUT)/figures/fig5
	$(VENV)/bin/rabbit-cbf library-check --pairs 20 --out $(OUT)/figures/library
	cp $(OUT)/figures/seeds/step_lengths_seeds.png docs/fig6_step_lengths.png
	cp $(OUT)/figures/seeds-nominal/step_lengths_seeds.png docs/fig6_step_lengths_nominal.png
	cp $(OUT)/figures/seeds-wide/step_lengths_seeds.png docs/fig6_step_lengths_wide.png
	cp $(OUT)/figures/footholds/footholds_5_steps.png docs/fig7_footholds_seed0.png
	cp $(OUT)/figures/footholds/barriers.png docs/footholds_barriers_seed0.png
	cp $(OUT)/figures/footholds/phase_portrait.png docs/fig8_phase_portrait_seed0.png
	cp $(OUT)/figures/footholds/joints_torques.png docs/footholds_torques_seed0.png
	cp $(OUT)/figures/footholds/walk.gif docs/footholds_seed0.gif
	cp $(OUT)/figures/library/library.png docs/gait_library.png
	cp $(OUT)/figures/fig5/fig5.png docs/fig5.png

## test: run the whole test suite (builds what it needs first; what CI runs): two worker
##        processes (pytest-xdist), one per core of the CI machine, about 8 min.
test: codegen
	$(PY) -m pytest -n 2

## test-quick: the edit-test loop: every test but those marked slow (more than about 2 s
##        each: the long walks, the IPOPT rebuilds, the codegen recoveries), under 2 min.
test-quick: codegen
	$(PY) -m pytest -m "not slow" -q

## bench: time the clf-qp control tick (>= 10,000 ticks of a real walk) against a naive
##        baseline, and the clf-cbf-qp tick; writes $(OUT)/bench/bench.json (about 20 s).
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
