//! `dimu-ground` (`dimu ground`): the ground station's end of the link. Subscribes to the
//! key expression (every vehicle's `dimu/**` by default), shows the latest of each topic as a
//! table redrawn in the terminal and writes every message as CSV rows; stops on Ctrl-C, or
//! after `--count` estimates, `--duration`, or the run's last sample (`--until-end`: its
//! estimate and its attitude, or [`END_GRACE`] after the estimate).
//!
//! * [`args`]: the command line; [`table`]: what the terminal shows; [`csv`]: the rows.

pub mod args;
pub mod csv;
pub mod table;

use crate::link;
use args::GroundArgs;
use dimu_core::scenario::TelemetryTopic;
use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use table::{GroundView, render};
use zenoh::Wait;

/// Table redraws per second.
pub const REDRAWS_PER_S: f64 = 4.0;
/// With `--until-end`, how long the ground waits after the run's last estimate for the
/// run's last attitude (which the attitude process sends after it) before it stops anyway
/// (a ground not subscribed to the attitudes).
pub const END_GRACE: Duration = Duration::from_secs(1);

/// `main` of `dimu-ground`.
pub fn main() -> ExitCode {
    if std::env::args().any(|a| a == "--help" || a == "-h") {
        println!("{}", GroundArgs::USAGE);
        return ExitCode::SUCCESS;
    }
    let args = match GroundArgs::parse(std::env::args().skip(1)) {
        Ok(args) => args,
        Err(e) => {
            eprintln!("dimu ground: error: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(summary) => {
            eprintln!("dimu ground: {summary}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("dimu ground: error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Set by SIGINT and SIGTERM: the loop ends and the CSV is complete.
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn request_stop(_: libc::c_int) {
    STOP.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// Receives until a stop condition; returns what it received, in one line.
pub fn run(args: &GroundArgs) -> Result<String, String> {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(
            libc::SIGINT,
            request_stop as *const () as libc::sighandler_t,
        );
        libc::signal(
            libc::SIGTERM,
            request_stop as *const () as libc::sighandler_t,
        );
    }
    let mut csv = match &args.csv {
        Some(path) => {
            let mut file = std::fs::File::create(path)
                .map(std::io::BufWriter::new)
                .map_err(|e| format!("--csv {}: {e}", path.display()))?;
            writeln!(file, "{}", csv::HEADER)
                .map_err(|e| format!("--csv {}: {e}", path.display()))?;
            Some(file)
        }
        None => None,
    };
    let session = link::open(link::Endpoints {
        connect: &args.connect,
        listen: &args.listen,
        tls: args.tls.as_ref(),
    })?;
    let subscriber = session
        .declare_subscriber(args.key.clone())
        .wait()
        .map_err(|e| format!("subscribing to {}: {e}", args.key))?;
    let table = args
        .table
        .unwrap_or_else(|| std::io::stdout().is_terminal());
    let header = format!(
        "dimu ground: {} (connect {:?}, listen {:?})",
        args.key, args.connect, args.listen
    );
    if !table {
        eprintln!("{header}");
    }
    let started = Instant::now();
    let redraw = Duration::from_secs_f64(1.0 / REDRAWS_PER_S);
    let mut last_drawn = started - redraw;
    let mut view = GroundView::default();
    let mut message = 0u64;
    let mut estimates = 0u64;
    let mut rows = String::new();
    // `--until-end`: when the run's last estimate came (and under which key), and whether the
    // run's last attitude came too: the attitude process answers after the filter, so its
    // last message may still be on the way when the last estimate arrives.
    let mut last_estimate: Option<(Instant, String)> = None;
    let mut last_attitude = false;
    let stop = loop {
        if STOP.load(std::sync::atomic::Ordering::Relaxed) {
            break "SIGINT or SIGTERM".to_string();
        }
        if let Some((at, key)) = &last_estimate
            && (last_attitude || at.elapsed() >= END_GRACE)
        {
            break format!("the run's last sample ({key})");
        }
        if args.duration.is_some_and(|d| started.elapsed() >= d) {
            break format!(
                "--duration {} s",
                args.duration.unwrap_or_default().as_secs_f64()
            );
        }
        let received = subscriber
            .recv_timeout(Duration::from_millis(50))
            .map_err(|e| format!("receiving from {}: {e}", args.key))?;
        if let Some(sample) = received {
            let key = sample.key_expr().as_str().to_string();
            let payload = sample.payload().to_bytes();
            if let Some((topic, value)) = view.take(&key, &payload) {
                message += 1;
                if let Some(file) = csv.as_mut() {
                    rows.clear();
                    csv::rows(
                        &mut rows,
                        message,
                        started.elapsed().as_secs_f64(),
                        &key,
                        &value,
                    );
                    file.write_all(rows.as_bytes())
                        .and_then(|()| file.flush())
                        .map_err(|e| format!("writing the CSV: {e}"))?;
                }
                let end_of_run = args.until_end && value["end_of_run"] == true;
                if topic == TelemetryTopic::Attitude && end_of_run {
                    last_attitude = true;
                }
                if topic == TelemetryTopic::Estimate {
                    estimates += 1;
                    if end_of_run {
                        last_estimate.get_or_insert_with(|| (Instant::now(), key.clone()));
                    }
                    if args.count.is_some_and(|n| estimates >= n) {
                        break format!("--count {estimates}");
                    }
                }
            }
        }
        if table && last_drawn.elapsed() >= redraw {
            last_drawn = Instant::now();
            let header = format!("{header}, {:.1} s", started.elapsed().as_secs_f64());
            print!("\x1b[H\x1b[2J{}", render(&view, &header));
            let _ = std::io::stdout().flush();
        }
    };
    if table {
        print!("\x1b[H\x1b[2J{}", render(&view, &header));
    }
    drop(subscriber);
    let _ = session.close().wait();
    Ok(format!(
        "stopped ({stop}) after {:.1} s: {message} messages, {estimates} estimates, {} unreadable",
        started.elapsed().as_secs_f64(),
        view.unreadable
    ))
}
