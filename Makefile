# make install: the virtual environment .venv with CPU torch and the package (editable) with its extras
# make demo:    train DynaDQN on MinAtar Breakout and ALE Pong for a few CPU minutes, save, draw imagined vs real frames
# make test:    the test suite on TEST_WORKERS pytest-xdist workers, one torch thread each (under 15 minutes on 2 cores)
# make docs:    the documentation site (mkdocs, warnings as errors) into site/, its generated pages checked first
# make lint:    ruff's lint and format checks; make type: mypy on the package
PYTHON ?= python3
# where torch comes from: pip's own configuration by default (here it finds the CPU wheel); on a machine where
# PyPI would serve the multi-GB CUDA build, `make install TORCH_INDEX=https://download.pytorch.org/whl/cpu`
TORCH_INDEX ?=
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# TEST_WORKERS=0: one process at torch's default thread count, without xdist
TEST_WORKERS ?= 2
XDIST := -n $(TEST_WORKERS) --dist worksteal

.PHONY: install demo test test-fast docs lint type format bench-quick bench clean

$(STAMP): setup.cfg pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# pinned: an unpinned torch would pull a multi-GB CUDA build
	$(PY) -m pip install -q torch==2.13.0 $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(PY) -m pip install -q -e ".[tests,bench,docs,lint]"
	touch $(STAMP)

install: $(STAMP)

demo: install
	$(PY) examples/demo.py --minatar-timesteps $(or $(MINATAR_TIMESTEPS),30000) --timesteps $(or $(TIMESTEPS),10000) --out demo_output

test: install
	$(PY) -m pytest -q --timeout 900 $(XDIST)

test-fast: install
	$(PY) -m pytest -q -m "not slow" $(XDIST)

docs: install
	$(PY) docs/generate.py --check
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet

lint: install
	$(VENV)/bin/ruff check sb3_dyna tests benchmarks examples docs
	$(VENV)/bin/ruff format --check sb3_dyna tests benchmarks examples docs

type: install
	$(VENV)/bin/mypy

format: install
	$(VENV)/bin/ruff format sb3_dyna tests benchmarks examples docs
	$(VENV)/bin/ruff check --fix sb3_dyna tests benchmarks examples docs

bench-quick: install
	$(PY) benchmarks/throughput.py --quick
	$(PY) benchmarks/sample_efficiency.py --quick
	$(PY) benchmarks/aggregate.py --results benchmarks/results/sample_efficiency_quick
	$(PY) benchmarks/model_quality.py --env MinAtar/Breakout-v1 --timesteps 3000 --rollouts 5 --out benchmarks/results/quick

bench: install
	$(PY) benchmarks/throughput.py
	$(PY) benchmarks/memory.py
	$(PY) benchmarks/sampling.py
	$(PY) benchmarks/profile_step.py
	$(PY) benchmarks/profile_step.py --stage 3
	$(PY) benchmarks/profile_step.py --protocol strong
	$(PY) benchmarks/profile_step.py --protocol strong --stage 3
	$(PY) benchmarks/model_size.py
	$(PY) benchmarks/model_size.py --variants small fc_channels_8 fc_channels_4 --tag fc_channels
	$(PY) benchmarks/model_depth.py
	for g in SpaceInvaders Asterix Seaquest Freeway; do $(PY) benchmarks/model_depth.py --game $$g --schedules one_step || exit 1; done
	$(PY) benchmarks/model_depth.py --game Freeway --schedules one_step --frame-stack 4
	$(PY) benchmarks/profile_step.py --env PongNoFrameskip-v4
	$(PY) benchmarks/profile_step.py --env PongNoFrameskip-v4 --protocol strong
	$(PY) benchmarks/sample_efficiency.py
	$(PY) benchmarks/sample_efficiency.py --games Breakout Freeway SpaceInvaders --methods dyna_validator_t05
	$(PY) benchmarks/aggregate.py
	$(PY) benchmarks/sample_efficiency.py --protocol strong
	# the final grid: the ceiling at its working point, the tuned Dyna-Validator, each with its update-matched control
	$(PY) benchmarks/sample_efficiency.py --protocol strong --methods dyna_emulator_x4 dqn_strong_emulator_x4_updates dyna_validator_tuned dqn_strong_validator_tuned_updates
	# the sampling world model (docs/sampled-model.md): its cost, its grid beside the ceiling and the update-matched control
	$(PY) benchmarks/profile_step.py --env MinAtar/Asterix-v1 --protocol sampled --threads 1
	$(PY) benchmarks/profile_step.py --env MinAtar/Freeway-v1 --protocol sampled --method dyna_sampled_h8_r40k_sure --threads 1
	$(PY) benchmarks/validity_cost.py
	$(PY) benchmarks/pixel_screen.py --game Pong
	$(PY) benchmarks/sample_efficiency.py --protocol strong --methods dyna_sampled dyna_sampled_truth dyna_sampled_all dqn_strong_sampled_updates
	$(PY) benchmarks/sample_efficiency.py --protocol strong --games Freeway --methods dyna_sampled_h8_r40k dyna_sampled_h8_r40k_sure dyna_sampled_h8_r40k_keep
	$(PY) benchmarks/sample_efficiency.py --protocol strong --games SpaceInvaders --methods dyna_sampled_sure
	$(PY) benchmarks/sampled_table.py --online --seeds 0 1 2
	$(PY) benchmarks/aggregate.py --protocol strong
	$(PY) benchmarks/sample_efficiency.py --suite atari --games Pong --methods dqn_sa dyna_validator --seeds 0 --eval-every 25000 --eval-episodes 5
	$(PY) benchmarks/atari_table.py
	$(PY) benchmarks/sample_efficiency.py --suite atari --protocol strong --games Pong --methods dqn_strong --seeds 0 --eval-every 25000 --eval-episodes 5 --checkpoint-every 5000
	$(PY) benchmarks/atari_table.py --results benchmarks/results/strong_atari100k
	$(PY) benchmarks/sample_efficiency.py --suite atari --protocol strong --games Pong --methods dyna_validator_strong --seeds 0 --steps 30000 --eval-every 10000 --eval-episodes 3 --out benchmarks/results/pong_validator_truth
	$(PY) benchmarks/validator_truth.py
	$(PY) benchmarks/model_quality.py --env MinAtar/Breakout-v1 --timesteps 30000 --rollouts 50
	$(PY) benchmarks/model_quality.py --env PongNoFrameskip-v4 --timesteps 10000 --rollouts 20

clean:
	rm -rf $(VENV) demo_output logs site *.egg-info
