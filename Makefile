# Two entry points, both self-installing (see README):
#   make course   set up .venv and open the course in JupyterLab
#   make test     set up .venv and run the whole test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.coursekit-installed

.PHONY: course test install

install: $(STAMP)

# Re-install only when the dependency lists change, so the second run is instant.
$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# Pinned on purpose: unpinned, pip would pull a multi-GB CUDA build of torch.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev,cluster]'  # [dev] = [course,sb3] + the test tools
	$(BIN)/python -m ipykernel install --sys-prefix --name coursekit --display-name "Python (coursekit)"
	@# JupyterLab settings (an editable install skips pyproject's data-files): save widget state
	mkdir -p $(VENV)/share/jupyter/lab/settings/overrides.d
	cp coursekit/jupyter/coursekit.json $(VENV)/share/jupyter/lab/settings/overrides.d/
	@# The grader isolates student code with bubblewrap where it can (Linux).
	@command -v bwrap >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
	  && { apt-get install -y -qq bubblewrap >/dev/null 2>&1 \
	       || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq bubblewrap >/dev/null 2>&1; }; }; } \
	  || echo "note: bubblewrap not installed; coursekit grade will run without isolation (install the 'bubblewrap' package)"
	touch $(STAMP)

course: $(STAMP)
	$(BIN)/jupyter lab --notebook-dir=. $$([ "$$(id -u)" = 0 ] && echo --allow-root)

# Three workers on two cores: a worker often waits (kernels starting, sandboxes, subprocesses),
# and with a third one both cores stay busy (measured: 99-100 % busy from start to end, read
# from /proc/stat every 10 s). A file's tests (a notebook's cells) stay on one worker.
test: $(STAMP)
	$(BIN)/python -m pytest -n 3 --dist loadfile
