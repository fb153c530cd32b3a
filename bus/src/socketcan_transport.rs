//! SocketCAN through the socketcan crate's tokio socket: any interface (`vcan0`, `can0`), error
//! frames enabled so that bus-off and error-passive states reach the logs and `Status`.
//!
//! Foreign traffic is not trouble: on a bus shared with J1939 or CANopen devices, remote frames and
//! the extended-ID frames nobody asked for are counted and dropped here, never reported as errors
//! (which would make the runner back off); the extended identifiers a node reads (its sensor
//! map's, [`SocketCan::pass_extended`]) are counted and passed on. Dropping the rest here, not in
//! the node, keeps a flood of them from costing a runner wake-up each. Error frames are counted and reported (`BusError::ErrorFrame`, shown as
//! `BUS_ERROR` in `Status`), but the socket is fine and is not reopened.

use ehps_protocol::CanFrame;
use socketcan::tokio::CanSocket;
use socketcan::{EmbeddedFrame, ExtendedId, Id, SocketOptions, StandardId};

use crate::{BusError, ForeignCounts, Transport};

/// A SocketCAN socket on one interface.
#[derive(Debug)]
pub struct SocketCan {
    interface: String,
    socket: CanSocket,
    foreign: ForeignCounts,
    /// The 29-bit identifiers passed on; every other extended frame is dropped.
    pass_extended: Vec<u32>,
}

impl SocketCan {
    /// Opens `interface` and subscribes to its error frames.
    pub fn open(interface: &str) -> Result<Self, BusError> {
        let open_error = |source| BusError::Open { interface: interface.to_string(), source };
        let socket = CanSocket::open(interface).map_err(open_error)?;
        socket.set_error_filter_accept_all().map_err(open_error)?;
        Ok(Self {
            interface: interface.to_string(),
            socket,
            foreign: ForeignCounts::default(),
            pass_extended: Vec::new(),
        })
    }

    /// Passes on extended frames with these 29-bit identifiers (a sensor map's); the others are
    /// still counted and dropped.
    pub fn pass_extended(&mut self, ids: &[u32]) {
        self.pass_extended = ids.to_vec();
    }

    fn io(&self, source: std::io::Error) -> BusError {
        if source.raw_os_error() == Some(105) {
            // ENOBUFS: the transmit queue is full
            return BusError::BufferFull { interface: self.interface.clone() };
        }
        BusError::Io { interface: self.interface.clone(), source }
    }
}

impl Transport for SocketCan {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let id = if frame.is_extended() {
            ExtendedId::new(frame.id()).map(Id::Extended)
        } else {
            frame.standard_id().and_then(StandardId::new).map(Id::Standard)
        }
        .ok_or(BusError::Unsupported { interface: self.interface.clone(), what: "identifier" })?;
        let out = socketcan::CanFrame::new(id, frame.data())
            .ok_or(BusError::Unsupported { interface: self.interface.clone(), what: "frame" })?;
        self.socket.write_frame(out).await.map_err(|e| self.io(e))
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        loop {
            // cancel-safe: a frame is either still in the socket or returned whole
            let frame = self.socket.read_frame().await.map_err(|e| self.io(e))?;
            match classify(frame) {
                Incoming::Frame(f) => {
                    if f.is_extended() {
                        self.foreign.extended += 1;
                        if !self.pass_extended.contains(&f.id()) {
                            continue;
                        }
                    }
                    return Ok(f);
                }
                Incoming::Remote => self.foreign.remote += 1,
                Incoming::Error(description) => {
                    self.foreign.error_frames += 1;
                    return Err(BusError::ErrorFrame { interface: self.interface.clone(), description });
                }
            }
        }
    }

    async fn recover(&mut self) -> Result<(), BusError> {
        let mut fresh = Self::open(&self.interface)?;
        fresh.pass_extended = std::mem::take(&mut self.pass_extended);
        let foreign = self.foreign;
        *self = fresh;
        self.foreign = ForeignCounts { reopens: foreign.reopens + 1, ..foreign };
        Ok(())
    }

    fn foreign(&self) -> ForeignCounts {
        self.foreign
    }

    fn interface(&self) -> &str {
        &self.interface
    }
}

/// What one received SocketCAN frame is to this project.
#[derive(Debug, PartialEq)]
enum Incoming {
    /// A classic data frame, standard or extended (J1939, a vendor's sensors).
    Frame(CanFrame),
    /// A remote request.
    Remote,
    /// An error frame, decoded.
    Error(String),
}

fn classify(frame: socketcan::CanFrame) -> Incoming {
    match frame {
        socketcan::CanFrame::Data(d) => match d.id() {
            // a standard ID is at most 0x7FF and a classic frame at most 8 bytes, so this holds
            Id::Standard(id) => {
                CanFrame::new(u32::from(id.as_raw()), d.data()).map_or(Incoming::Remote, Incoming::Frame)
            }
            Id::Extended(id) => CanFrame::new_extended(id.as_raw(), d.data()).map_or(Incoming::Remote, Incoming::Frame),
        },
        socketcan::CanFrame::Remote(_) => Incoming::Remote,
        socketcan::CanFrame::Error(e) => Incoming::Error(e.into_error().to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foreign_frames_are_told_apart_from_ours() {
        let ours = socketcan::CanFrame::new(StandardId::new(0x101).unwrap(), &[1, 2, 3]).unwrap();
        assert_eq!(classify(ours), Incoming::Frame(CanFrame::new(0x101, &[1, 2, 3]).unwrap()));
        let j1939 = socketcan::CanFrame::new(ExtendedId::new(0x18FEF100).unwrap(), &[0; 8]).unwrap();
        assert_eq!(classify(j1939), Incoming::Frame(CanFrame::new_extended(0x18FEF100, &[0; 8]).unwrap()));
        let rtr = socketcan::CanFrame::new_remote(StandardId::new(0x101).unwrap(), 2).unwrap();
        assert_eq!(classify(rtr), Incoming::Remote);
        let err = socketcan::CanFrame::Error(socketcan::CanErrorFrame::new_error(0x40, &[0; 8]).unwrap());
        assert!(matches!(classify(err), Incoming::Error(_)));
    }

    #[tokio::test]
    async fn a_missing_interface_is_a_clear_error() {
        let e = SocketCan::open("nosuchcan9").unwrap_err().to_string();
        assert!(e.contains("nosuchcan9"), "{e}");
    }
}
