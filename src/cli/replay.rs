//! `tiepoint replay`: a capture sent over UDP at its recorded timing, as the sensor would.

use std::io::Write as _;
use std::net::SocketAddr;
use std::path::PathBuf;

use clap::Args;

use tiepoint_cloud::live::interrupt::stop_on_interrupt_or_closed_pipe;
use tiepoint_cloud::live::{ReplayOptions, replay};

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The capture (pcap or pcapng) to send.
    pub capture: PathBuf,
    /// Where data packets go; position packets go to the same host's port 8308.
    #[arg(long, default_value = "127.0.0.1:2368")]
    pub to: SocketAddr,
    /// Where position packets go, when not the data host's port 8308.
    #[arg(long)]
    pub position_to: Option<SocketAddr>,
    /// Speed: 1 as recorded, 2 twice as fast, 0 as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Start again at the end until interrupted (Ctrl+C).
    #[arg(long = "loop")]
    pub looping: bool,
}

pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    if !(args.rate >= 0.0 && args.rate.is_finite()) {
        anyhow::bail!(
            "--rate must be 0 (as fast as possible) or a positive speed-up, not {}",
            args.rate
        );
    }
    let options = ReplayOptions {
        to: args.to,
        position_to: args.position_to,
        rate: args.rate,
        looping: args.looping,
    };
    let _ = writeln!(
        std::io::stderr(),
        "replaying {} to {} at {}× {}",
        args.capture.display(),
        args.to,
        args.rate,
        if args.looping {
            "(looping; Ctrl+C stops)"
        } else {
            ""
        }
    );
    // Ctrl+C ends a loop cleanly, with the summary below.
    let stats = replay(&args.capture, &options, stop_on_interrupt_or_closed_pipe())?;
    let _ = writeln!(
        std::io::stdout(),
        "sent {} data and {} position packets ({} skipped) in {} pass{}",
        stats.data_packets,
        stats.position_packets,
        stats.skipped,
        stats.passes,
        if stats.passes == 1 { "" } else { "es" }
    );
    Ok(())
}
