//! `epbr-bench`: the speed–accuracy trade study of epbr (presets, knob sweeps, cost
//! scaling, stability), kept out of the `epbr` binary so that it links neither plotters
//! nor FLIP.
//!
//! Exit codes: 0 success; 1 an error (the message names the file and the problem); 2 a
//! usage error.

mod bench;

use clap::{Parser, ValueEnum};
use std::process::ExitCode;

/// Which implementation is timed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// wgpu compute shaders (default; falls back to the CPU with a warning without an adapter).
    Gpu,
    /// The CPU reference (rayon).
    Cpu,
}

fn main() -> ExitCode {
    let args = bench::BenchArgs::parse();
    match bench::bench(args) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err}");
            for cause in err.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::from(1)
        }
    }
}
