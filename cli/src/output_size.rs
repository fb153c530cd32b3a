//! The projected size of a streamed CSV: a long simulation says early, after its first rows,
//! how much it will write and whether the disk holds it, instead of failing at the end (a day at
//! 10 kHz is 160–440 GB of `controller simulate` CSV per algorithm).

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Rows after which the size is first projected: few enough that the warning comes at once (the
/// projections after more rows, [`PROJECT_AT_ROWS`], follow the row width as the run moves).
pub const ROWS_TO_PROJECT: u64 = 1000;

/// A projected file above this size is named even when it fits, bytes (10 GB).
pub const LARGE_BYTES: u64 = 10_000_000_000;

/// A writer that counts the bytes written through it.
#[derive(Debug)]
pub struct CountingWriter<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> CountingWriter<W> {
    /// Counts what goes to `inner`.
    pub fn new(inner: W) -> Self {
        Self { inner, bytes: 0 }
    }

    /// Bytes written so far.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }
}

impl<W: Write> Write for CountingWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Bytes free to this user on the filesystem that holds the open `file`, if the system says (the
/// file itself, not its folder's path: a symbolic link may point to another disk).
// fsblkcnt_t and c_ulong are u64 here, u32 on some 32-bit targets
#[allow(clippy::useless_conversion)]
pub fn free_bytes(file: &File) -> Option<u64> {
    let s = nix::sys::statvfs::fstatvfs(file).ok()?;
    Some(u64::from(s.blocks_available()).saturating_mul(u64::from(s.fragment_size())))
}

/// What a projection finds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Projection {
    /// The file, or it and the files after it, will not fit: the warning, ending in the advice.
    WillNotFit(String),
    /// It fits, but is above [`LARGE_BYTES`]: the warning.
    Large(String),
    /// Nothing to say.
    Fine,
}

/// What to say of a file projected at `projected` bytes, with `files_after` files of about its
/// size to be written after it on the same filesystem and `free` bytes free there: together they
/// do not fit (then `advice` says what to do), or the file is above [`LARGE_BYTES`].
pub fn project(path: &Path, projected: u64, files_after: u64, free: Option<u64>, advice: &str) -> Projection {
    let gb = |b: u64| b as f64 / 1e9;
    let together = projected.saturating_mul(files_after.saturating_add(1));
    match free {
        Some(free) if projected > free => Projection::WillNotFit(format!(
            "{} will not fit: at this rate it grows to about {:.1} GB, and its filesystem has {:.1} GB free; {advice}",
            path.display(),
            gb(projected),
            gb(free)
        )),
        Some(free) if together > free => Projection::WillNotFit(format!(
            "{} and the {files_after} CSV(s) after it will not fit together: at this rate it grows to about \
             {:.1} GB, and with theirs, if they are the same, about {:.1} GB, where its filesystem has {:.1} GB \
             free; {advice}",
            path.display(),
            gb(projected),
            gb(together),
            gb(free)
        )),
        _ if projected > LARGE_BYTES => Projection::Large(format!(
            "{} grows to about {:.1} GB at this rate{}",
            path.display(),
            gb(projected),
            free.map_or(String::new(), |f| format!(" ({:.1} GB free)", gb(f)))
        )),
        _ => Projection::Fine,
    }
}

/// Rows after which the size is projected (again): the first rows of a run at rest are shorter
/// than the rows of its motion, so a projection from them alone can miss by a factor of 2–3.
pub const PROJECT_AT_ROWS: [u64; 3] = [ROWS_TO_PROJECT, 100_000, 1_000_000];

/// Watches a CSV of `total_rows` rows as it is written and gives a warning when a projection at
/// [`PROJECT_AT_ROWS`] has one ([`project`]): at most one that it is large, and one that it will
/// not fit, after which it stops (a file that looked large at rest may not fit once the piston
/// moves). A file that is not a regular file (`/dev/null`, a pipe) is not watched.
#[derive(Debug)]
pub struct SizeWatch {
    path: PathBuf,
    total_rows: u64,
    files_after: u64,
    free: Option<u64>,
    advice: &'static str,
    watched: bool,
    next: usize,
    said_large: bool,
}

impl SizeWatch {
    /// A watch of the open `file` at `path`, which will hold `total_rows` rows, with
    /// `files_after` files of about its size to follow on the same filesystem; `advice` ends a
    /// warning that they will not fit (the options of the command that writes them).
    pub fn new(path: &Path, file: &File, total_rows: u64, files_after: u64, advice: &'static str) -> Self {
        let regular = file.metadata().is_ok_and(|m| m.is_file());
        let free = if regular { free_bytes(file) } else { None };
        Self::with_free(path, regular, free, total_rows, files_after, advice)
    }

    /// [`Self::new`] with the free space given (`watched` false: nothing to watch).
    pub fn with_free(
        path: &Path,
        watched: bool,
        free: Option<u64>,
        total_rows: u64,
        files_after: u64,
        advice: &'static str,
    ) -> Self {
        Self { path: path.to_path_buf(), total_rows, files_after, free, advice, watched, next: 0, said_large: false }
    }

    /// After each row: `rows` written so far in `bytes` (header included). Returns the warning
    /// to log, if one is due.
    pub fn row(&mut self, rows: u64, bytes: u64) -> Option<String> {
        let at = (*PROJECT_AT_ROWS.get(self.next)?).min(self.total_rows.max(1));
        if !self.watched || rows < at {
            return None;
        }
        self.next += 1;
        let projected = (bytes as f64 * self.total_rows as f64 / rows as f64) as u64;
        match project(&self.path, projected, self.files_after, self.free, self.advice) {
            Projection::WillNotFit(warning) => {
                self.next = PROJECT_AT_ROWS.len();
                Some(warning)
            }
            Projection::Large(warning) if !self.said_large => {
                self.said_large = true;
                Some(warning)
            }
            Projection::Large(_) | Projection::Fine => None,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const ADVICE: &str = "shorten --duration";

    fn text(p: Projection) -> String {
        match p {
            Projection::WillNotFit(t) => format!("not fit: {t}"),
            Projection::Large(t) => format!("large: {t}"),
            Projection::Fine => "fine".into(),
        }
    }

    #[test]
    fn a_file_that_does_not_fit_or_is_large_is_named_and_a_small_one_is_not() {
        let p = Path::new("out/proposed.csv");
        let fit = text(project(p, 2_000_000_000_000, 0, Some(76_000_000_000), ADVICE));
        assert!(fit.starts_with("not fit: out/proposed.csv will not fit"), "{fit}");
        assert!(fit.contains("2000.0 GB") && fit.contains("76.0 GB free") && fit.ends_with(ADVICE), "{fit}");
        let large = text(project(p, 20_000_000_000, 0, Some(76_000_000_000), ADVICE));
        assert!(large.starts_with("large: ") && large.contains("about 20.0 GB"), "{large}");
        assert!(text(project(p, 20_000_000_000, 0, None, ADVICE)).contains("20.0 GB at this rate"));
        assert_eq!(project(p, 280_000_000, 0, Some(76_000_000_000), ADVICE), Projection::Fine);
        // four files of 25 GB fit one at a time into 76 GB, not together: said of all four
        let four = text(project(p, 25_000_000_000, 3, Some(76_000_000_000), ADVICE));
        assert!(
            four.contains("and the 3 CSV(s) after it will not fit together") && four.contains("100.0 GB"),
            "{four}"
        );
    }

    #[test]
    fn the_watch_projects_at_its_checkpoints_until_it_has_said_it_will_not_fit() {
        // 500 bytes a row over a billion rows: 500 GB, against 1 TB free: large, and fits
        let mut watch =
            SizeWatch::with_free(Path::new("proposed.csv"), true, Some(1_000_000_000_000), 1_000_000_000, 0, ADVICE);
        assert_eq!(watch.row(999, 999 * 500), None, "too early to project");
        let warning = watch.row(1000, 1000 * 500).unwrap();
        assert!(warning.contains("500.0 GB") && !warning.contains("not fit"), "{warning}");
        assert_eq!(watch.row(100_000, 100_000 * 500), None, "large, once");
        // wider rows once it moves: 1.5 TB will not fit, and is said although large was
        let late = watch.row(1_000_000, 1_000_000 * 1500).unwrap();
        assert!(late.contains("will not fit") && late.contains("1500.0 GB"), "{late}");
        // ten million rows, at rest first (100 bytes), then moving (2000): 1 GB at 1000 rows is no
        // news, 20 GB at 100 000 is
        let mut quiet =
            SizeWatch::with_free(Path::new("pid.csv"), true, Some(1_000_000_000_000), 10_000_000, 0, ADVICE);
        assert_eq!(quiet.row(1000, 1000 * 100), None);
        assert_eq!(quiet.row(99_999, 99_999 * 2000), None, "between checkpoints");
        let large = quiet.row(100_000, 100_000 * 2000).unwrap();
        assert!(large.contains("about 20.0 GB") && !large.contains("not fit"), "{large}");
        // a short file is projected at its end
        let mut short = SizeWatch::with_free(Path::new("pid.csv"), true, Some(1), 10, 0, ADVICE);
        assert!(short.row(10, 1000).unwrap().contains("will not fit"));
        // /dev/null is not watched
        let mut null = SizeWatch::with_free(Path::new("/dev/null"), false, Some(1), 10, 0, ADVICE);
        assert_eq!(null.row(10, 1_000_000), None);
    }

    #[test]
    fn the_counting_writer_counts_what_it_passes_on() {
        let mut w = CountingWriter::new(Vec::new());
        write!(w, "t,x\n{:.4},{}\n", 0.5, 0.25).unwrap();
        assert_eq!(w.bytes(), 16);
        assert_eq!(w.inner, b"t,x\n0.5000,0.25\n");
    }

    #[test]
    fn a_regular_file_has_a_filesystem_and_dev_null_is_not_watched() {
        let file = tempfile::tempfile().unwrap();
        assert!(free_bytes(&file).is_some());
        let null = File::options().write(true).open("/dev/null").unwrap();
        let mut watch = SizeWatch::new(Path::new("/dev/null"), &null, 1000, 0, ADVICE);
        // a terabyte a row would be a warning for a regular file
        assert_eq!(watch.row(1000, 1_000_000_000_000_000), None);
    }
}
