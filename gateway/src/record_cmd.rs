//! `gateway record`: telemetry from Zenoh into an MCAP file (ehps-recorder).
//!
//! A Zenoh subscriber of `ehps/<rig>/**` (every rig, `ehps/*/**`, without `--rig`) hands each
//! sample with its receive time to a bounded queue; this thread writes them with
//! [`ehps_recorder::Recorder`] into `<out>.part`, shows the counts on stderr about once a second,
//! and at `--duration` or Ctrl-C (SIGINT, SIGTERM) finishes the file (summary and indexes),
//! syncs it and renames it to `--out`. The session is opened before anything is written, so a
//! router or gateway that does not answer ends the command at once (exit 2).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use ehps_cli::usage;
use ehps_recorder::{Incoming, Recorder, Skipped, Stats};
use ehps_telemetry::zconfig::Fallback;
use zenoh::Wait;

use crate::zenoh_args::ZenohArgs;

/// Arguments of `gateway record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Where the Zenoh session listens and connects, and as whom.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The MCAP file to write (written as `<out>.part`, renamed when finished).
    #[arg(long, value_name = "RUN.mcap")]
    pub out: PathBuf,
    /// Stop after this many seconds (default: at Ctrl-C).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Record this rig only (`ehps/<rig>/**`); default: every rig (`ehps/*/**`).
    #[arg(long, value_name = "NAME")]
    pub rig: Option<String>,
}

/// Samples the subscriber may queue ahead of the writer; when full, the subscriber's callback
/// waits (Zenoh's own back-pressure) rather than dropping.
const QUEUE: usize = 1 << 16;

/// One sample as the subscriber's callback received it.
struct Received {
    key_expr: String,
    payload: Vec<u8>,
    attachment: Option<Vec<u8>>,
    receive_time_ns: u64,
    zenoh_time_ns: Option<u64>,
}

impl Received {
    /// The sample as the recorder takes it.
    fn incoming(&self) -> Incoming<'_> {
        Incoming {
            key_expr: &self.key_expr,
            payload: &self.payload,
            attachment: self.attachment.as_deref(),
            receive_time_ns: self.receive_time_ns,
            zenoh_time_ns: self.zenoh_time_ns,
        }
    }
}

fn unix_now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

/// `<out>.part`, beside `out`.
fn part_path(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".part");
    out.with_file_name(name)
}

/// Checks `--duration` and `--rig`, each a usage error saying what to fix.
fn check_args(args: &RecordArgs) -> anyhow::Result<()> {
    if let Some(d) = args.duration {
        ehps_cli::check_duration(d, " (leave it out to record until Ctrl-C)")?;
    }
    if let Some(rig) = &args.rig {
        ehps_telemetry::gateway::validate_rig(rig).map_err(usage)?;
    }
    Ok(())
}

/// Checks `--out` and creates its `.part` file (a usage error saying what to fix).
fn create_part(out: &Path) -> anyhow::Result<(PathBuf, File)> {
    let shown = out.display();
    if out.as_os_str().is_empty() || out.is_dir() || out.file_name().is_none() || out.to_string_lossy().ends_with('/') {
        return Err(usage(format!("--out {shown} is not a file name: give one such as {shown}/run.mcap")));
    }
    let dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(usage(format!("--out {shown}: the directory {} does not exist; create it first", dir.display())));
    }
    // the finished file is renamed over `--out`: an earlier recording is replaced, anything else
    // (a README, the Zenoh configuration the session was opened with) is the user's to move
    ehps_cli::check_replaceable(
        "--out",
        out,
        "an MCAP recording",
        ehps_recorder::begins_as_mcap,
        "finishing would replace it",
    )?;
    if out.extension().and_then(|e| e.to_str()) != Some("mcap") {
        tracing::warn!("--out {shown} does not end in .mcap: Foxglove Studio and Lichtblick look for that extension");
    }
    let part = part_path(out);
    let file = File::create(&part).map_err(|e| {
        usage(format!("--out {shown}: cannot create {}: {e} (check the path and its permissions)", part.display()))
    })?;
    Ok((part, file))
}

/// One line of counts: messages per topic (without the `ehps/` prefix).
fn counts_line(stats: &Stats) -> String {
    let per_topic: Vec<String> = stats
        .topics
        .iter()
        .map(|(topic, t)| format!("{} {}", topic.strip_prefix("ehps/").unwrap_or(topic), t.messages))
        .collect();
    let mut line = format!("{} messages", stats.messages());
    if !per_topic.is_empty() {
        line.push_str(&format!(" ({})", per_topic.join(", ")));
    }
    if stats.skipped_total() > 0 {
        line.push_str(&format!(", {} skipped", stats.skipped_total()));
    }
    line
}

fn skip_name(why: Skipped) -> &'static str {
    match why {
        Skipped::UnknownKey => "not a telemetry key",
        Skipped::BadJson => "not JSON",
        Skipped::BadCandump => "not a candump line",
    }
}

/// The summary on stdout: messages, lost samples and rate per topic, skips, file size.
fn print_summary(out: &Path, stats: &Stats, elapsed_s: f64, bytes: u64, stopped_by: &str) {
    let mb = bytes as f64 / 1e6;
    let per_min = if elapsed_s > 0.0 { mb * 60.0 / elapsed_s } else { 0.0 };
    println!(
        "recorded {elapsed_s:.1} s ({stopped_by}) into {}: {} messages, {mb:.2} MB ({per_min:.1} MB/min)",
        out.display(),
        stats.messages()
    );
    let width = stats.topics.keys().map(String::len).max().unwrap_or(5).max(5);
    println!("  {:<width$} {:>9} {:>7} {:>9}", "topic", "messages", "lost", "per s");
    for (topic, t) in &stats.topics {
        let rate = if elapsed_s > 0.0 { t.messages as f64 / elapsed_s } else { 0.0 };
        println!("  {topic:<width$} {:>9} {:>7} {rate:>9.1}", t.messages, t.lost);
    }
    for (why, n) in &stats.skipped {
        println!("  skipped {n} ({})", skip_name(*why));
    }
    if stats.topics.is_empty() {
        println!(
            "  no telemetry arrived: is a gateway publishing where the session connects (--connect or \
             --zenoh-config), under that --rig?"
        );
    }
}

/// Records until the duration or Ctrl-C.
pub fn run(args: &RecordArgs) -> anyhow::Result<()> {
    check_args(args)?;
    let (part, file) = create_part(&args.out)?;
    let config = match args.zenoh.config(Fallback::Connect) {
        Ok(c) => c,
        Err(e) => {
            let _ = std::fs::remove_file(&part);
            return Err(e);
        }
    };
    let banner = ZenohArgs::banner(&config);
    // before the session: a Ctrl-C from now on ends the recording cleanly
    let stop = Arc::new(AtomicBool::new(false));
    let stop_flag = stop.clone();
    std::thread::Builder::new()
        .name("record-signal".into())
        .spawn(move || {
            let Ok(runtime) = tokio::runtime::Builder::new_current_thread().enable_all().build() else {
                tracing::warn!("no signal handler: Ctrl-C will not finish the file");
                return;
            };
            runtime.block_on(ehps_cli::bus::shutdown_signal());
            stop_flag.store(true, Ordering::SeqCst);
        })
        .context("starting the signal thread")?;
    let session = match crate::zenoh_args::open(config) {
        Ok(s) => s,
        Err(e) => {
            let _ = std::fs::remove_file(&part);
            return Err(e);
        }
    };
    let result = record(args, &session, &part, file, &stop, &banner);
    let _ = session.close().wait();
    if result.is_err() && part.exists() {
        eprintln!("record: the unfinished recording is left in {}", part.display());
    }
    result
}

fn record(
    args: &RecordArgs,
    session: &zenoh::Session,
    part: &Path,
    file: File,
    stop: &AtomicBool,
    banner: &str,
) -> anyhow::Result<()> {
    let key_expr = format!("ehps/{}/**", args.rig.as_deref().unwrap_or("*"));
    let mut recorder = Recorder::new(BufWriter::with_capacity(1 << 20, file)).context("starting the MCAP file")?;
    let started_unix_ns = unix_now_ns();
    recorder.write_metadata(
        "ehps.recording",
        BTreeMap::from([
            ("key_expr".to_string(), key_expr.clone()),
            ("rig".to_string(), args.rig.clone().unwrap_or_else(|| "*".into())),
            ("zenoh".to_string(), banner.to_string()),
            ("started_unix_ns".to_string(), started_unix_ns.to_string()),
            ("recorder".to_string(), concat!("gateway record ", env!("CARGO_PKG_VERSION")).to_string()),
        ]),
    )?;
    let (tx, rx) = mpsc::sync_channel::<Received>(QUEUE);
    let subscriber = session
        .declare_subscriber(&key_expr)
        .callback(move |sample: zenoh::sample::Sample| {
            let receive_time_ns = unix_now_ns();
            let received = Received {
                key_expr: sample.key_expr().as_str().to_string(),
                payload: sample.payload().to_bytes().into_owned(),
                attachment: sample.attachment().map(|a| a.to_bytes().into_owned()),
                receive_time_ns,
                zenoh_time_ns: sample.timestamp().map(|t| t.get_time().as_nanos()),
            };
            // blocks while the queue is full; fails only once the writer has stopped
            let _ = tx.send(received);
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to {key_expr}: {}", ehps_telemetry::zenoh_words(e)))?;
    tracing::info!(
        "recording {key_expr} from {banner} into {}{}",
        args.out.display(),
        args.duration.map(|d| format!(" for {d} s")).unwrap_or_else(|| " until Ctrl-C".into())
    );

    let started = Instant::now();
    let deadline = args.duration.map(|d| started + Duration::from_secs_f64(d));
    let mut next_progress = started + Duration::from_secs(1);
    let stopped_by = loop {
        if stop.load(Ordering::SeqCst) {
            break "Ctrl-C";
        }
        let now = Instant::now();
        if deadline.is_some_and(|d| now >= d) {
            break "duration";
        }
        if now >= next_progress {
            eprintln!("record {:>5.1} s: {}", started.elapsed().as_secs_f64(), counts_line(recorder.stats()));
            next_progress += Duration::from_secs(1);
        }
        let mut wait = next_progress.saturating_duration_since(now).min(Duration::from_millis(100));
        if let Some(d) = deadline {
            wait = wait.min(d.saturating_duration_since(now));
        }
        match rx.recv_timeout(wait) {
            Ok(r) => {
                recorder.record(&r.incoming())?;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break "subscriber closed",
        }
    };
    let elapsed_s = started.elapsed().as_secs_f64();
    // what was received before the stop is written too (up to 2 s of it), then the queue goes, so
    // that a callback waiting on a full queue returns, then the subscriber
    let drain_until = Instant::now() + Duration::from_secs(2);
    while Instant::now() < drain_until {
        let Ok(r) = rx.try_recv() else { break };
        recorder.record(&r.incoming())?;
    }
    drop(rx);
    if let Err(e) = subscriber.undeclare().wait() {
        tracing::warn!("undeclaring the subscriber: {}", ehps_telemetry::zenoh_words(e));
    }
    let (writer, stats) = recorder.finish().context("finishing the MCAP file")?;
    let file = writer.into_inner().map_err(|e| e.into_error()).context("writing the MCAP file")?;
    file.sync_all().context("syncing the MCAP file")?;
    drop(file);
    std::fs::rename(part, &args.out)
        .with_context(|| format!("renaming {} to {}", part.display(), args.out.display()))?;
    let bytes = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    print_summary(&args.out, &stats, elapsed_s, bytes, stopped_by);
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn args(out: &Path, duration: Option<f64>, rig: Option<&str>) -> RecordArgs {
        RecordArgs { zenoh: ZenohArgs::default(), out: out.to_path_buf(), duration, rig: rig.map(String::from) }
    }

    fn is_usage(e: &anyhow::Error) -> bool {
        e.chain().any(|c| c.downcast_ref::<ehps_cli::UsageError>().is_some())
    }

    #[test]
    fn bad_arguments_are_usage_errors_that_say_what_to_fix() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run.mcap");
        for d in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e300] {
            let e = check_args(&args(&out, Some(d), None)).unwrap_err();
            assert!(is_usage(&e) && e.to_string().contains("--duration"), "{e}");
        }
        let e = check_args(&args(&out, None, Some("a/b"))).unwrap_err();
        assert!(is_usage(&e), "{e}");
        assert!(check_args(&args(&out, Some(4.0), Some("pytest"))).is_ok());
        let e = create_part(dir.path()).unwrap_err();
        assert!(is_usage(&e) && e.to_string().contains("not a file name"), "{e}");
        let e = create_part(&dir.path().join("missing/run.mcap")).unwrap_err();
        assert!(is_usage(&e) && e.to_string().contains("does not exist"), "{e}");
        let (part, _) = create_part(&out).unwrap();
        assert_eq!(part, dir.path().join("run.mcap.part"));
        // Defect: any file at --out was replaced when the recording finished
        let notes = dir.path().join("notes.mcap");
        std::fs::write(&notes, "my notes\n").unwrap();
        let e = create_part(&notes).unwrap_err();
        assert!(is_usage(&e) && e.to_string().contains("is not an MCAP recording"), "{e}");
        // an earlier recording (the magic, then anything) and an empty file are replaced
        std::fs::write(&notes, b"\x89MCAP0\r\nrest").unwrap();
        assert!(create_part(&notes).is_ok());
        std::fs::write(&notes, b"").unwrap();
        assert!(create_part(&notes).is_ok());
    }

    /// Without a gateway to connect to, the command fails at once, and leaves no file behind.
    #[test]
    fn an_unreachable_gateway_fails_fast_and_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run.mcap");
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let mut a = args(&out, Some(1.0), None);
        a.zenoh.connect = vec![format!("tcp/127.0.0.1:{port}")];
        let t = Instant::now();
        let e = run(&a).unwrap_err();
        assert!(is_usage(&e), "{e:#}");
        assert!(t.elapsed() < Duration::from_secs(20), "{:?}", t.elapsed());
        assert!(!out.exists() && !part_path(&out).exists());
    }
}
