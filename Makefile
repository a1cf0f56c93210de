# Two entry points: `make app` (install + start the app on a bundled sample) and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: app test install browser clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, pinned: this exact spec takes the CPU wheel on disk (any other spec pulls CUDA).
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

browser:
	@command -v chromium >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq chromium)

app: $(STAMP)
	$(VENV)/bin/finger3d app

test: $(STAMP) browser
	$(PY) -m pytest -q

clean:
	rm -rf $(VENV)
