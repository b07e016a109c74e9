//! The CPU adapter every render test uses. On CI (CI=true) a missing adapter fails the test
//! instead of skipping it.

use tiepoint_render::{AdapterChoice, Offscreen};

pub fn cpu() -> Option<Offscreen> {
    match Offscreen::new(AdapterChoice::Cpu) {
        Ok(o) => Some(o),
        Err(e) if std::env::var_os("CI").is_some() => panic!("{e}"),
        Err(e) => {
            eprintln!("skipped (set CI=true to fail instead): {e}");
            None
        }
    }
}
