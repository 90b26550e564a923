#!/usr/bin/env bash
# Installs what the build and the tests need, and skips whatever is already in
# place: a second run installs nothing and takes about a second.
#
#   scripts/setup.sh          (run by `make setup`, `make serve`, `make test`)
#
# It prints one line for each thing it installs, and one summary line with
# the time each install took. CHROMIUM=/path and CHROMEDRIVER=/path choose
# another browser and driver (their major versions must match; ChromeDriver
# finds its browser itself, so the wasm tests use the driver's default).
# Works as root, or as a normal user with sudo for the system packages; on a
# machine without apt-get (macOS, other Linux) it says what to install and
# stops.
set -euo pipefail
cd "$(dirname "$0")/.."

CARGO_BIN="${CARGO_HOME:-$HOME/.cargo}/bin"
export PATH="$CARGO_BIN:$PATH"
CHROMIUM="${CHROMIUM:-/usr/bin/chromium}"
CHROMEDRIVER="${CHROMEDRIVER:-/usr/bin/chromedriver}"

installed=()
step_start=0
say() { echo "setup: $*"; }
die() {
  echo "setup: error: $*" >&2
  exit 1
}
begin() {
  say "installing $*"
  step_start=$SECONDS
}
done_step() {
  installed+=("$1 ($((SECONDS - step_start)) s)")
}

have() { command -v "$1" >/dev/null 2>&1; }
os="$(uname -s)"

# System packages go through apt-get (Debian, Ubuntu); elsewhere the message
# names what to install. `apt-get update` runs only when something is missing,
# and at most once.
apt_updated=0
apt_install() {
  local what="$1"
  shift
  if ! have apt-get; then
    case "$os" in
      Darwin) die "$what is missing. Install it with Homebrew: ${BREW_HINT:-brew install $*}" ;;
      *) die "$what is missing and this machine has no apt-get: install the packages that provide $* with its package manager" ;;
    esac
  fi
  local sudo=()
  if [ "$(id -u)" != 0 ]; then
    have sudo || die "$what is missing: run as root, or install it yourself: apt-get install -y $*"
    # Without a terminal (CI) sudo must not wait for a password that never comes.
    if [ -t 0 ]; then sudo=(sudo); else sudo=(sudo -n); fi
  fi
  export DEBIAN_FRONTEND=noninteractive
  if [ "$apt_updated" = 0 ]; then
    "${sudo[@]}" apt-get update -qq || die "apt-get update failed (for $what)"
    apt_updated=1
  fi
  "${sudo[@]}" apt-get install -y -qq --no-install-recommends "$@" >/dev/null || die "apt-get install $* failed (for $what)"
}

# --- Rust and its wasm32 target ------------------------------------------------
have cargo || die "Rust is missing: install it with rustup (https://rustup.rs), then run this again"

sysroot="$(rustc --print sysroot)"
if [ ! -d "$sysroot/lib/rustlib/wasm32-unknown-unknown/lib" ]; then
  if have rustup; then
    begin "the Rust wasm32-unknown-unknown target (rustup)"
    rustup target add wasm32-unknown-unknown >/dev/null 2>&1 || die "rustup target add wasm32-unknown-unknown failed"
    done_step "wasm32-unknown-unknown target"
  else
    die "the Rust wasm32-unknown-unknown target is missing and there is no rustup to add it.
  Best: install Rust with rustup (https://rustup.rs), then: rustup target add wasm32-unknown-unknown
  Fallback on Debian (verified): apt-get install rustc-web cargo-web rust-web-src lld-22, then build the
  wasm32 standard library once with
    RUSTC_BOOTSTRAP=1 /usr/bin/cargo build --release --target wasm32-unknown-unknown -Zbuild-std=std,panic_abort
  using the linker wasm-ld-22 (CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_LINKER=wasm-ld-22)."
  fi
fi

# --- wasm-bindgen CLI, at exactly the version Cargo.lock pins ------------------
# The CLI and the wasm-bindgen crate must match exactly, so the version is
# read from Cargo.lock, never written down a second time.
bindgen_version="$(awk '
  /^\[\[package\]\]/ { name = "" }
  /^name = "wasm-bindgen"$/ { name = "wasm-bindgen" }
  name == "wasm-bindgen" && /^version = / { gsub(/"/, "", $3); print $3; exit }
' Cargo.lock)"
[ -n "$bindgen_version" ] || die "Cargo.lock does not pin wasm-bindgen (run cargo build --target wasm32-unknown-unknown once)"
bindgen_ok() {
  [ "$(wasm-bindgen --version 2>/dev/null)" = "wasm-bindgen $bindgen_version" ] &&
    [ "$(wasm-bindgen-test-runner --version 2>/dev/null)" = "wasm-bindgen-test-runner $bindgen_version" ]
}
if ! bindgen_ok; then
  begin "wasm-bindgen-cli $bindgen_version (cargo install, compiles for about 2.5 min on 2 cores)"
  # --locked first, to build with the CLI's own lockfile. It fails where the
  # registry mirror lacks one of the crates that lockfile pins (webpki-roots
  # 1.0.11 on this project's machines); then build with freshly resolved
  # dependencies instead. Both give the same wasm-bindgen.
  log="$(mktemp)"
  if ! cargo install --quiet --force wasm-bindgen-cli --version "=$bindgen_version" --locked 2>"$log"; then
    say "cargo install --locked failed ($(grep -m1 -i 'error' "$log" || echo "see $log")); retrying without --locked"
    cargo install --quiet --force wasm-bindgen-cli --version "=$bindgen_version" || die "cargo install wasm-bindgen-cli --version =$bindgen_version failed"
  fi
  bindgen_ok || die "wasm-bindgen $bindgen_version was installed but \`wasm-bindgen --version\` does not say so (is $CARGO_BIN first on PATH?)"
  done_step "wasm-bindgen-cli $bindgen_version"
fi

# --- Chromium and ChromeDriver ---------------------------------------------------
# The wasm tests (wasm-bindgen-test-runner through ChromeDriver) and the page
# tests (playwright-core) drive this browser; Playwright's own browser
# download is not used.
major() { "$1" --version 2>/dev/null | grep -oE '[0-9]+\.[0-9.]+' | head -n1 | cut -d. -f1; }
if [ ! -x "$CHROMIUM" ] || [ ! -x "$CHROMEDRIVER" ]; then
  if [ "$CHROMIUM" != /usr/bin/chromium ] || [ "$CHROMEDRIVER" != /usr/bin/chromedriver ]; then
    die "CHROMIUM=$CHROMIUM / CHROMEDRIVER=$CHROMEDRIVER: not an executable file"
  fi
  begin "Chromium and ChromeDriver (apt-get install chromium chromium-driver)"
  # Debian's chromium is a real package. (On Ubuntu it is a snap wrapper,
  # which does not run in containers: there set CHROMIUM and CHROMEDRIVER.)
  BREW_HINT="brew install --cask chromium && brew install --cask chromedriver, then run with
  CHROMIUM=\"/Applications/Chromium.app/Contents/MacOS/Chromium\" CHROMEDRIVER=\"\$(command -v chromedriver)\"" \
    apt_install "Chromium and ChromeDriver" chromium chromium-driver
  [ -x "$CHROMIUM" ] && [ -x "$CHROMEDRIVER" ] || die "apt-get installed chromium but $CHROMIUM or $CHROMEDRIVER is still missing"
  done_step "chromium $(major "$CHROMIUM") + chromedriver"
fi
browser_major="$(major "$CHROMIUM")"
driver_major="$(major "$CHROMEDRIVER")"
[ -n "$browser_major" ] || die "$CHROMIUM --version prints no version"
[ "$browser_major" = "$driver_major" ] || die "Chromium $browser_major and ChromeDriver $driver_major differ: install matching ones (apt-get install chromium chromium-driver)"

# --- Node and the npm packages (binaryen's wasm-opt, esbuild, playwright-core) --
if ! have node || ! have npm; then
  begin "Node.js and npm (apt-get install nodejs npm)"
  BREW_HINT="brew install node" apt_install "Node.js and npm" nodejs npm
  done_step "node $(node --version)"
fi
node_major="$(node --version | sed -E 's/^v([0-9]+).*/\1/')"
# playwright-core needs 20. (Debian 12's own nodejs package is 18: there,
# install Node.js 20 or newer another way, e.g. with nvm.)
[ "$node_major" -ge 20 ] || die "Node.js $(node --version) is too old: playwright-core needs 20 or newer (Debian 12's nodejs package is 18; install a newer Node.js, e.g. with nvm)"

# npm ci runs only when node_modules was not made from this package-lock.json:
# the stamp is a copy of the lockfile it was installed from.
stamp=node_modules/.rodcal-lock-stamp
if ! cmp -s package-lock.json "$stamp" 2>/dev/null || [ ! -x node_modules/.bin/wasm-opt ]; then
  begin "npm packages from package-lock.json (npm ci)"
  npm ci --no-audit --no-fund --loglevel=error >/dev/null || die "npm ci failed"
  cp package-lock.json "$stamp"
  done_step "npm packages ($(node -e 'const p=require("./package.json").devDependencies;console.log(Object.entries(p).map(([k,v])=>k+"@"+v).join(", "))'))"
fi

if [ "${#installed[@]}" = 0 ]; then
  say "all in place, nothing installed (wasm32 target, wasm-bindgen $bindgen_version, Chromium $browser_major + ChromeDriver, node $(node --version), npm packages)"
else
  say "done in ${SECONDS} s; installed: $(printf '%s; ' "${installed[@]}" | sed 's/; $//')"
fi
