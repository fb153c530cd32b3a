//! The projected size of a streamed CSV: a long simulation says early, after its first rows,
//! how much it will write and whether the disk holds it, instead of failing at the end (a day at
//! 10 kHz is 160–440 GB of `controller simulate` CSV per algorithm).

use std::io::Write;
use std::path::{Path, PathBuf};

/// Rows after which the size is projected: enough that the row width is typical (the first rows,
/// at rest, are shorter), few enough that the warning comes at once.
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

/// Bytes free to this user on the filesystem that holds `path`, if the system says.
// fsblkcnt_t and c_ulong are u64 here, u32 on some 32-bit targets
#[allow(clippy::useless_conversion)]
pub fn free_bytes(path: &Path) -> Option<u64> {
    let s = nix::sys::statvfs::statvfs(path).ok()?;
    Some(u64::from(s.blocks_available()).saturating_mul(u64::from(s.fragment_size())))
}

/// The warning for a file projected at `projected` bytes with `free` bytes free, if one is due:
/// it does not fit, or it is above [`LARGE_BYTES`].
pub fn projection_warning(path: &Path, projected: u64, free: Option<u64>) -> Option<String> {
    let gb = |b: u64| b as f64 / 1e9;
    match free {
        Some(free) if projected > free => Some(format!(
            "{} will not fit: at this rate it grows to about {:.1} GB, and its filesystem has {:.1} GB free; \
             stop it (Ctrl-C) and shorten --duration or lower --rate, or pick another --out",
            path.display(),
            gb(projected),
            gb(free)
        )),
        _ if projected > LARGE_BYTES => Some(format!(
            "{} grows to about {:.1} GB at this rate{}",
            path.display(),
            gb(projected),
            free.map_or(String::new(), |f| format!(" ({:.1} GB free)", gb(f)))
        )),
        _ => None,
    }
}

/// Watches a CSV of `total_rows` rows as it is written and gives its warning once, after
/// [`ROWS_TO_PROJECT`] rows, if [`projection_warning`] has one.
#[derive(Debug)]
pub struct SizeWatch {
    path: PathBuf,
    total_rows: u64,
    projected: bool,
}

impl SizeWatch {
    /// A watch of the file at `path`, which will hold `total_rows` rows.
    pub fn new(path: &Path, total_rows: u64) -> Self {
        Self { path: path.to_path_buf(), total_rows, projected: false }
    }

    /// After each row: `rows` written so far in `bytes` (header included). Returns the warning
    /// to log, at most once.
    pub fn row(&mut self, rows: u64, bytes: u64) -> Option<String> {
        if self.projected || rows < ROWS_TO_PROJECT.min(self.total_rows.max(1)) {
            return None;
        }
        self.projected = true;
        let projected = (bytes as f64 * self.total_rows as f64 / rows as f64) as u64;
        let dir = match self.path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        projection_warning(&self.path, projected, free_bytes(dir))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn a_file_that_does_not_fit_or_is_large_is_named_and_a_small_one_is_not() {
        let p = Path::new("out/proposed.csv");
        let fit = projection_warning(p, 2_000_000_000_000, Some(76_000_000_000)).unwrap();
        assert!(fit.contains("will not fit") && fit.contains("2000.0 GB") && fit.contains("76.0 GB free"), "{fit}");
        let large = projection_warning(p, 20_000_000_000, Some(76_000_000_000)).unwrap();
        assert!(large.contains("about 20.0 GB") && !large.contains("not fit"), "{large}");
        assert!(projection_warning(p, 20_000_000_000, None).unwrap().contains("20.0 GB at this rate"));
        assert_eq!(projection_warning(p, 280_000_000, Some(76_000_000_000)), None);
    }

    #[test]
    fn the_watch_projects_once_after_its_first_thousand_rows() {
        // 500 bytes a row over a billion rows: 500 GB, beyond LARGE_BYTES, whatever the disk
        let mut watch = SizeWatch::new(Path::new("proposed.csv"), 1_000_000_000);
        assert_eq!(watch.row(999, 999 * 500), None, "too early to project");
        let warning = watch.row(1000, 1000 * 500).unwrap();
        assert!(warning.contains("500.0 GB"), "{warning}");
        assert_eq!(watch.row(1001, 1001 * 500), None, "once");
        // a short file is projected at its end, and is no news
        let mut short = SizeWatch::new(Path::new("pid.csv"), 10);
        assert_eq!(short.row(10, 1000), None);
    }

    #[test]
    fn the_counting_writer_counts_what_it_passes_on() {
        let mut w = CountingWriter::new(Vec::new());
        write!(w, "t,x\n{:.4},{}\n", 0.5, 0.25).unwrap();
        assert_eq!(w.bytes(), 16);
        assert_eq!(w.inner, b"t,x\n0.5000,0.25\n");
    }

    #[test]
    fn the_filesystem_of_a_folder_that_exists_has_a_size() {
        let free = free_bytes(Path::new(".")).unwrap();
        assert!(free > 0, "{free}");
        assert_eq!(free_bytes(Path::new("/no/such/folder")), None);
    }
}
