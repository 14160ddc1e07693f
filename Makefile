# solostep: `make demo` then `make test` on a fresh clone.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.installed

.PHONY: install demo test test-fast test-avx2 bench clean

# a changed kernel rebuilds the compiled modules too
$(STAMP): pyproject.toml constraints.txt setup.py native_common.h envs/_native.c mpc/_native.c
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade "pip>=24"
	$(PIP) install -q -c constraints.txt torch==2.13.0
	PIP_CONSTRAINT=constraints.txt $(PIP) install -q -c constraints.txt -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/solostep walk --planner heuristic --command 0.3,0,0 --duration 10 --seed 0 --plot demo_walk.png --json demo_walk.json
	# every shipped baseline (baselines/NAME) on its own suite, a few episodes each
	MPLBACKEND=Agg OMP_NUM_THREADS=1 $(PY) -m train.baselines evaluate --root baselines --episodes 3 --out out/demo_baselines

test: $(STAMP)
	OMP_NUM_THREADS=1 MPLBACKEND=Agg $(PY) -m pytest -q

# the suite without the long integration tests (@pytest.mark.slow)
test-fast: $(STAMP)
	OMP_NUM_THREADS=1 MPLBACKEND=Agg $(PY) -m pytest -q -m "not slow"

# the suite without the slow tests again, numpy's and torch's AVX-512 code paths switched off:
# on an AVX-512 host this is what an AVX2 host computes (CI runs both passes)
AVX2_ONLY := ATEN_CPU_CAPABILITY=avx2 NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR"
test-avx2: $(STAMP)
	$(AVX2_ONLY) OMP_NUM_THREADS=1 MPLBACKEND=Agg $(PY) -m pytest -q -m "not slow"

bench: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) -m benchmarks.run_all

clean:
	rm -rf $(VENV) runs datasets *.png *.json .pytest_cache
