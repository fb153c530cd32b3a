//! Records every frame a transport sends or receives in candump's log format
//! (`(1700000000.123456) vcan0 123#DEADBEEF`), which can-utils' canplayer and python-can read.

use std::io::{BufWriter, Write};
use std::time::SystemTime;

use ehps_protocol::CanFrame;

use crate::{BusError, Transport};

/// Wraps a transport and logs its traffic (or passes it through, with no log file).
#[derive(Debug)]
pub struct Recorder<T> {
    inner: T,
    out: Option<BufWriter<std::fs::File>>,
    path: String,
    interface: String,
}

impl<T: Transport> Recorder<T> {
    /// Wraps `inner`, creating (truncating) the log at `path`; `None` records nothing.
    pub fn new(inner: T, path: Option<&std::path::Path>) -> Result<Self, BusError> {
        let interface = inner.interface().to_string();
        let Some(path) = path else {
            return Ok(Self { inner, out: None, path: String::new(), interface });
        };
        let file = std::fs::File::create(path)
            .map_err(|source| BusError::Record { path: path.display().to_string(), source })?;
        Ok(Self {
            inner,
            out: Some(BufWriter::with_capacity(1 << 16, file)),
            path: path.display().to_string(),
            interface,
        })
    }

    fn log(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let Some(out) = self.out.as_mut() else { return Ok(()) };
        let now = SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).unwrap_or_default();
        ehps_protocol::candump::write_line(out, now.as_secs(), now.subsec_micros(), &self.interface, frame)
            .map_err(|source| BusError::Record { path: self.path.clone(), source })
    }

    /// Writes what is buffered to the file.
    pub fn flush(&mut self) -> Result<(), BusError> {
        match self.out.as_mut() {
            Some(out) => out.flush().map_err(|source| BusError::Record { path: self.path.clone(), source }),
            None => Ok(()),
        }
    }
}

impl<T> Drop for Recorder<T> {
    fn drop(&mut self) {
        // nothing lost on the way out; an error here has nowhere to go but the log
        if let Some(Err(e)) = self.out.as_mut().map(|o| o.flush()) {
            tracing::error!("recording to {}: {e}", self.path);
        }
    }
}

impl<T: Transport> Transport for Recorder<T> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.inner.send(frame).await?;
        self.log(frame)
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        let frame = self.inner.recv().await?;
        self.log(&frame)?;
        Ok(frame)
    }

    async fn recover(&mut self) -> Result<(), BusError> {
        self.inner.recover().await
    }

    fn interface(&self) -> &str {
        self.inner.interface()
    }

    fn foreign(&self) -> crate::ForeignCounts {
        self.inner.foreign()
    }
}
