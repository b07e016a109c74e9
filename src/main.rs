//! tiepoint: georeference roadside LiDAR sensors.
//!
//! With no arguments it opens the GUI on the bundled sample site; with a subcommand it runs
//! headless (see `tiepoint --help`).

mod cli;
mod gui;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Args::parse();
    let result = match args.command {
        None => gui::run(args.open),
        Some(command) => {
            end_quietly_on_closed_pipe();
            cli::run(command)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            use std::io::Write;
            let interrupted = err
                .chain()
                .find_map(|e| e.downcast_ref::<tiepoint_cloud::live::interrupt::Interrupted>());
            // Nobody reads a message on a closed pipe; and stderr may be gone.
            if !interrupted.is_some_and(|i| i.is_closed_pipe()) {
                let said = tiepoint_core::errors::sentence(err.as_ref());
                let _ = writeln!(std::io::stderr(), "tiepoint: {said}");
            }
            match interrupted {
                Some(i) => ExitCode::from(i.exit_code()),
                None => ExitCode::FAILURE,
            }
        }
    }
}

/// A command whose output is piped into one that stops reading (`tiepoint info --json F |
/// head`) ends quietly, as Unix tools do: SIGPIPE ends the process (Rust ignores it, and
/// `println!` then panics with "failed printing to stdout"). Commands that write files either
/// write them at once (atomically, no printing in between) or, as `apply`, catch SIGPIPE to
/// remove their partial file first. Only for the commands: the window keeps Rust's default.
fn end_quietly_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: restores the default disposition of SIGPIPE before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
