# Two commands on a fresh machine:  `make demo` (main job on embedded defaults) and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo demo-full test install fmu gl bench-cpu clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $(STAMP)

install: $(STAMP) gl

# Headless OpenGL for MuJoCo's offscreen renderer (EGL with Mesa's software driver on a CPU machine).
gl:
	@if ! ldconfig -p | grep -q 'libEGL.so.1'; then \
	  if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && apt-get install -y -qq libegl1 libgl1-mesa-dri libosmesa6 >/dev/null; \
	  else echo "install libegl1 + libgl1-mesa-dri (or libosmesa6) for rendering"; fi; fi

fmu: install
	$(PY) -m hydraulics.fmus.build --out hydraulics/fmus/build

# Main job on embedded defaults: the shipped low-fidelity policy (policies/checkpoints/dart_dr.pt), zero-shot in the
# Exudyn model with the hydraulic actuators, fine-tuned there (DAgger, demo budget: 16 evaluation episodes before and
# after, 2 refit rounds + 1 measuring round of 16 episodes, 128 low-fi anchor demonstrations), evaluated again;
# report, plots and videos in out/transfer. How long it takes: README.md (Set-up), from the committed run's report
# (transfer/results/demo/report.md).
# `make demo-full` runs the full budget (transfer.finetune --full: 64 evaluation episodes, 5 + 1 rounds of 64 episodes,
# 1024 anchor demonstrations) into out/transfer_full.
demo: install
	$(PY) -m fidelity.lowfi.mjcf --out out/forwarder.xml
	@# an interrupted demo resumes where it stopped; a finished one is kept (nothing is overwritten)
	@if [ -f out/transfer/report.json ]; then echo "out/transfer/report.md is from a finished run; rm -r out/transfer to run it again"; \
	else MUJOCO_GL=egl $(PY) -m transfer.finetune --out out/transfer; fi

demo-full: install
	@if [ -f out/transfer_full/report.json ]; then echo "out/transfer_full/report.md is from a finished run; rm -r out/transfer_full to run it again"; \
	else MUJOCO_GL=egl $(PY) -m transfer.finetune --full --out out/transfer_full; fi

test: install
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q

bench-cpu: install
	$(PY) benchmarks/env_throughput.py --device cpu
	$(PY) benchmarks/hydraulics_throughput.py

clean:
	rm -rf $(VENV) out
