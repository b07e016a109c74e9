//! tiepoint: georeference roadside LiDAR sensors.
//!
//! With no arguments it opens the GUI on the bundled sample site; with a subcommand it runs
//! headless (see `tiepoint --help`).

mod cli;
mod gui;
mod sample_site;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Args::parse();
    let result = match args.command {
        None => {
            let console_gone = hide_the_console_of_a_double_click();
            let shown = gui::run(args.open);
            if console_gone && let Err(e) = &shown {
                // Nobody sees stderr now: the reason goes in a message box.
                error_box(&tiepoint_core::errors::sentence(e.as_ref()));
            }
            shown
        }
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

/// On Windows tiepoint is a console program (its commands print), so started from Explorer
/// it gets a console window of its own that would sit behind the app. That console is let go
/// (returns true); one shared with a terminal the program was started from stays.
fn hide_the_console_of_a_double_click() -> bool {
    #[cfg(windows)]
    {
        #[link(name = "kernel32")]
        unsafe extern "system" {
            fn GetConsoleProcessList(ids: *mut u32, count: u32) -> u32;
            fn FreeConsole() -> i32;
        }
        let mut ids = [0u32; 2];
        // SAFETY: the buffer holds the 2 ids it is said to.
        let attached = unsafe { GetConsoleProcessList(ids.as_mut_ptr(), ids.len() as u32) };
        // SAFETY: no handle to the console is held here; std asks for its handles per write.
        attached == 1 && unsafe { FreeConsole() } != 0
    }
    #[cfg(not(windows))]
    false
}

/// A message box with `text` (Windows; elsewhere stderr says it).
fn error_box(text: &str) {
    #[cfg(windows)]
    {
        #[link(name = "user32")]
        unsafe extern "system" {
            fn MessageBoxW(
                window: *mut std::ffi::c_void,
                text: *const u16,
                caption: *const u16,
                kind: u32,
            ) -> i32;
        }
        let wide = |s: &str| s.encode_utf16().chain([0]).collect::<Vec<u16>>();
        let (text, caption) = (wide(&format!("tiepoint: {text}.")), wide("tiepoint"));
        const MB_ICONERROR: u32 = 0x10;
        // SAFETY: both strings are NUL-terminated UTF-16 that outlive the call.
        unsafe {
            MessageBoxW(
                std::ptr::null_mut(),
                text.as_ptr(),
                caption.as_ptr(),
                MB_ICONERROR,
            );
        }
    }
    #[cfg(not(windows))]
    let _ = text;
}
