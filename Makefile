# ccp — the Makefile mirrors CI: `make check` is what .ci/run runs after `make test`.
CARGO ?= cargo
CCP := target/debug/ccp
DEMO := target/demo
VENV := .venv
PYTHON := $(VENV)/bin/python
# The integration tests run the independent Python implementations through this interpreter.
export CCP_PYTHON := $(abspath $(PYTHON))

.PHONY: all build install man venv tools test check msrv fmt-check clippy doc demo knee-demo bench bench-fits bench-peers bench-worst-tick bench-worst-tick-aarch64 bench-logging bench-logging-block speed-sitting clean fit-table reproduce learn-table cma-table transfer-table hualex-replay-table phase-table population faults soak fuzz

all: build

build:
	$(CARGO) build -q

## install: `ccp` into cargo's bin directory (~/.cargo/bin), built from this tree with the
## versions of Cargo.lock; `ccp --version` then names the commit. Completions:
## `ccp completions bash > ~/.local/share/bash-completion/completions/ccp` (zsh, fish, …).
install:
	$(CARGO) install --locked --path .

## man: the manual pages (ccp.1, ccp-run.1, …) in target/man; read one with `man -l target/man/ccp-export.1`.
man: build
	$(CCP) man -o target/man

## venv: the Python packages the tests check our formats against (tests/python/requirements.txt).
venv: $(VENV)/.installed

$(VENV)/.installed: tests/python/requirements.txt
	python3 -m venv $(VENV)
	$(PYTHON) -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
	touch $@

## tools: system programs the tests need: socat makes the pseudo-terminal pairs of tests/slcan.rs,
## setpriv and prlimit (util-linux) drop the realtime capabilities in tests/cli/rt.rs (installed
## from Debian's packages when missing; with sudo when not root).
tools:
	@for p in socat:socat setpriv:util-linux prlimit:util-linux; do \
	  command -v $${p%%:*} >/dev/null 2>&1 && continue; pkg=$${p#*:}; \
	  sudo=$$([ "$$(id -u)" -eq 0 ] || echo sudo); \
	  $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y $$pkg || \
	    { $$sudo apt-get update && $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y $$pkg; } || exit 1; \
	done

## test: the whole test suite (unit, integration, doc tests).
test: venv tools
	$(CARGO) test

## check: formatting, lints with warnings denied, docs with warnings denied, tests.
check: fmt-check clippy doc test

## msrv: the declared minimum Rust version (Cargo.toml's rust-version) is one that CI builds
## with. `make check` builds with the machine's toolchain (rustup's 1.95; Debian's rustc-web 1.96
## builds the aarch64 binary); when that toolchain is the declared version, this only says so,
## and when it is newer, `cargo +VERSION check --all-targets --locked` builds with the declared
## one (rustup cannot download toolchains here: a missing one fails, naming it). Why 1.95:
## nalgebra 0.35 and socketcan 4 need 1.89, and the only older toolchain Debian has is 1.85
## (CHANGELOG.md, "Unreleased", Changed).
MSRV := $(shell sed -n 's/^rust-version = "\(.*\)"$$/\1/p' Cargo.toml)
msrv:
	@v=$$($(CARGO) --version | cut -d' ' -f2); \
	case "$$v" in $(MSRV)|$(MSRV).*) echo "msrv: rust-version $(MSRV) is the toolchain make check builds with (cargo $$v)";; \
	*) echo "msrv: cargo is $$v; checking with rust-version $(MSRV)"; \
	   $(CARGO) +$(MSRV) check --all-targets --locked || \
	   { echo "msrv: no working toolchain $(MSRV) (rust-version in Cargo.toml): install it or raise rust-version to one CI builds with" >&2; exit 1; };; esac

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
	@for c in dmp ccp feedback; do echo "== $$c (the paper's set-up, data/config/paper.ron)"; \
	  $(CCP) run --config data/config/paper.ron --controller $$c --protocol paper-sine -o $(DEMO)/knee-$$c.mcap || exit 1; done
	@echo "== ccp, lag-matched coupling (the default, data/config/default-knee.ron)"
	@$(CCP) run --protocol paper-sine -o $(DEMO)/knee-ccp-lag.mcap

## learn-table: Θ learned online (reduced and the paper's parameterisation) and by replay on the
## knee, seeds 1-5, against DMP-HIL, feedback and hand-set Θ (README, "Learning Θ on the knee").
## This and population, phase-table run their independent sessions JOBS at a time (default:
## every core; scripts/jobs.py), the same tables whatever JOBS.
learn-table: build
	python3 scripts/learn_table.py 5 target/learn-table --jobs $(JOBS)

## cma-table: covariance adaptation against σ decay, online and by replay, both
## parameterisations, knee, seeds 1-5 (docs/learning.md).
cma-table: build
	python3 scripts/cma_table.py 5 target/cma-table

## transfer-table: pilots B and C learning 15, 50 and 130 cycles from A's Θ and from Θ = 0 on
## sim:hualex, every Θ evaluated without learning (strap torque) against the pilot's plateau
## (130 cycles from Θ = 0), and the online stopping test; seeds 1-5 (docs/learning.md, Fig. 8).
transfer-table: build
	python3 scripts/transfer_table.py 5 target/transfer-table

## hualex-replay-table: pilot B's recorded walk replayed (learn-ccp --mode replay) on the
## exoskeleton against B learning online alone for 130 cycles; seeds 1-5 (docs/learning.md).
hualex-replay-table: build
	python3 scripts/hualex_replay_table.py 5 target/hualex-replay-table

## population: the population study (docs/population.md): N=8 pilots of `make-pilot
## --population 8 --seed 1` on the exoskeleton with DMP-HIL, feedback, CCP hand-set, learned
## alone and from pilot A's Θ (100 cycles each); release build; not part of reproduce or test.
population:
	$(CARGO) build --release -q
	mkdir -p target/population
	CCP=target/release/ccp python3 scripts/population_study.py 8 target/population 100 --jobs $(JOBS) | tee target/population/population.md

## phase-table: heel-strike timing against the adaptive oscillator as the primitives' phase
## source, DMP-HIL and CCP, on paper-sine, irregular (knee) and walk:free*3,fast*3,slow*3
## (exoskeleton); seeds 1-5 (docs/learning.md, "Continuous phase").
phase-table: build
	python3 scripts/phase_table.py 5 target/phase-table --jobs $(JOBS)

## faults: every fault scenario of data/faults/ on the simulated bus, and the table of fault,
## expected and observed outcome (from the sessions) in target/faults/summary.md (docs/faults.md).
faults: build venv
	$(PYTHON) scripts/faults_table.py $(CCP) target/faults

## soak: an hour of simulated 4-joint walking with full logging (release build): memory flat,
## no record lost (tests/cli/soak.rs; the test suite runs 2 simulated minutes of it).
soak: venv
	CCP_SOAK_MINUTES=60 $(CARGO) test --release --test cli soak -- --nocapture

## bench: criterion benchmarks (release build of the benches only), and the wall-clock
## distribution of the control tick over a simulated exoskeleton walk with learning on.
bench:
	$(CARGO) bench --bench dmp --bench tick --bench sim --bench learn --bench worst_tick

## speed-sitting: every speed figure the README and docs/performance.md quote, in one sitting
## on this machine (bench, bench-worst-tick, bench-peers, bench-logging, make reproduce's time),
## into target/speed-sitting/sitting.md with the CPU, its clock and the load average of each
## step (scripts/speed_sitting.sh; about 20 min; run it on a quiet machine).
speed-sitting: venv
	MAKE="$(MAKE)" PYTHON="$(PYTHON)" scripts/speed_sitting.sh

## bench-logging: what a user gets: the whole `ccp run` process (release build) for the knee
## (learning:300) and the exoskeleton (walk:free*130), timed from exec to exit, with the session
## written to a file, for each encoding (json, protobuf) and chunk compression (zstd, lz4, none):
## × real time, CPU per simulated second, bytes per joint and tick
## (scripts/bench_logging.py; docs/performance.md, "Logging"). Before and after a change in one
## sitting: `make bench-logging BENCH_LOGGING_ARGS='--against OLD/ccp'`.
bench-logging: venv
	$(CARGO) build --release
	$(PYTHON) scripts/bench_logging.py target/release/ccp target/bench-logging --encoding json --encoding protobuf --compression zstd --compression lz4 --compression none $(BENCH_LOGGING_ARGS)

## bench-logging-block: the same for the knee and the exoskeleton with zstd, the default
## encoding against the opt-in block encodings (`--encoding protobuf-block`, f64 columns;
## `protobuf-block-f32`): docs/performance.md, "What ≤ 50 bytes per joint and tick takes".
bench-logging-block: venv
	$(CARGO) build --release
	$(PYTHON) scripts/bench_logging.py target/release/ccp target/bench-logging-block --case knee --case exoskeleton --encoding protobuf --encoding protobuf-block --encoding protobuf-block-f32 $(BENCH_LOGGING_ARGS)

## bench-worst-tick: the instructions of every control tick of that walk, counted by callgrind
## (benches/worst_tick.rs; valgrind must be installed): the worst tick, by kind, and what it
## takes on a Cortex-A72 / A76 (docs/performance.md).
bench-worst-tick:
	$(CARGO) bench --bench worst_tick -- --count

## bench-worst-tick-aarch64: the same counts in AArch64 instructions: benches/worst_tick.rs built
## for aarch64 and run under qemu-aarch64 with a TCG plugin that counts the guest's
## instructions between the benchmark's markers (benches/qemu/insn_count.c, built here with the
## host's gcc), once with the NEON builds of the refit's loops and once with the portable code
## (`--features portable-aarch64`), then the two side by side (docs/performance.md).
QEMU_INSN_PLUGIN := target/qemu/insn_count.so
# `cargo test --release` rather than `cargo bench`: the release profile of test-aarch64-build, whose
# dependencies are then built already (the bench profile adds debug information, a second copy).
ARM_BENCH = CCP_QEMU_INSN_PLUGIN=$(abspath $(QEMU_INSN_PLUGIN)) $(ARM_CARGO) test $(ARM_FLAGS) \
  --bench worst_tick
bench-worst-tick-aarch64: aarch64-tools $(QEMU_INSN_PLUGIN)
	$(ARM_BENCH) --features portable-aarch64 -- --count --summary target/worst-tick-aarch64-portable.tsv
	$(ARM_BENCH) -- --count --summary target/worst-tick-aarch64-neon.tsv
	$(ARM_BENCH) -- --compare target/worst-tick-aarch64-portable.tsv target/worst-tick-aarch64-neon.tsv

$(QEMU_INSN_PLUGIN): benches/qemu/insn_count.c
	@mkdir -p $(@D)
	gcc -shared -fPIC -O2 -Wall -Wextra -o $@ $<

## bench-fits: only the fit lines of bench-worst-tick (`fit-dmp`'s fits: from scratch, a following
## curve with the grid's work kept, the whole file per curve, the original), counted by callgrind;
## keeps target/fits.callgrind for callgrind_annotate (docs/performance.md, "Fitting").
bench-fits:
	$(CARGO) bench --bench worst_tick -- --fits

## bench-peers: ccp's 25-kernel DMP (fit, 1 s rollout at 1 kHz, step, reproduction RMSE) against
## movement-primitives and pydmps from PyPI, timed in one run on the same knee cycle
## (scripts/bench_peers.py; the packages in target/bench-peers-venv; docs/performance.md).
PEERS_VENV := target/bench-peers-venv
bench-peers: $(PEERS_VENV)/.installed
	CARGO="$(CARGO)" $(PEERS_VENV)/bin/python scripts/bench_peers.py

$(PEERS_VENV)/.installed: scripts/bench_peers_requirements.txt
	python3 -m venv $(PEERS_VENV)
	$(PEERS_VENV)/bin/python -m pip install --quiet --disable-pip-version-check -r $<
	touch $@

clean:
	$(CARGO) clean

FUZZ_SECONDS ?= 60
FUZZ_CARGO ?= cargo +nightly
FUZZ_TARGET_DIR ?= fuzz/target
FUZZ_TARGETS := $(notdir $(basename $(wildcard fuzz/fuzz_targets/*.rs)))

## fuzz: every fuzz target of fuzz/ (docs/fuzzing.md) for FUZZ_SECONDS (default 60) each, one after
## the other, from the seeds in fuzz/seeds/<target> (new inputs go to fuzz/corpus/<target>, crashes
## to fuzz/artifacts/<target>); installs the nightly toolchain and cargo-fuzz when missing. Not in CI.
fuzz:
	@rustup toolchain list | grep -q '^nightly' || rustup toolchain install nightly --profile minimal
	@command -v cargo-fuzz >/dev/null 2>&1 || cargo install cargo-fuzz
	@failed=; for t in $(FUZZ_TARGETS); do echo "== fuzz $$t ($(FUZZ_SECONDS) s)"; \
	  mkdir -p fuzz/corpus/$$t; \
	  $(FUZZ_CARGO) fuzz run --target-dir $(abspath $(FUZZ_TARGET_DIR)) $$t fuzz/corpus/$$t fuzz/seeds/$$t -- \
	    -max_total_time=$(FUZZ_SECONDS) -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=512 \
	    || failed="$$failed $$t"; done; \
	[ -z "$$failed" ] || { echo "fuzz: failed:$$failed (inputs in fuzz/artifacts)"; exit 1; }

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

## reproduce: the paper's experiments (Sec. III) from the CLI stages, then `ccp report --from`
## into target/reproduce (report.md, results.json, CSV, SVG). File targets, run JOBS at a time
## (default: every core, `nproc`; `make reproduce JOBS=1` runs one after the other); a re-run
## redoes only what changed. A run that ends in the safe state (exit code 1) is a result. Each
## command is the one `ccp report` runs itself (the list: `ccp report --plan --from
## target/reproduce/sessions`; a test compares the two).
RCCP := target/release/ccp
REPRO ?= target/reproduce
S := $(REPRO)/sessions
N_SEEDS ?= 5
SEEDS := $(shell seq 1 $(N_SEEDS))
CFG := data/config
EVAL_WALK := walk:free*4,fast*4,free*3
# exit code 1 (the safe state) is a result; stderr goes beside the output
SAFE = 2> $@.log || [ $$? -eq 1 ]
# The sessions' format: protobuf in LZ4 chunks, from which the report reads the same records,
# bit for bit, as from the default JSON in zstd (its tables, figures and results.json are the
# same), for about half the CPU of writing and reading them (docs/performance.md, "make
# reproduce"). The same words as `report::plan::SESSION_FORMAT`, which `ccp report` runs.
SESSION_FORMAT := --encoding protobuf --compression lz4
KNEE := dmp feedback ccp ccp-lag learned replayed
SESSIONS := $(foreach s,$(SEEDS), \
  $(foreach c,$(KNEE),$(S)/knee-$(c)-s$(s).mcap $(S)/knee-irregular-$(c)-s$(s).mcap) \
  $(S)/knee-learn-s$(s).mcap $(S)/knee-learn-s$(s).theta.ron $(S)/knee-walk-s$(s).mcap \
  $(S)/knee-replay-s$(s).theta.ron \
  $(foreach p,A B C,$(S)/hualex-learn-$(p)-s$(s).mcap $(S)/hualex-learn-$(p)-s$(s).theta.ron) \
  $(foreach p,B C,$(S)/hualex-learn-alone-$(p)-s$(s).mcap $(S)/hualex-learn-alone-$(p)-s$(s).theta.ron) \
  $(foreach p,B C,$(foreach w,before after alone dmp feedback,$(S)/hualex-$(w)-$(p)-s$(s).mcap)))

JOBS ?= $(shell nproc 2>/dev/null || echo 2)

# The sessions are independent files with their dependencies (pilot A -> B -> C) spelled out
# below, so make schedules them on every core; a sub-make because a makefile cannot give
# itself -j (docs/performance.md, "make reproduce").
reproduce:
	$(MAKE) --no-print-directory -j$(JOBS) $(REPRO)/report.md

# Every session and Θ file is a result: none is an intermediate file to delete.
.SECONDARY:

$(REPRO)/report.md: $(SESSIONS) $(RCCP)
	$(RCCP) report --from $(S) --out $(REPRO) --seeds $(N_SEEDS)

$(RCCP): Cargo.toml Cargo.lock $(shell find src -name '*.rs') $(wildcard $(CFG)/*.ron)
	$(CARGO) build --release -q

$(S):
	mkdir -p $@

# The knee on paper-sine and on the irregular walk (Table III, Figs 5, 6).
$(S)/knee-dmp-s%.mcap: $(RCCP) | $(S)
	$(RCCP) run --config $(CFG)/paper.ron --controller dmp --protocol paper-sine $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-feedback-s%.mcap: $(RCCP) | $(S)
	$(RCCP) run --config $(CFG)/paper.ron --controller feedback --protocol paper-sine $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-ccp-s%.mcap: $(RCCP) | $(S)
	$(RCCP) run --config $(CFG)/paper.ron --controller ccp --protocol paper-sine $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-ccp-lag-s%.mcap: $(RCCP) $(CFG)/knee-lag-matched.ron | $(S)
	$(RCCP) run --config $(CFG)/knee-lag-matched.ron --protocol paper-sine $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-learned-s%.mcap: $(S)/knee-learn-s%.theta.ron $(CFG)/knee-lag-matched.ron
	$(RCCP) run --config $(CFG)/knee-lag-matched.ron --params $< --protocol paper-sine $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-replayed-s%.mcap: $(S)/knee-replay-s%.theta.ron $(CFG)/knee-lag-matched.ron
	$(RCCP) run --config $(CFG)/knee-lag-matched.ron --params $< --protocol paper-sine $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-irregular-dmp-s%.mcap: $(RCCP) | $(S)
	$(RCCP) run --config $(CFG)/paper.ron --controller dmp --protocol irregular $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-irregular-feedback-s%.mcap: $(RCCP) | $(S)
	$(RCCP) run --config $(CFG)/paper.ron --controller feedback --protocol irregular $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-irregular-ccp-s%.mcap: $(RCCP) | $(S)
	$(RCCP) run --config $(CFG)/paper.ron --controller ccp --protocol irregular $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-irregular-ccp-lag-s%.mcap: $(RCCP) $(CFG)/knee-lag-matched.ron | $(S)
	$(RCCP) run --config $(CFG)/knee-lag-matched.ron --protocol irregular $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-irregular-learned-s%.mcap: $(S)/knee-learn-s%.theta.ron $(CFG)/knee-lag-matched.ron
	$(RCCP) run --config $(CFG)/knee-lag-matched.ron --params $< --protocol irregular $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-irregular-replayed-s%.mcap: $(S)/knee-replay-s%.theta.ron $(CFG)/knee-lag-matched.ron
	$(RCCP) run --config $(CFG)/knee-lag-matched.ron --params $< --protocol irregular $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)

# Learning on the knee: online (Figs 3, 4), and by replaying a recorded walk.
$(S)/knee-learn-s%.mcap $(S)/knee-learn-s%.theta.ron: $(RCCP) $(CFG)/knee-learn.ron | $(S)
	$(RCCP) run --config $(CFG)/knee-learn.ron --learn --params-out $(S)/knee-learn-s$*.theta.ron $(SESSION_FORMAT) --seed $* -o $(S)/knee-learn-s$*.mcap $(SAFE)
$(S)/knee-walk-s%.mcap: $(RCCP) $(CFG)/knee-learn.ron | $(S)
	$(RCCP) run --config $(CFG)/knee-learn.ron --protocol learning:40 $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/knee-replay-s%.theta.ron: $(S)/knee-walk-s%.mcap
	$(RCCP) learn-ccp $< --mode replay --cycles 16 --iterations 15 --seed $* -o $@ 2> $@.log

# The exoskeleton: pilots A -> B -> C, each from the previous Θ (Fig. 8, Table IV), and the
# evaluation walk before and after learning, beside DMP-HIL and feedback (Table V, Fig. 9).
$(S)/hualex-learn-A-s%.mcap $(S)/hualex-learn-A-s%.theta.ron: $(RCCP) $(CFG)/hualex-learn.ron | $(S)
	$(RCCP) run --config $(CFG)/hualex-learn.ron --learn --pilot A --params-out $(S)/hualex-learn-A-s$*.theta.ron $(SESSION_FORMAT) --seed $* -o $(S)/hualex-learn-A-s$*.mcap $(SAFE)
$(S)/hualex-learn-B-s%.mcap $(S)/hualex-learn-B-s%.theta.ron: $(S)/hualex-learn-A-s%.theta.ron
	$(RCCP) run --config $(CFG)/hualex-learn.ron --learn --pilot B --params $< --cycles 50 --params-out $(S)/hualex-learn-B-s$*.theta.ron $(SESSION_FORMAT) --seed $* -o $(S)/hualex-learn-B-s$*.mcap $(SAFE)
$(S)/hualex-learn-C-s%.mcap $(S)/hualex-learn-C-s%.theta.ron: $(S)/hualex-learn-B-s%.theta.ron
	$(RCCP) run --config $(CFG)/hualex-learn.ron --learn --pilot C --params $< --cycles 50 --params-out $(S)/hualex-learn-C-s$*.theta.ron $(SESSION_FORMAT) --seed $* -o $(S)/hualex-learn-C-s$*.mcap $(SAFE)
$(S)/hualex-before-B-s%.mcap: $(S)/hualex-learn-A-s%.theta.ron
	$(RCCP) run --config $(CFG)/hualex-learn.ron --params $< --pilot B --protocol '$(EVAL_WALK)' $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/hualex-after-B-s%.mcap: $(S)/hualex-learn-B-s%.theta.ron
	$(RCCP) run --config $(CFG)/hualex-learn.ron --params $< --pilot B --protocol '$(EVAL_WALK)' $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/hualex-before-C-s%.mcap: $(S)/hualex-learn-B-s%.theta.ron
	$(RCCP) run --config $(CFG)/hualex-learn.ron --params $< --pilot C --protocol '$(EVAL_WALK)' $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/hualex-after-C-s%.mcap: $(S)/hualex-learn-C-s%.theta.ron
	$(RCCP) run --config $(CFG)/hualex-learn.ron --params $< --pilot C --protocol '$(EVAL_WALK)' $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/hualex-learn-alone-B-s%.mcap $(S)/hualex-learn-alone-B-s%.theta.ron: $(RCCP) $(CFG)/hualex-learn.ron | $(S)
	$(RCCP) run --config $(CFG)/hualex-learn.ron --learn --pilot B --params-out $(S)/hualex-learn-alone-B-s$*.theta.ron $(SESSION_FORMAT) --seed $* -o $(S)/hualex-learn-alone-B-s$*.mcap $(SAFE)
$(S)/hualex-learn-alone-C-s%.mcap $(S)/hualex-learn-alone-C-s%.theta.ron: $(RCCP) $(CFG)/hualex-learn.ron | $(S)
	$(RCCP) run --config $(CFG)/hualex-learn.ron --learn --pilot C --params-out $(S)/hualex-learn-alone-C-s$*.theta.ron $(SESSION_FORMAT) --seed $* -o $(S)/hualex-learn-alone-C-s$*.mcap $(SAFE)
$(S)/hualex-alone-B-s%.mcap: $(S)/hualex-learn-alone-B-s%.theta.ron
	$(RCCP) run --config $(CFG)/hualex-learn.ron --params $< --pilot B --protocol '$(EVAL_WALK)' $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/hualex-alone-C-s%.mcap: $(S)/hualex-learn-alone-C-s%.theta.ron
	$(RCCP) run --config $(CFG)/hualex-learn.ron --params $< --pilot C --protocol '$(EVAL_WALK)' $(SESSION_FORMAT) --seed $* -o $@ $(SAFE)
$(S)/hualex-dmp-%.mcap: $(RCCP) | $(S)
	$(RCCP) run --config $(CFG)/paper.ron --bus sim:hualex --controller dmp --pilot $(word 1,$(subst -s, ,$*)) --protocol '$(EVAL_WALK)' $(SESSION_FORMAT) --seed $(word 2,$(subst -s, ,$*)) -o $@ $(SAFE)
$(S)/hualex-feedback-%.mcap: $(RCCP) | $(S)
	$(RCCP) run --config $(CFG)/paper.ron --bus sim:hualex --controller feedback --pilot $(word 1,$(subst -s, ,$*)) --protocol '$(EVAL_WALK)' $(SESSION_FORMAT) --seed $(word 2,$(subst -s, ,$*)) -o $@ $(SAFE)

## ---- The exoskeleton's ARM computer (docs/field.md, section 7) ----------------------------------
## aarch64: the release binary for aarch64-unknown-linux-gnu (Raspberry Pi 4/5, Jetson) in
## target/aarch64, cross-built with Debian's Rust (rustc-web 1.96 and its arm64 standard
## library: rustup cannot fetch other targets here) and gcc-aarch64-linux-gnu (the linker, and
## zstd's and lz4's C code); packaging/cross-tools.sh installs them when missing.
## test-aarch64: the test suite built for aarch64 and run under qemu-user (each test binary
## through the cargo runner; the `ccp` the tests spawn through binfmt_misc), less the tests that
## need real time or minutes under emulation (ARM_SKIP says which and why), then `arm-checks`:
## `same-numbers` and the arm64 package.
## same-numbers: fit-dmp, simulated runs and a learn-ccp replay, x86_64 against aarch64 under
## qemu, byte for byte (packaging/same-numbers.sh).
## deb: ccp_<version>_amd64.deb and ccp_<version>_arm64.deb in target/deb (packaging/build-deb.sh),
## each unpacked with dpkg -x and its binary, helpers and configuration run (under qemu for arm64).
.PHONY: aarch64-tools aarch64 test-aarch64-build test-aarch64 test-aarch64-cli arm-checks same-numbers deb

AARCH64 := aarch64-unknown-linux-gnu
ARM_DIR := target/aarch64
ARM_CCP := $(ARM_DIR)/$(AARCH64)/release/ccp
# No -L (QEMU_LD_PREFIX): the aarch64 programs load ld.so, libc and libgcc_s all from Debian's
# libc6:arm64 and libgcc-s1:arm64. With -L at libc6-arm64-cross's sysroot, ld.so came from there
# (glibc 2.36-8cross1) and libc.so.6 from libc6:arm64 (2.36-9+deb12u15, found through the host's
# ld.so.cache): their private _rtld_global differs (0x11a0 against 0x11a8 bytes), and the first
# pthread_create looped for ever walking a stack-cache list the older ld.so never set up; that
# was the `ccp run` that never finished (docs/field.md, "Measured under emulation").
ARM_QEMU := qemu-aarch64
ARM_CARGO := env -u QEMU_LD_PREFIX RUSTC=/usr/bin/rustc RUSTDOC=/usr/bin/rustdoc \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
  CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc AR_aarch64_unknown_linux_gnu=aarch64-linux-gnu-ar \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER=$(ARM_QEMU) \
  /usr/bin/cargo
ARM_FLAGS := --locked --release --target $(AARCH64) --target-dir $(ARM_DIR)
DEB_VERSION := $(shell sed -n 's/^version = "\(.*\)"$$/\1/p' Cargo.toml | head -1)

aarch64-tools:
	packaging/cross-tools.sh

aarch64: aarch64-tools
	$(ARM_CARGO) build -q $(ARM_FLAGS)

# The test binaries of the suite, built for aarch64 (the release profile of the shipped binary;
# the dev-dependencies' features make cargo build its own copy of the dependencies and of ccp).
ARM_LIB_TESTS := --lib --bins $(addprefix --test ,alloc can fuzz_regressions session)
ARM_TESTS := $(ARM_LIB_TESTS)
test-aarch64-build: aarch64-tools
	$(ARM_CARGO) test -q $(ARM_FLAGS) $(ARM_TESTS) --no-run

# What runs under qemu (ARM_TESTS): the library's and the binary's unit tests, the allocation,
# CAN, fuzz regression and session tests. The CLI tests (tests/cli, which spawn the aarch64
# `ccp` through binfmt_misc) pass under qemu with ARM_CLI_SKIP left out (`make test-aarch64-cli`)
# but are not in CI's run: they took 25 min on the loaded machine, and `same-numbers` runs the
# aarch64 `ccp` end to end (fit, knee and exoskeleton runs, online and replay learning) and
# compares its outputs with x86's byte for byte. Left out (ARM_SKIP, and binaries not in
# ARM_TESTS), and why:
# - tests/slcan.rs: pty pairs and sim-nodes in step with a 1 kHz wall-clock loop across
#   processes under a 20 ms watchdog; qemu translates every instruction;
# - a signal or a kill timed against a wall-clock run (recover's killed run and SIGTERM,
#   Ctrl-C, the 100 ms signal ramp): measured, recover's SIGTERM test fails under qemu;
# - minutes under qemu, for code that `same-numbers` covers bit for bit or that does no
#   arithmetic of its own: the learning tests (cli learn::, online and replay: same-numbers
#   compares an online-learned and a replayed Θ byte for byte), the quick report and the
#   `make reproduce` plan, the soak, tests/properties.rs (proptest's cases, > 5 min), the
#   session tests that re-validate with Python's mcap (same-numbers shows the aarch64 sessions
#   are the x86 ones byte for byte, which `make test` validates) and that cut a stream at
#   every offset, and rollout's closed pipe (a 110 000-sample rollout: it passes under qemu,
#   in 24 s alone on the loaded machine).
# - the library's two tests of an SLCAN bus over a pty (the USBtin status reply, the node
#   protocol's bus-off through `World::prepare`): `SlcanBus::open` fails under qemu-user with
#   ENOSYS ("Function not implemented": a serial-port ioctl qemu does not emulate), as
#   tests/slcan.rs would; `make test` runs them.
# (Two runs: a filter is a substring of the test's path, and the library has modules named
# learn, report and recover too.)
ARM_SKIP := python_mcap_validates recover_rebuilds_a_cut_stream \
  a_usbtin_status_reply_with_bit_7_is_bus_off an_adapters_bus_off_is_a_fault
ARM_CLI_SKIP := recover::a_killed_run recover::sigterm run::ctrl_c safety::a_signal_ramps \
  learn:: report:: soak:: rollout::a_closed_pipe

test-aarch64: test-aarch64-build venv
	$(ARM_CARGO) test $(ARM_FLAGS) $(ARM_LIB_TESTS) -- $(addprefix --skip ,$(ARM_SKIP))
	$(MAKE) --no-print-directory arm-checks

## test-aarch64-cli: the CLI tests too, under qemu (long: not in CI).
test-aarch64-cli: test-aarch64-build venv
	$(ARM_CARGO) test $(ARM_FLAGS) --test cli -- $(addprefix --skip ,$(ARM_CLI_SKIP))

# The same numbers on both architectures, and the arm64 package, from the aarch64 binary that
# is there (the test build's, or `make aarch64`'s).
arm-checks: build
	@test -x $(ARM_CCP) || { echo "no $(ARM_CCP): run make aarch64" >&2; exit 2; }
	packaging/same-numbers.sh $(CCP) $(ARM_CCP) target/same-numbers
	packaging/build-deb.sh $(ARM_CCP) arm64 target/deb-check
	packaging/test-deb.sh target/deb-check/ccp_$(DEB_VERSION)_arm64.deb

same-numbers: aarch64 build
	packaging/same-numbers.sh $(CCP) $(ARM_CCP) target/same-numbers

## deb: the two packages; the amd64 binary is the release build of `make reproduce`.
DEB_DIR := target/deb
deb: aarch64 $(RCCP)
	packaging/build-deb.sh $(RCCP) amd64 $(DEB_DIR)
	packaging/build-deb.sh $(ARM_CCP) arm64 $(DEB_DIR)
	packaging/test-deb.sh $(DEB_DIR)/ccp_$(DEB_VERSION)_amd64.deb
	packaging/test-deb.sh $(DEB_DIR)/ccp_$(DEB_VERSION)_arm64.deb
