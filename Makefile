# rodcal: the two commands a user types are `make serve` and `make test`;
# both run the set-up first, which installs only what is missing.

PORT ?= 8080
CHROMIUM ?= /usr/bin/chromium
CHROMEDRIVER ?= /usr/bin/chromedriver
export CHROMIUM CHROMEDRIVER
# cargo install puts wasm-bindgen here, which need not be on the caller's PATH.
export PATH := $(or $(CARGO_HOME),$(HOME)/.cargo)/bin:$(PATH)

SHELL := bash
.SHELLFLAGS := -euo pipefail -c
# The steps share 2 cores and one target/ directory: one at a time.
.NOTPARALLEL:
.DEFAULT_GOAL := help
# Targets that need the set-up depend on $(SETUP); `make test` runs it once
# and then its layers with NO_SETUP=1.
SETUP := $(if $(NO_SETUP),,setup)

.PHONY: help setup wasm dist size serve test test-native test-wasm test-e2e test-fuzz bench clean distclean

help:
	@echo 'make serve      set up, build the wasm (release) and dist/, serve it on http://localhost:$(PORT)/ (PORT=... changes it)'
	@echo 'make test       set up, then every test: native cargo test, wasm in headless Chromium, page e2e (Playwright), a short fuzz run'
	@echo 'make setup      install what is missing: wasm32 target, wasm-bindgen CLI (version from Cargo.lock), Chromium, npm packages'
	@echo 'make wasm       build the wasm module into www/pkg/ (settings in wasm-pack.toml)'
	@echo 'make dist       build the static site into dist/, with the single file dist/rodcal.html'
	@echo 'make size       build dist/ and check its gzip -9 weight against the budget (scripts/site-size.mjs)'
	@echo 'make bench      run scripts/bench.sh'
	@echo 'make clean      remove target/, www/pkg/, dist/, test-results/ (distclean: node_modules/ too)'

setup:
	scripts/setup.sh

wasm: $(SETUP)
	node scripts/build.mjs wasm

dist: wasm
	node scripts/build.mjs dist

# What a first visit transfers, gzip -9, against the site's budget.
size: dist
	node scripts/site-size.mjs dist --check

serve: dist
	PORT=$(PORT) node scripts/serve.mjs dist

# Every layer runs even when an earlier one failed, so one run shows all
# failures; a layer fails if its tests fail or if it ran no test at all.
test: setup
	@failed=''; \
	for layer in native wasm e2e fuzz; do \
	  $(MAKE) --no-print-directory test-$$layer NO_SETUP=1 || failed="$$failed $$layer"; \
	done; \
	if [ -n "$$failed" ]; then echo "make test: FAILED:$$failed" >&2; exit 1; fi; \
	echo 'make test: all four layers passed (native, wasm in Chromium, page e2e, short fuzz)'

test-native: $(SETUP)
	scripts/layer.sh native cargo test --all-targets

# wasm-bindgen-test-runner drives Chromium through ChromeDriver; it reads the
# browser flags from wasm/webdriver.json (cargo runs it in the package directory).
test-wasm: $(SETUP)
	CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUNNER=wasm-bindgen-test-runner WASM_BINDGEN_TEST_TIMEOUT=120 \
	  scripts/layer.sh wasm cargo test --package rodcal-wasm --target wasm32-unknown-unknown --test web

test-e2e: dist
	scripts/layer.sh e2e node --test tests/e2e/

# The short fuzz run (both cargo-fuzz targets, FUZZ_SECONDS each; the long
# run is in docs/reliability.md).
test-fuzz: $(SETUP)
	FUZZ_SECONDS=$${FUZZ_SECONDS:-20} scripts/layer.sh fuzz scripts/fuzz-short.sh

bench: setup
	@if [ -x scripts/bench.sh ]; then scripts/bench.sh; else echo 'make bench: scripts/bench.sh does not exist yet' >&2; exit 1; fi

clean:
	cargo clean
	rm -rf www/pkg dist test-results

distclean: clean
	rm -rf node_modules
