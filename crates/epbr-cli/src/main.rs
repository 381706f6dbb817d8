//! `epbr`: composite ePBR channel folders, render glTF scenes, edit materials, inspect.
//!
//! Exit codes: 0 success; 1 an input, output or compositing error (the message names the
//! file and the problem; in a batch, any failed item); 2 a usage error.

mod batch;
mod edit;
mod info;
mod manifest;
mod output;
mod render;
mod run;
mod usage;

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
    /// Rasterize, light and composite a glTF scene.
    Render(Box<render::RenderArgs>),
    /// Describe what a folder holds and which passes its scene needs.
    Info(info::InfoArgs),
}

/// Mesa's Vulkan drivers print "XDG_RUNTIME_DIR is invalid or not set" twice on every
/// headless run without a session (CI, ssh, containers). Give them a private runtime
/// folder before any device is opened, so that stderr holds only what epbr says.
fn private_runtime_dir() {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
        let usable = std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir());
        if usable {
            return;
        }
        // One folder per user, as /run/user/<uid> would be.
        let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
        let dir = std::env::temp_dir().join(format!("epbr-runtime-{uid}"));
        if std::fs::DirBuilder::new().mode(0o700).create(&dir).is_ok()
            || std::fs::metadata(&dir).is_ok_and(|m| m.is_dir() && m.permissions().mode() & 0o777 == 0o700)
        {
            // Before any other thread exists: nothing reads the environment concurrently.
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    private_runtime_dir();
    let result = match cli.command {
        Command::Composite(args) => run::composite(*args),
        Command::Render(args) => render::render(*args),
        Command::Info(args) => info::info(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err}");
            for cause in err.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            // A usage error (a bad argument, found before any I/O) exits 2, as clap's own.
            if err.chain().any(|e| e.downcast_ref::<usage::UsageError>().is_some()) {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}
