//! Command-line plumbing shared by the ehps-hil binaries (`plant-emulator`, `controller`,
//! `gateway`): the arguments every binary flattens in ([`CommonArgs`], [`bus::BusArgs`],
//! [`AlgorithmArg`]), running a node on the bus until a signal ([`bus`]), logging through
//! `tracing` (filtered by `RUST_LOG`), exit codes, and progress bars that appear only on a terminal.
//!
//! What it does not do: parse any binary's own arguments, or know about the plant or the
//! algorithms beyond the protocol's names for them.

pub mod bus;
pub mod drive;
pub mod output_size;

use std::cell::Cell;
use std::io::IsTerminal;
use std::process::ExitCode;

use ehps_protocol::AlgorithmId;
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments every binary accepts.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Log filter when RUST_LOG is not set (e.g. `info`, `debug`, `ehps_plant_model=trace`).
    #[arg(long, global = true, default_value = "info", env = "EHPS_LOG")]
    pub log: String,
    /// No progress bar even on a terminal.
    #[arg(long, global = true)]
    pub no_progress: bool,
}

impl CommonArgs {
    /// Starts logging to stderr; `RUST_LOG` wins over `--log` (or `EHPS_LOG`). A filter that does
    /// not parse (`foo=[[[`, `=x`) is a usage error; it was quietly `info`. A bare word is a target
    /// to the filter, so a misspelt level (`debg`) still parses: it shows the logs of no target.
    pub fn init_logging(&self) -> anyhow::Result<()> {
        use tracing_subscriber::EnvFilter;
        let filter = match std::env::var("RUST_LOG") {
            Ok(text) if !text.trim().is_empty() => EnvFilter::try_new(&text).map_err(|e| {
                usage(format!(
                    "RUST_LOG={text}: {e} (a filter such as `info` or `ehps_plant_model=debug`; unset it to use --log)"
                ))
            })?,
            _ => EnvFilter::try_new(&self.log).map_err(|e| {
                usage(format!(
                    "--log (or EHPS_LOG) {}: {e} (a filter such as `info`, `debug` or `ehps_plant_model=trace`)",
                    self.log
                ))
            })?,
        };
        // A second initialisation (in tests) is harmless: keep the first subscriber.
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(std::io::stderr().is_terminal())
            .try_init();
        Ok(())
    }

    /// A progress bar over `len` units on stderr, hidden when stderr is not a terminal or
    /// `--no-progress` was given.
    pub fn progress(&self, len: u64, what: &str) -> ProgressBar {
        if self.no_progress || !std::io::stderr().is_terminal() {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::new(len);
        let style = ProgressStyle::with_template("{msg} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_message(what.to_string());
        bar
    }

    /// [`Self::progress`] that, where the bar is hidden (a log file, CI, `--no-progress`), logs
    /// a line every [`PROGRESS_LOG_PERIOD`] instead: a long run is never silent.
    pub fn logged_progress(&self, len: u64, what: &str) -> LoggedProgress {
        let now = std::time::Instant::now();
        LoggedProgress {
            bar: self.progress(len, what),
            what: what.to_string(),
            len,
            started: now,
            last: Cell::new(now),
        }
    }
}

/// How often a hidden [`LoggedProgress`] logs.
pub const PROGRESS_LOG_PERIOD: std::time::Duration = std::time::Duration::from_secs(10);

/// A progress bar, or log lines where it is hidden (see [`CommonArgs::logged_progress`]).
#[derive(Debug)]
pub struct LoggedProgress {
    bar: ProgressBar,
    what: String,
    len: u64,
    started: std::time::Instant,
    // a Cell, so that a run's row and progress callbacks can both hold the bar
    last: Cell<std::time::Instant>,
}

impl LoggedProgress {
    /// `position` of the `len` units done.
    pub fn set_position(&self, position: u64) {
        self.bar.set_position(position);
        if self.bar.is_hidden() && self.last.get().elapsed() >= PROGRESS_LOG_PERIOD {
            self.last.set(std::time::Instant::now());
            let percent = 100.0 * position as f64 / self.len.max(1) as f64;
            tracing::info!("{}: {percent:.0} % after {:.0} s", self.what, self.started.elapsed().as_secs_f64());
        }
    }

    /// Logs a warning without tearing the bar (it is redrawn under the line).
    pub fn warn(&self, message: &str) {
        self.bar.suspend(|| tracing::warn!("{message}"));
    }

    /// Removes the bar (nothing to do for log lines).
    pub fn finish_and_clear(&self) {
        self.bar.finish_and_clear();
    }
}

/// `--algorithm`: the protocol's algorithm names ([`AlgorithmId::name`]), or `all`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AlgorithmArg {
    /// PID.
    Pid,
    /// Actor-critic PID.
    Acpid,
    /// Adaptive backstepping sliding mode (model-based).
    Bsmc,
    /// The paper's model-free BSM-RBF.
    Proposed,
    /// All four.
    All,
}

/// The parser of `--algorithm` where one algorithm runs (`controller run`, `gateway demo`,
/// `gateway soak`): the protocol's four names without `all`, so that `--help` offers only what
/// is accepted. Use as `#[arg(long, value_parser = ehps_cli::one_algorithm())]`.
pub fn one_algorithm() -> impl clap::builder::TypedValueParser<Value = AlgorithmArg> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(AlgorithmId::ALL.map(AlgorithmId::name))
        // the possible values are the protocol's names, each a variant
        .map(|name| <AlgorithmArg as clap::ValueEnum>::from_str(&name, false).unwrap_or(AlgorithmArg::Proposed))
}

impl AlgorithmArg {
    /// The algorithms named.
    pub fn algorithms(self) -> Vec<AlgorithmId> {
        match self {
            AlgorithmArg::Pid => vec![AlgorithmId::Pid],
            AlgorithmArg::Acpid => vec![AlgorithmId::Acpid],
            AlgorithmArg::Bsmc => vec![AlgorithmId::Bsmc],
            AlgorithmArg::Proposed => vec![AlgorithmId::Proposed],
            AlgorithmArg::All => AlgorithmId::ALL.to_vec(),
        }
    }

    /// The one algorithm named; `all` is a usage error for `command`, which runs one.
    pub fn one(self, command: &str) -> anyhow::Result<AlgorithmId> {
        match self.algorithms()[..] {
            [one] => Ok(one),
            _ => Err(usage(format!("`{command}` takes one algorithm, not `all`"))),
        }
    }
}

/// Marks an error as the user's to fix (bad usage, bad configuration, bad input file): exit code 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// Wraps a message as a [`UsageError`].
pub fn usage(message: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(UsageError(message.to_string()))
}

/// Runs a binary's main body: prints the error chain once and maps it to the exit code (2 for a
/// [`UsageError`] anywhere in the chain, 1 otherwise).
pub fn exit_with(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.chain().any(|c| c.downcast_ref::<UsageError>().is_some()) {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Reads and parses an optional configuration file, or gives the default without one. A file that
/// cannot be read or does not parse is a usage error that names it.
pub fn load_or_default<T: Default, E: std::fmt::Display>(
    path: Option<&std::path::Path>,
    what: &str,
    parse: impl FnOnce(&str) -> Result<T, E>,
) -> anyhow::Result<T> {
    match path {
        None => Ok(T::default()),
        Some(p) => parse(&read_input(p, what)?).map_err(|e| usage(format!("{}: {e}", p.display()))),
    }
}

/// Longest `--duration` a command takes, s (about 30 years): a deadline or a step count sized
/// from it must fit the clock and a `usize` (1e300 panicked in `Duration::from_secs_f64`).
pub const MAX_DURATION_S: f64 = 1.0e9;

/// Checks a `--duration` of seconds: in (0, [`MAX_DURATION_S`]], or a usage error that gives the
/// range and ends with `hint` (what else the user can do, or empty).
pub fn check_duration(duration_s: f64, hint: &str) -> anyhow::Result<()> {
    check_duration_up_to(duration_s, MAX_DURATION_S, hint)
}

/// [`check_duration`] with another bound, `max_s` (a simulation's day): in (0, `max_s`].
pub fn check_duration_up_to(duration_s: f64, max_s: f64, hint: &str) -> anyhow::Result<()> {
    use ehps_protocol::number::Readable;
    if duration_s.is_finite() && duration_s > 0.0 && duration_s <= max_s {
        Ok(())
    } else {
        Err(usage(format!(
            "--duration {} must be a number of seconds in (0, {}]{hint}",
            Readable(duration_s),
            Readable(max_s)
        )))
    }
}

/// Creates an output directory the user named (`--out`) and any missing parents; one that cannot
/// be created (a path under a file, a read-only place) is the user's to fix: a usage error.
pub fn create_output_dir(dir: &std::path::Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| {
        usage(format!("--out {}: cannot create it: {e} (check the path and its permissions)", dir.display()))
    })?;
    // A folder that exists is not one that takes files (read-only, or /proc): find out now, not
    // after the work whose results it was to hold.
    // a name of this process and moment, created new: never someone else's file
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let probe = dir.join(format!(".ehps-write-test-{}-{nanos}", std::process::id()));
    std::fs::OpenOptions::new().write(true).create_new(true).open(&probe).map_err(|e| {
        usage(format!("--out {}: cannot write into it: {e} (check the path and its permissions)", dir.display()))
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Fails with a usage error when one of the files `names` that a command will write into `dir`
/// is a folder there (it would fail only once the work is done).
pub fn check_output_names(dir: &std::path::Path, names: &[impl AsRef<str>]) -> anyhow::Result<()> {
    match names.iter().map(|n| dir.join(n.as_ref())).find(|p| p.is_dir()) {
        Some(p) => Err(usage(format!(
            "{} is a folder: this command writes a file there; move it or pick another --out",
            p.display()
        ))),
        None => Ok(()),
    }
}

/// Whether two paths name one file: the same device and inode, so a symbolic or hard link, or
/// `./u.csv` beside `u.csv`, is the file itself. False when either is not there.
fn same_file(a: &std::path::Path, b: &std::path::Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Fails with a usage error when the output file `output` is one of the command's input files
/// (`inputs`: each option's name and path), by another name too (`./u.csv`, a symbolic or hard
/// link). Why: the output is created, so truncated, and the input was gone once the run had read
/// it.
pub fn check_output_is_not_an_input(
    output_option: &str,
    output: &std::path::Path,
    inputs: &[(&str, &std::path::Path)],
) -> anyhow::Result<()> {
    match inputs.iter().find(|(_, p)| same_file(output, p)) {
        Some((option, p)) => Err(usage(format!(
            "{output_option} {} is the {option} file {}: writing it would destroy it; pick another {output_option}",
            output.display(),
            p.display()
        ))),
        None => Ok(()),
    }
}

/// How much of an existing file [`check_replaceable`] reads to tell its format.
pub const REPLACEABLE_HEAD_BYTES: u64 = 64 * 1024;

/// Fails with a usage error when the output `path` (given as `option`) exists and is not a file
/// of the command's own `format` ("a candump log", "an MCAP recording"), which writing it would
/// destroy: `is_own` is asked about its first bytes (at most [`REPLACEABLE_HEAD_BYTES`]). A file
/// of that format (an earlier run's output) or an empty one passes and is replaced, as is the
/// command's purpose; so does a path that is missing or a folder, which creating the output
/// names, and one that is not a regular file (a pipe, `/dev/stdout`, a terminal: writing to it
/// destroys nothing, and opening a pipe to read it would wait for ever). A regular file that
/// cannot be read to tell is refused, naming why. `consequence` says what would replace it
/// ("recording would overwrite it").
/// Why: `--record config/plant-node.toml` had emptied the settings the run had just read, and
/// `gateway record --out README.md` renamed its recording over the README.
pub fn check_replaceable(
    option: &str,
    path: &std::path::Path,
    format: &str,
    is_own: impl Fn(&[u8]) -> bool,
    consequence: &str,
) -> anyhow::Result<()> {
    use std::io::Read;
    if !std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
        return Ok(());
    }
    let mut head = Vec::new();
    if let Err(e) = std::fs::File::open(path).and_then(|f| f.take(REPLACEABLE_HEAD_BYTES).read_to_end(&mut head)) {
        return Err(usage(format!(
            "{option} {}: the file exists and cannot be read to tell whether it is {format} ({e}): {consequence}; \
             pick another {option}, or remove the file if it is not needed",
            path.display()
        )));
    }
    if head.is_empty() || is_own(&head) {
        return Ok(());
    }
    // its first line, if it is text, so the user sees which file it is
    let text = String::from_utf8_lossy(&head);
    let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
    let begins =
        if !first.is_empty() && first.chars().all(|c| !c.is_control() || c == '\t') && !first.contains('\u{fffd}') {
            format!(" (it begins `{}`)", first.trim_end().chars().take(60).collect::<String>())
        } else {
            String::new()
        };
    Err(usage(format!(
        "{option} {}: the file exists and is not {format}{begins}: {consequence}; pick another {option}, or remove \
         the file if it is not needed",
        path.display()
    )))
}

/// Creates an output file the user named; one that cannot be created is a usage error, as
/// [`create_output_dir`].
pub fn create_output_file(path: &std::path::Path) -> anyhow::Result<std::fs::File> {
    std::fs::File::create(path)
        .map_err(|e| usage(format!("{}: cannot create it: {e} (check the path and its permissions)", path.display())))
}

/// The context of a write error that stopped a run at control time `t_s`: which file, and where
/// the run stopped (`controller simulate` and `plant-emulator simulate` say it the same way).
pub fn cannot_write_at(path: &std::path::Path, t_s: f64) -> String {
    format!("cannot write {} (the run stopped there, at t = {t_s:.4} s)", path.display())
}

/// Where a node's settings came from, for an error about one of them: `node settings: FILE` (or
/// `the default node settings`) and the options that overrode it (`with --rate 0`).
pub fn settings_source(file: Option<&std::path::Path>, overrides: &[(&str, Option<String>)]) -> String {
    let mut source =
        file.map_or("the default node settings".to_string(), |f| format!("node settings: {}", f.display()));
    let given: Vec<String> =
        overrides.iter().filter_map(|(option, value)| value.as_ref().map(|v| format!("{option} {v}"))).collect();
    if !given.is_empty() {
        source.push_str(&format!(" with {}", given.join(", ")));
    }
    source
}

/// Reads a file for configuration or input; a missing or unreadable file is a usage error.
pub fn read_input(path: &std::path::Path, what: &str) -> anyhow::Result<String> {
    std::fs::read_to_string(path).map_err(|e| usage(format!("cannot read {what} {}: {e}", path.display())))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Another format's file is refused, named by its first line when that is text; the
    /// command's own, an empty file, a missing path and a folder pass.
    #[test]
    fn only_a_file_of_the_commands_own_format_is_replaceable() {
        let dir = tempfile::tempdir().unwrap();
        let own = |head: &[u8]| head.starts_with(b"OWN");
        let check =
            |path: &std::path::Path| check_replaceable("--out", path, "an own file", own, "writing would replace it");
        let notes = dir.path().join("notes.txt");
        std::fs::write(&notes, "\n\n# my notes\nmore\n").unwrap();
        let e = check(&notes).unwrap_err();
        let text = e.to_string();
        assert!(e.downcast_ref::<UsageError>().is_some(), "a usage error");
        assert!(text.contains("is not an own file (it begins `# my notes`): writing would replace it"), "{text}");
        std::fs::write(&notes, b"\x00\xff\xfe binary").unwrap();
        let text = check(&notes).unwrap_err().to_string();
        assert!(text.contains("is not an own file: writing") && !text.contains("begins"), "{text}");
        for (name, bytes) in [("own.bin", &b"OWN and more"[..]), ("empty.bin", &b""[..])] {
            let p = dir.path().join(name);
            std::fs::write(&p, bytes).unwrap();
            assert!(check(&p).is_ok(), "{name}");
        }
        assert!(check(&dir.path().join("missing")).is_ok() && check(dir.path()).is_ok());
        // a regular file of blank lines is not empty: refused, without an empty `begins`
        std::fs::write(&notes, "\n  \n").unwrap();
        let text = check(&notes).unwrap_err().to_string();
        assert!(text.contains("is not an own file: writing") && !text.contains("begins"), "{text}");
        // not a regular file: nothing to destroy, and nothing read (a pipe would block the read)
        assert!(check(std::path::Path::new("/dev/null")).is_ok());
        // a regular file that cannot be read is refused, not replaced
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::write(&notes, "secret").unwrap();
            std::fs::set_permissions(&notes, std::fs::Permissions::from_mode(0o200)).unwrap();
            // root reads it anyway (CI runs as root): then it is refused as another format
            let text = check(&notes).unwrap_err().to_string();
            assert!(text.contains("cannot be read") || text.contains("is not an own file"), "{text}");
        }
    }

    #[test]
    fn a_settings_error_names_the_file_and_the_options_that_overrode_it() {
        let file = std::path::Path::new("config/plant-node.toml");
        assert_eq!(settings_source(Some(file), &[("--rate", None)]), "node settings: config/plant-node.toml");
        assert_eq!(
            settings_source(None, &[("--rate", Some("0".into())), ("--duration", Some("5".into()))]),
            "the default node settings with --rate 0, --duration 5"
        );
    }

    #[test]
    fn an_output_folder_that_takes_no_file_is_refused_before_the_work() {
        let e = create_output_dir(std::path::Path::new("/proc/self")).unwrap_err();
        assert!(e.is::<UsageError>() && e.to_string().contains("cannot write into it"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        create_output_dir(dir.path()).unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "the probe is gone");
        std::fs::create_dir(dir.path().join("runs.json")).unwrap();
        assert!(check_output_names(dir.path(), &["summary.md"]).is_ok());
        let e = check_output_names(dir.path(), &["summary.md", "runs.json"]).unwrap_err();
        assert!(e.is::<UsageError>() && e.to_string().contains("runs.json is a folder"), "{e}");
    }

    #[test]
    fn algorithm_names_are_the_protocols() {
        use clap::ValueEnum;
        for a in AlgorithmId::ALL {
            let arg = AlgorithmArg::from_str(a.name(), false).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(arg.one("x").ok(), Some(a));
        }
        assert!(AlgorithmArg::All.one("x").is_err());
        assert_eq!(AlgorithmArg::All.algorithms(), AlgorithmId::ALL);
    }

    #[test]
    fn a_duration_outside_its_range_is_a_usage_error_with_the_hint() {
        assert!(check_duration(0.1, "").is_ok() && check_duration(MAX_DURATION_S, "").is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e300] {
            let Err(e) = check_duration(bad, " (or leave it out)") else { panic!("{bad} accepted") };
            assert!(e.chain().any(|c| c.downcast_ref::<UsageError>().is_some()), "{e}");
            assert!(e.to_string().starts_with("--duration") && e.to_string().ends_with("(or leave it out)"), "{e}");
        }
        assert!(check_duration_up_to(86_400.0, 86_400.0, "").is_ok());
        let Err(e) = check_duration_up_to(86_401.0, 86_400.0, "") else { panic!("a day and a second accepted") };
        assert_eq!(e.to_string(), "--duration 86401 must be a number of seconds in (0, 86400]");
    }
}
