//! `tiepoint record`: a sensor's packets written to a pcap without the window — on the
//! cabinet computer over SSH, or a laptop left at the pole.

use std::io::Write as _;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::Args;

use tiepoint_cloud::live::interrupt::stop_on_interrupt_or_closed_pipe;
use tiepoint_cloud::live::{ListenOptions, Listener};

#[derive(Args, Debug)]
pub struct RecordArgs {
    /// The pcap to write (a new NAME-2.pcap, NAME-3.pcap… after --rotate-mb).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The address to listen on; 0.0.0.0 listens on every network.
    #[arg(long, default_value = "0.0.0.0")]
    pub bind: IpAddr,
    /// The data port the sensor sends to (0: any free port, printed at the start).
    #[arg(long, default_value_t = 2368)]
    pub port: u16,
    /// The position (GPS) port; 0 records no position packets.
    #[arg(long, default_value_t = 8308)]
    pub position_port: u16,
    /// Stop after this many seconds; without it, Ctrl+C stops.
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Start a new file past this size, MB.
    #[arg(long, default_value_t = 1024)]
    pub rotate_mb: u64,
}

/// How often the state of the stream is printed.
const REPORT_EVERY: Duration = Duration::from_secs(5);

pub fn run(args: &RecordArgs) -> anyhow::Result<()> {
    if let Some(s) = args.seconds
        && !(s > 0.0 && s.is_finite())
    {
        anyhow::bail!("--seconds must be a positive number of seconds, not {s}");
    }
    let stop = stop_on_interrupt_or_closed_pipe();
    let listener = Listener::start(ListenOptions {
        data: SocketAddr::new(args.bind, args.port),
        position: (args.position_port != 0).then(|| SocketAddr::new(args.bind, args.position_port)),
        record: Some(args.output.clone()),
        rotate_bytes: args.rotate_mb.max(1).saturating_mul(1 << 20),
        ..ListenOptions::on_port(args.port)
    })?;
    let _ = writeln!(
        std::io::stderr(),
        "listening on {} and recording to {}; {}",
        listener.data_addr,
        args.output.display(),
        match args.seconds {
            Some(s) => format!("stopping after {s} s (or at Ctrl+C)"),
            None => "Ctrl+C stops".into(),
        }
    );
    let started = Instant::now();
    let until = args.seconds.map(|s| started + Duration::from_secs_f64(s));
    let mut next_report = started + REPORT_EVERY;
    while !stop.load(Ordering::SeqCst) && until.is_none_or(|u| Instant::now() < u) {
        std::thread::sleep(Duration::from_millis(50));
        // Frames are decoded as they come (the health counts them); nobody shows them here.
        drop(listener.take_frames());
        if Instant::now() >= next_report {
            next_report += REPORT_EVERY;
            let _ = writeln!(
                std::io::stderr(),
                "{:.0} s: {}",
                started.elapsed().as_secs_f64(),
                listener.health().summary(Duration::from_secs(2))
            );
        }
    }
    let health = listener.health();
    let last = listener.finish_recording();
    let seconds = started.elapsed().as_secs_f64();
    if health.data_packets == 0 {
        anyhow::bail!(
            "no data packets arrived on {} in {seconds:.0} s: is the sensor on this network and sending to this computer's address and port {}? (the empty {} was written)",
            listener.data_addr,
            listener.data_addr.port(),
            args.output.display()
        );
    }
    let _ = writeln!(
        std::io::stdout(),
        "recorded {} data and {} position packets ({} frames; {}{}) in {seconds:.1} s to {}{}",
        health.data_packets,
        health.position_packets,
        health.frames,
        health.losses(),
        health.strays("; "),
        args.output.display(),
        match last {
            Some(p) if p != args.output => format!(" … {}", p.display()),
            _ => String::new(),
        }
    );
    if let Some(hint) = health.buffer_hint() {
        let _ = writeln!(std::io::stderr(), "warning: {hint}");
    }
    Ok(())
}
