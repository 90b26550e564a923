// Instructions, not seconds: the engine's two hot paths run once each, for
// scripts/instructions.sh to count under valgrind's callgrind. The script
// copies this file into a checkout of each revision it compares (as
// examples/rodcal_count.rs), so it uses only what every revision since the
// layout split of issue 16 has: the simulator, Engine::feed and
// Engine::report_live.
//
//   feed_stream  a simulated rod of 100 poses (seed 5), its protocol bytes
//                fed in 4096-byte chunks, then finish(): parse, pose
//                detection, motion thinning and the sums (bench row 3)
//   report_once  the first full report of those poses, reference 0
//   report_again the same report once more, with what the engine keeps
//                between reports already there (bench row 2's case)
//
// Callgrind's counts are the same for the same binary and input whatever
// else the machine is doing, so two builds are compared on a loaded machine
// too, which wall-clock rows on 2 shared cores cannot be.

use rodcal::engine::{Engine, EngineConfig};
use rodcal::sim::{SimConfig, Simulator};
use std::hint::black_box;

#[inline(never)]
fn feed_stream(stream: &[u8]) -> Engine {
    let mut e = Engine::new(EngineConfig::new());
    for c in stream.chunks(4096) {
        e.feed(black_box(c));
    }
    e.finish();
    e
}

#[inline(never)]
fn report_once(e: &Engine) {
    black_box(e.report_live(0, 0.05).is_ok());
}

// Not the same body as report_once (is_err, not is_ok): the linker would
// fold two identical functions into one symbol, and callgrind would find no
// report_again to count.
#[inline(never)]
fn report_again(e: &Engine) {
    black_box(e.report_live(0, 0.05).is_err());
}

fn main() {
    let cfg = SimConfig { seed: 5, poses: 100, ..SimConfig::default() };
    let stream = Simulator::new(cfg).expect("simulator").generate_all();
    let e = feed_stream(black_box(&stream));
    report_once(black_box(&e));
    report_again(black_box(&e));
    println!("{} bytes", stream.len());
}
