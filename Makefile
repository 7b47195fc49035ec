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

# Main job on embedded defaults. Until transfer.finetune exists: the scripted oracle on 256 randomized episodes,
# a video of one loading cycle and the generated MJCF.
demo: install
	$(PY) -m fidelity.mjcf --out out/forwarder.xml
	$(PY) -m fidelity.oracle --episodes 256 --seed 0 --json out/oracle.json
	MUJOCO_GL=egl $(PY) -m fidelity.render --out out/oracle_episode.mp4 --every 2

test: install
	$(PY) -m pytest -q

bench-cpu: install
	$(PY) benchmarks/env_throughput.py --device cpu
	$(PY) benchmarks/hydraulics_throughput.py

clean:
	rm -rf $(VENV) out
