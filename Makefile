# The two commands of the README:
#   make demo   runs the main job, the paper experiment (creates or reuses $(VENV))
#   make test   runs the test suite (creates or reuses $(VENV))
# VENV may point at an existing environment so that nothing is installed twice.

VENV ?= .venv
PYTHON ?= python3.11
PY := $(VENV)/bin/python
STAMP := $(VENV)/.guardian-policy-installed
OUT ?= outputs/experiment
WORKERS ?= 2
export HF_HUB_OFFLINE := 1
export MUJOCO_GL := osmesa
export PYOPENGL_PLATFORM := osmesa
export SDL_VIDEODRIVER := dummy

.PHONY: install sysdeps demo test lint bench clean

# Debian's libosmesa6 gives MuJoCo (gymnasium-robotics) offscreen rendering without a screen.
sysdeps:
	@dpkg -s libosmesa6 >/dev/null 2>&1 || { \
	  echo "installing libosmesa6 (MuJoCo offscreen rendering)"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libosmesa6 >/dev/null; }

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml plugins/lerobot_policy_guardian/pyproject.toml | $(PY)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev,lunar]'
	# LeRobot imports plugins by their distribution's name (lerobot_policy_*): the guardian
	# policy type and the canyon / forest env types for lerobot-train and lerobot-eval
	$(PY) -m pip install -q --no-deps --no-build-isolation -e plugins/lerobot_policy_guardian
	@touch $(STAMP)

install: sysdeps $(STAMP)

demo: install
	$(VENV)/bin/guardian-policy experiment recipes/experiment_canyon.yaml --out=$(OUT) --workers=$(WORKERS)

test: install
	$(PY) -m pytest -q

lint: install
	$(VENV)/bin/ruff check guardian_policy tests examples

bench: install
	$(VENV)/bin/guardian-policy bench all

clean:
	rm -rf outputs .pytest_cache
