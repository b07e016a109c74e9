//! tiepoint: georeference roadside LiDAR sensors.
//!
//! With no arguments it opens the GUI on the bundled sample site; with a subcommand it runs
//! headless (see `tiepoint --help`).

mod cli;
mod gui;
mod mapping_io;
mod motion_sync;
mod project;
mod refine;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Args::parse();
    let result = match args.command {
        None => gui::run(args.open),
        Some(command) => cli::run(command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("tiepoint: {err:#}");
            ExitCode::FAILURE
        }
    }
}
