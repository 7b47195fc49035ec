# Two commands on a fresh machine:  `make demo` (main job on embedded defaults) and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test install fmu gl bench-cpu clean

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

# Main job on embedded defaults: the shipped low-fidelity policy, zero-shot in the Exudyn model with the native
# hydraulics, fine-tuned there, evaluated again, report + plots + videos in out/transfer (≈ 8 min on 2 cores).
demo: install
	$(PY) -m fidelity.lowfi.mjcf --out out/forwarder.xml
	@# an interrupted demo resumes where it stopped; a finished one is kept (nothing is overwritten)
	@if [ -f out/transfer/report.json ]; then echo "out/transfer/report.md is from a finished run; rm -r out/transfer to run it again"; \
	else MUJOCO_GL=egl $(PY) -m transfer.finetune --out out/transfer; fi

test: install
	$(PY) -m pytest -q

bench-cpu: install
	$(PY) benchmarks/env_throughput.py --device cpu
	$(PY) benchmarks/hydraulics_throughput.py

clean:
	rm -rf $(VENV) out
