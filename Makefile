# Contour Mocap: set-up, tests, demo, benchmarks and packaging. Everything runs from .venv.
PYTHON_BASE ?= python3.11
VENV        := .venv
PY          := $(VENV)/bin/python
SITE        := $(VENV)/lib/python3.11/site-packages
STAMP       := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: venv test demo bench package clean

venv: $(STAMP)

# The repository root is the extension package: link it into the venv as `contour_mocap`
# so tests, tools and benchmarks import it exactly as Blender would.
$(STAMP): requirements.txt
	$(PYTHON_BASE) -m venv $(VENV)
	$(PY) -m pip install --quiet -r requirements.txt
	ln -sfn "$(CURDIR)" "$(SITE)/contour_mocap"
	touch $(STAMP)

test: venv
	$(PY) -m pytest $(PYTEST_ARGS)

demo: venv
	$(PY) tools/demo.py

bench: venv
	$(PY) -m bench.run_all
	$(PY) -m bench.corrections --dataset davis:dog --budget 2 4 8 --joints all --fix refit --out bench_out/corrections_davis_dog.json
	$(PY) -m bench.corrections --dataset gltf:Fox.glb:Walk --budget 2 4 8 --out bench_out/corrections_fox.json
	FUZZ_EXAMPLES=20000 $(PY) -m pytest tests/test_fuzz_parsers.py -q
	$(PY) -m bench.long_footage

package: venv
	$(PY) tools/build_package.py

clean:
	rm -rf build dist demo_out bench_out .pytest_cache
