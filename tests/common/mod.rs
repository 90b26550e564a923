//! What the integration tests share: a simulated rod streamed into a fresh
//! engine ("simulate, feed, finish"), in the chunks a test asks for; a
//! stream cut at given points and fed to a parser piece by piece.

#![allow(dead_code)] // each test binary uses what it needs

pub mod parse;
pub mod split;
pub mod warned;

use rodcal::engine::{Engine, EngineConfig};
use rodcal::protocol::{Format, ParseStats, Parser, ParserConfig, Record};
use rodcal::sim::{SimConfig, Simulator, Truth};


/// How the simulated bytes reach the engine.
#[derive(Debug, Clone, Copy)]
pub enum Chunks {
    /// Pseudo-random sizes of 1 to 4096 bytes (xorshift), as Web Serial delivers them.
    WebSerial,
    /// The simulator's own chunks of this many simulated milliseconds.
    SimMs(f64),
}

/// A simulator made from `cfg`, its whole stream fed to a new engine in
/// `chunks`, then finished: the engine and the simulator's truth.
pub fn simulate(cfg: SimConfig, chunks: Chunks) -> (Engine, Truth) {
    let mut sim = Simulator::new(cfg).expect("valid config");
    let truth = sim.truth().clone();
    let mut e = Engine::new(EngineConfig::new());
    match chunks {
        Chunks::WebSerial => {
            let bytes = sim.generate_all();
            let mut i = 0;
            let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
            while i < bytes.len() {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let n = 1 + (x % 4096) as usize;
                let end = (i + n).min(bytes.len());
                e.feed(&bytes[i..end]);
                i = end;
            }
        }
        Chunks::SimMs(ms) => {
            let mut buf = Vec::new();
            while !sim.is_done() {
                buf.clear();
                sim.next_chunk(ms, &mut buf);
                e.feed(&buf);
            }
        }
    }
    e.finish();
    (e, truth)
}

/// A whole byte stream into a new engine in the given chunks, then finished.
pub fn feed_all(chunks: &[&[u8]]) -> Engine {
    let mut e = Engine::new(EngineConfig::new());
    for c in chunks {
        e.feed(c);
    }
    e.finish();
    e
}

/// The `rodcal` binary the integration tests run.
pub const BIN: &str = env!("CARGO_BIN_EXE_rodcal");

/// A fresh, empty temporary folder for one test (`prefix` names the test file).
pub fn temp_dir(prefix: &str, name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rodcal-{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// `rodcal args`, its output captured.
pub fn run(args: &[&str]) -> std::process::Output {
    std::process::Command::new(BIN).args(args).output().expect("run rodcal")
}

/// Bytes as text (lossy).
pub fn text(o: &[u8]) -> String {
    String::from_utf8_lossy(o).into_owned()
}

/// `rodcal args`, which must succeed: its stdout.
pub fn ok(args: &[&str]) -> String {
    let o = run(args);
    assert!(o.status.success(), "{args:?} failed: {}", text(&o.stderr));
    text(&o.stdout)
}
