//! `rodcal`: the command-line face of the same engine the page runs.
//!
//! Exit codes: 0 success; 1 the input cannot be read or holds no usable
//! poses; 2 a usage error; 3 output could not be written (e.g. a closed pipe).
//!
//! The CLI and its native-only dependencies are compiled for native targets
//! only; on wasm32 (where `cargo test --target wasm32-unknown-unknown` still
//! builds every binary) this is an empty program.
//!
//! May import: the `rodcal` library's public API (engine, sim, report,
//! text, analysis::paper) and lexopt.

#[cfg(not(target_arch = "wasm32"))]
mod cli;
#[cfg(not(target_arch = "wasm32"))]
mod map;
#[cfg(not(target_arch = "wasm32"))]
mod survey;

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    cli::main()
}

#[cfg(target_arch = "wasm32")]
fn main() {}
