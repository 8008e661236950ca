# Two commands do everything on a fresh machine:
#   make train   -- the main job (training in simulation); creates .venv on first use
#   make test    -- the test suite (the command CI runs)
# On a machine with apt-installed ROS 2 Jazzy, source /opt/ros/jazzy/setup.bash and add ROS=system:
# the venv then sees the system rclpy and skips the PyPI ROS wheels.

VENV       ?= .venv
PY         := $(VENV)/bin/python
ROS        ?= pip
TORCH_SPEC ?= torch==2.13.0
EXTRAS     := $(if $(filter system,$(ROS)),,ros,)dev,cluster
STAMP      := $(VENV)/.installed-$(ROS)

export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export MUJOCO_GL ?= egl
export OMP_NUM_THREADS ?= 1

RUN        ?= runs/main

.PHONY: install train test lint bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	python3 -m venv $(if $(filter system,$(ROS)),--system-site-packages) $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet "$(TORCH_SPEC)"
	$(VENV)/bin/pip install --quiet -e ".[$(EXTRAS)]"
	touch $@

train: $(STAMP)
	$(PY) -m bringup sim --run-dir $(RUN) $(TRAIN_ARGS)

# Two workers, a test file each at a time (module-scoped graphs stay on one worker), in the order
# tests/conftest.py sets (the sim graph first; xdist would otherwise reorder files by test count);
# the slowest durations are printed at the end. `make test TEST_JOBS=0` runs in one process.
TEST_JOBS  ?= 2

test: $(STAMP)
	$(PY) -m pytest $(if $(filter 0,$(TEST_JOBS)),,-n $(TEST_JOBS) --dist loadfile --no-loadscope-reorder) --durations=15 $(PYTEST_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

BENCH ?= $(wildcard bench/bench_*.py)

bench: $(STAMP)
	@for script in $(BENCH); do echo "== $$script"; $(PY) $$script || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache
