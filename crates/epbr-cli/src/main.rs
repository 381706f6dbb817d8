//! `epbr`: composite ePBR channel folders, edit materials, inspect folders.
//!
//! Exit codes: 0 success; 1 an input, output or compositing error (the message names the
//! file and the problem; in a batch, any failed item); 2 a usage error.

mod edit;
mod info;
mod run;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Extended-PBR compositor: glass, mirrors and polished metal from screen-space channels.
#[derive(Parser, Debug)]
#[command(name = "epbr", version, about, long_about = None, after_help = "Run `epbr <command> --help` for examples.")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Composite channel folders into images.
    Composite(Box<run::CompositeArgs>),
    /// Describe what a folder holds and which passes its scene needs.
    Info(info::InfoArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Composite(args) => run::composite(*args),
        Command::Info(args) => info::info(args),
    };
    match result {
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
