# Two entry points (see README): `make demo` runs the main job, `make test-all` runs the whole test suite
# (what CI runs); `make test` is the fast tier (no `slow` tests), `make lint` ruff + mypy, `make docs` the
# generated parts of docs/, `make lock` the pinned versions of constraints.txt.
# Both create the virtual environment (Python 3.12, editable installs) on first use.
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed-stamp
PLUGINS := policies/lerobot_policy_pacer recipes/envs/lerobot_env_pacer_wipe recipes/envs/lerobot_env_pacer_hopper
export HF_HUB_OFFLINE := 1
export HF_DATASETS_OFFLINE := 1
export WANDB_MODE := offline

.PHONY: install demo test test-all lint docs lock

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt $(addsuffix /pyproject.toml,$(PLUGINS))
	@PYTHON312=$$(command -v python3.12 || ls -d $${PYENV_ROOT:-$$HOME/.pyenv}/versions/3.12*/bin/python 2>/dev/null | tail -n 1); \
	  test -x "$$PYTHON312" || { echo "error: Python 3.12 not found (install it, or pyenv install 3.12.1)"; exit 1; }; \
	  test -x $(PY) || "$$PYTHON312" -m venv $(VENV)
	$(PY) -m pip install -q --upgrade uv
	$(VENV)/bin/uv pip install --python $(PY) -c constraints.txt -e ".[recipes,dev,ray]" $(addprefix -e ,$(PLUGINS))
	@# uv (unlike pip) installs no bytecode, and PYTHONDONTWRITEBYTECODE=1 environments never write any, so
	@# every process would recompile torch and LeRobot: `import lerobot.scripts.lerobot_train` 17.6 s -> 8 s.
	@# Only the installed libraries; the project's own (editable) sources are compiled as usual.
	$(PY) -m compileall -q -j 0 $$($(PY) -c "import sysconfig; print(sysconfig.get_paths()['purelib'])") >/dev/null \
	  || echo "warning: some installed files did not compile to bytecode (imports will be slower)"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/pacer-curate demo

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

test-all: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check pacer_curate tests recipes benchmarks policies
	$(VENV)/bin/mypy

docs: $(STAMP)
	$(PY) -m pacer_curate.docs

# Refresh constraints.txt from the newest versions that pyproject.toml's ranges allow (then run CI).
lock: $(STAMP)
	rm -rf .venv-lock && $(PY) -m venv .venv-lock && .venv-lock/bin/python -m pip install -q uv
	.venv-lock/bin/uv pip install --python .venv-lock/bin/python -e ".[recipes,dev,ray]" $(addprefix -e ,$(PLUGINS))
	{ sed -n '/^#/p' constraints.txt; .venv-lock/bin/uv pip freeze --python .venv-lock/bin/python --exclude-editable; } > constraints.txt.new
	mv constraints.txt.new constraints.txt && rm -rf .venv-lock
