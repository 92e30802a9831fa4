# Bootstrap Distill: `make demo` and `make test` work on a fresh machine (they create .venv).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo specialist test test-slow lint bench clean-demo help runtime upstream

help:
	@echo "make demo       end to end on the synthetic world: ablation V3..V9, export, runtime replay, closed loop"
	@echo "make specialist record the closed-loop route, train the route specialist (general phases + route FT), export it, drive it"
	@echo "                (ROUTE=hazard_route: the route with glass, low obstacles and people that only learned depth sees)"
	@echo "make test       run the test suite (fast tests; 'make test-slow' runs the slow ones)"
	@echo "make lint       ruff"
	@echo "make bench      speed measurements (benchmarks/, ratios measured in one run)"
	@echo "make runtime    the robot's install in .venv-runtime: the runtime alone (no torch, timm, tensorboard, matplotlib, Hydra)"
	@echo "make upstream   .venv-upstream: ultralytics, segment-anything and sam2 in their own environment, for the conformance tests (make test builds it)"

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e '.[dev]'
	touch $(STAMP)

# the robot's install: the fusion runtime and the ROS 2 node need NumPy, OpenCV, ONNX Runtime
# and PyYAML only; the package goes in without its (training) dependencies. rosbags (the
# runtime's bag sink) and rclpy (the node, from the ROS install) are optional.
RUNTIME_VENV ?= .venv-runtime
RUNTIME_DEPS := numpy opencv-python-headless onnxruntime pyyaml

runtime: $(RUNTIME_VENV)/.installed

$(RUNTIME_VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(RUNTIME_VENV)
	$(RUNTIME_VENV)/bin/python -m pip install --quiet $(RUNTIME_DEPS)
	$(RUNTIME_VENV)/bin/python -m pip install --quiet --no-deps -e .
	touch $@

# the upstream tools in an environment of their own (ultralytics pulls the non-headless
# OpenCV): the conformance tests export models with them and run their own predictors
# (tests/upstream/, tests/test_upstream_*.py); make test builds it
UPSTREAM_VENV ?= .venv-upstream
UPSTREAM_DEPS := ultralytics segment-anything onnx onnxruntime

upstream: $(UPSTREAM_VENV)/.installed

$(UPSTREAM_VENV)/.installed:
	$(PYTHON) -m venv $(UPSTREAM_VENV)
	$(UPSTREAM_VENV)/bin/python -m pip install --quiet $(UPSTREAM_DEPS)
	# sam2 builds against the torch already there (its build asks for torch, which an
	# isolated build would fetch again) and without its optional CUDA extension
	SAM2_BUILD_CUDA=0 $(UPSTREAM_VENV)/bin/python -m pip install --quiet --no-build-isolation sam2
	touch $@

# the end-to-end demo: a short recording of the hazard route (docs/sim.md), the V3..V9
# ablation and the route specialist at the demo scale (synthetic data rendered on first
# use), the V9 and route bundles, the runtime over a live synthetic corridor, the hazard
# route driven by the LiDAR alone and by the route specialist. Every step reuses what an
# earlier run produced (the recording, phase fingerprints, up-to-date bundles, make's own
# timestamps for the replay and the simulation).
DEMO_EXP ?= demo
DEMO_BUNDLE ?= export/demo_v9
DEMO_ROUTE ?= export/demo_route
DEMO_DRIVE ?= data/demo_hazard_drive
DEMO_RECORD_LAYOUTS ?= [100,101,102,103,104]
DEMO_SIM_LAYOUTS ?= [100,101,102]
DEMO_RUNS := runs/$(DEMO_EXP)
# no static INT8 in these bundles: the fp32-trained students fail its parity (0.21 m RMSE
# for make specialist ROUTE=hazard_route's, 0.28 m for the demo's V9, against the 0.2 m
# limit; minmax and percentile calibration alike); the runtime drives model.onnx
EXPORT_NO_INT8 := artifacts=[fp32,fp16,engine]

demo: $(STAMP) $(DEMO_DRIVE)/dataset.yaml
	$(VENV)/bin/distill ablate scale=demo experiment=$(DEMO_EXP) roles.route.path=$(DEMO_DRIVE)
	$(VENV)/bin/distill export checkpoint=v9 experiment=$(DEMO_EXP) out=$(DEMO_BUNDLE) $(EXPORT_NO_INT8)
	$(VENV)/bin/distill export checkpoint=route experiment=$(DEMO_EXP) out=$(DEMO_ROUTE) $(EXPORT_NO_INT8)
	@$(MAKE) --no-print-directory $(DEMO_RUNS)/run/table.md $(DEMO_RUNS)/sim/table.md
	@echo ""
	@echo "demo outputs:"
	@echo "  synthetic data    data/synthetic/ (a frame store per data role; look at one: $(VENV)/bin/distill data show data/synthetic/<store>)"
	@echo "  ablation report   $(DEMO_RUNS)/report.md (+ report_metrics.png, report_near_range.png, report_error_maps.png)"
	@echo "  route recording   $(DEMO_DRIVE) (hazard-route episodes driven with ground truth)"
	@echo "  export bundles    $(DEMO_BUNDLE)/, $(DEMO_ROUTE)/ (README.md, manifest.json: parity per artifact)"
	@echo "  runtime replay    $(DEMO_RUNS)/run/table.md, $(DEMO_RUNS)/run/costmap_overlay.png, $(DEMO_RUNS)/run/costmap_overlay.gif"
	@echo "  closed loop       $(DEMO_RUNS)/sim/table.md, $(DEMO_RUNS)/sim/episode.gif, $(DEMO_RUNS)/sim/sim.json"
	@echo "                    (the hazard route: the LiDAR alone beside the demo's route specialist, 300 steps"
	@echo "                    at 96x128; make specialist ROUTE=hazard_route trains the full one in about 20 minutes)"
	@echo "  TensorBoard       $(VENV)/bin/tensorboard --logdir $(DEMO_RUNS)"

$(DEMO_RUNS)/run/table.md: $(DEMO_BUNDLE)/manifest.json
	$(VENV)/bin/distill run synthetic.scenes=[corridor] synthetic.frames=60 configs=[L,L+S,L+D] backend.kind=onnx backend.path=$(DEMO_BUNDLE) out=$(DEMO_RUNS)/run

# the hazard route on fresh seeds of three recorded layouts: the LiDAR alone beside learned
# depth from the demo's specialist, one GIF panel per row
$(DEMO_RUNS)/sim/table.md: $(DEMO_ROUTE)/manifest.json
	$(VENV)/bin/distill sim scene=hazard_route layouts=$(DEMO_SIM_LAYOUTS) seeds=1 sources=[student] config=[L,L+D] bundle=$(DEMO_ROUTE) gif_side_by_side=true out=$(DEMO_RUNS)/sim

# recorded into a temporary folder first, so an interrupted recording is never mistaken for one
$(DEMO_DRIVE)/dataset.yaml: | $(STAMP)
	rm -rf $(DEMO_DRIVE).partial
	$(VENV)/bin/distill sim sources=[gt] scene=hazard_route layouts=$(DEMO_RECORD_LAYOUTS) seeds=1 seed_offset=2000 config=L+D gif=false record=$(DEMO_DRIVE).partial out=$(DEMO_RUNS)/drive
	rm -rf $(DEMO_DRIVE) && mv $(DEMO_DRIVE).partial $(DEMO_DRIVE)

# the deployment-route specialist (docs/recipes.md, docs/sim.md): record the route by driving
# it with ground-truth depth, train the specialist graph (V6's general phases, then
# fine-tuning on the recording) at the route scale, export it and drive the closed loop on
# fresh seeds with the student as the obstacle source.
#   make specialist                     the pillared corridor (40 episodes, seeds 1000..1039;
#                                       driven on seeds 0..9, the student alone)
#   make specialist ROUTE=hazard_route  the hazard route: 24 recorded layouts (100..123, one
#                                       episode each), one phase of 1,000 steps with
#                                       glass-aware targets (recipes/specialist_hazard.yaml),
#                                       driven under L+D beside L+S on 5 recorded layouts
#                                       (seeds 0..1) and on 5 held-out layouts (210..214, 4
#                                       seeds each; 200..204 were the development layouts)
ROUTE ?= nav_corridor_pillars
ifeq ($(ROUTE),hazard_route)
SPEC_EXP ?= specialist_hazard
SPEC_DRIVE ?= data/hazard_drive
SPEC_BUNDLE ?= export/specialist_hazard
SPEC_GRAPH ?= specialist_hazard
SPEC_SCALE ?= hazard
HAZARD_RECORD ?= [$(shell seq -s, 100 123)]
HAZARD_SEEN ?= [100,101,102,103,104]
HAZARD_HELD_OUT ?= [210,211,212,213,214]
SPEC_RECORD_ARGS := scene=hazard_route layouts=$(HAZARD_RECORD) seeds=1 seed_offset=1000 config=L+D
SPEC_EXPORT_ARGS := $(EXPORT_NO_INT8)
else ifeq ($(ROUTE),nav_corridor_pillars)
SPEC_EXP ?= specialist
SPEC_DRIVE ?= data/route_drive
SPEC_BUNDLE ?= export/specialist
SPEC_GRAPH ?= specialist
SPEC_SCALE ?= route
SPEC_RECORD_ARGS := seeds=40 seed_offset=1000
SPEC_EXPORT_ARGS :=
else
$(error ROUTE=$(ROUTE): make specialist knows ROUTE=nav_corridor_pillars (the default) and ROUTE=hazard_route)
endif
SPEC_RUNS := runs/$(SPEC_EXP)

specialist: $(STAMP) $(SPEC_DRIVE)/dataset.yaml
	$(VENV)/bin/distill ablate graph=$(SPEC_GRAPH) scale=$(SPEC_SCALE) experiment=$(SPEC_EXP) roles.route.path=$(SPEC_DRIVE)
	$(VENV)/bin/distill export checkpoint=route experiment=$(SPEC_EXP) out=$(SPEC_BUNDLE) $(SPEC_EXPORT_ARGS)
ifeq ($(ROUTE),hazard_route)
	$(VENV)/bin/distill sim scene=hazard_route layouts=$(HAZARD_SEEN) seeds=2 sources=[student] bundle=$(SPEC_BUNDLE) config=[L+S,L+D] out=$(SPEC_RUNS)/sim_recorded_layouts
	$(VENV)/bin/distill sim scene=hazard_route layouts=$(HAZARD_HELD_OUT) seeds=4 sources=[student] bundle=$(SPEC_BUNDLE) config=L+D gif=false out=$(SPEC_RUNS)/sim_held_out_layouts
else
	$(VENV)/bin/distill sim sources=[gt,student] bundle=$(SPEC_BUNDLE) seeds=10 out=$(SPEC_RUNS)/sim
endif
	@echo ""
	@echo "specialist outputs:"
	@echo "  route recording   $(SPEC_DRIVE) (look at it: $(VENV)/bin/distill data show $(SPEC_DRIVE))"
	@echo "  report            $(SPEC_RUNS)/report.md"
	@echo "  export bundle     $(SPEC_BUNDLE)/manifest.json"
	@echo "  closed loop       $(SPEC_RUNS)/sim*/table.md, $(SPEC_RUNS)/sim*/episode.gif"

# recorded into a temporary folder first, so an interrupted recording is never mistaken for one
$(SPEC_DRIVE)/dataset.yaml: | $(STAMP)
	rm -rf $(SPEC_DRIVE).partial
	$(VENV)/bin/distill sim sources=[gt] $(SPEC_RECORD_ARGS) gif=false record=$(SPEC_DRIVE).partial out=$(SPEC_RUNS)/drive
	rm -rf $(SPEC_DRIVE) && mv $(SPEC_DRIVE).partial $(SPEC_DRIVE)

test: $(STAMP) $(UPSTREAM_VENV)/.installed
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

lint: $(STAMP)
	$(VENV)/bin/ruff check distill tests benchmarks

bench: $(STAMP)
	$(PY) benchmarks/bench_synth.py
	$(PY) benchmarks/bench_dataset.py
	$(PY) benchmarks/bench_runtime.py
	$(PY) benchmarks/bench_sim.py

clean-demo:
	rm -rf $(DEMO_RUNS) $(DEMO_BUNDLE) $(DEMO_ROUTE) $(DEMO_DRIVE)
