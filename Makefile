# The README's two commands: `make smoke` (install + the smoke DAG on CPU) and `make test`.
PY ?= python3

install:
	$(PY) -m pip install -q -c constraints.txt -e ".[dev]"
	command -v chromium >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq chromium >/dev/null)

smoke: install
	workflow run smoke

test: install
	$(PY) -m pytest

.PHONY: install smoke test
