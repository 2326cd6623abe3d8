# ccp — the Makefile mirrors CI: `make check` is what .ci/run runs after `make test`.
CARGO ?= cargo
CCP := target/debug/ccp
DEMO := target/demo
VENV := .venv
PYTHON := $(VENV)/bin/python
# The integration tests run the independent Python implementations through this interpreter.
export CCP_PYTHON := $(abspath $(PYTHON))

.PHONY: all build venv tools test check fmt-check clippy doc demo knee-demo bench clean fit-table learn-table

all: build

build:
	$(CARGO) build -q

## venv: the Python packages the tests check our formats against (tests/python/requirements.txt).
venv: $(VENV)/.installed

$(VENV)/.installed: tests/python/requirements.txt
	python3 -m venv $(VENV)
	$(PYTHON) -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
	touch $@

## tools: system programs the tests need: socat makes the pseudo-terminal pairs of tests/slcan.rs
## (installed from Debian's packages when missing; with sudo when not root).
tools:
	@command -v socat >/dev/null 2>&1 || { \
	  sudo=$$([ "$$(id -u)" -eq 0 ] || echo sudo); \
	  $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y socat || \
	    { $$sudo apt-get update && $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y socat; }; }

## test: the whole test suite (unit, integration, doc tests).
test: venv tools
	$(CARGO) test

## check: formatting, lints with warnings denied, docs with warnings denied, tests.
check: fmt-check clippy doc test

fmt-check:
	$(CARGO) fmt --all -- --check

clippy:
	$(CARGO) clippy --all-targets -- -D warnings

doc:
	RUSTDOCFLAGS="-D warnings" $(CARGO) doc --no-deps

## demo: fit the shipped knee and hip curves (free walking) and print a rollout.
demo: build
	@mkdir -p $(DEMO)
	$(CCP) fit-dmp data/gait/schwartz2008_free.csv --period 1.1 \
		--column hip_flexion_mean_deg --column knee_flexion_mean_deg -o $(DEMO)/free.ron
	$(CCP) rollout $(DEMO)/free.ron --samples 11

## knee-demo: the paper's single-DOF test (paper-sine, 11 cycles) with each controller.
knee-demo: build
	@mkdir -p $(DEMO)
	@for c in dmp ccp feedback; do echo "== $$c"; \
	  $(CCP) run --controller $$c --protocol paper-sine -o $(DEMO)/knee-$$c.mcap || exit 1; done
	@echo "== ccp, lag-matched coupling (data/config/knee-lag-matched.ron)"
	@$(CCP) run --config data/config/knee-lag-matched.ron --protocol paper-sine -o $(DEMO)/knee-ccp-lag.mcap

## learn-table: Θ learned online on the knee (seeds 1-5) against DMP-HIL, feedback, hand-set Θ.
learn-table: build
	python3 scripts/learn_table.py 5 target/learn-table

## bench: criterion benchmarks (release build of the benches only).
bench:
	$(CARGO) bench --bench dmp --bench sim --bench learn

clean:
	$(CARGO) clean

SPEEDS := very_slow slow free fast very_fast

## fit-table: fit quality of every shipped hip and knee curve, both solvers (the README's table).
fit-table: build
	@mkdir -p $(DEMO)
	@printf '| speed | joint | solver | nMSE | max error (°) | RMSE (°) |\n|---|---|---|---|---|---|\n'
	@for s in $(SPEEDS); do for solver in ls lwr; do \
	  $(CCP) fit-dmp data/gait/schwartz2008_$$s.csv --speed $$s --leg-length 0.9 --solver $$solver \
	    --column hip_flexion_mean_deg --column knee_flexion_mean_deg -o $(DEMO)/table.ron 2>&1 \
	  | sed -E "s/^([a-z_]+): nMSE ([^,]+), max error ([^°]+)°, RMSE ([^°]+)°.*/| $$s | \1 | $$solver | \2 | \3 | \4 |/"; \
	done; done
