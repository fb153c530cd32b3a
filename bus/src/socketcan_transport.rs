//! SocketCAN through the socketcan crate's tokio socket: any interface (`vcan0`, `can0`), error
//! frames enabled so that bus-off and error-passive states reach the logs and `Status`.

use ehps_protocol::CanFrame;
use socketcan::tokio::CanSocket;
use socketcan::{EmbeddedFrame, Id, SocketOptions, StandardId};

use crate::{BusError, Transport};

/// A SocketCAN socket on one interface.
#[derive(Debug)]
pub struct SocketCan {
    interface: String,
    socket: CanSocket,
}

impl SocketCan {
    /// Opens `interface` and subscribes to its error frames.
    pub fn open(interface: &str) -> Result<Self, BusError> {
        let open_error = |source| BusError::Open { interface: interface.to_string(), source };
        let socket = CanSocket::open(interface).map_err(open_error)?;
        socket.set_error_filter_accept_all().map_err(open_error)?;
        Ok(Self { interface: interface.to_string(), socket })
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
        let id = StandardId::new(frame.id())
            .ok_or(BusError::Unsupported { interface: self.interface.clone(), what: "extended id" })?;
        let out = socketcan::CanFrame::new(Id::Standard(id), frame.data())
            .ok_or(BusError::Unsupported { interface: self.interface.clone(), what: "frame" })?;
        self.socket.write_frame(out).await.map_err(|e| self.io(e))
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        let frame = self.socket.read_frame().await.map_err(|e| self.io(e))?;
        match frame {
            socketcan::CanFrame::Data(d) => match d.id() {
                Id::Standard(id) => CanFrame::new(u32::from(id.as_raw()), d.data())
                    .map_err(|_| BusError::Unsupported { interface: self.interface.clone(), what: "frame" }),
                Id::Extended(_) => {
                    Err(BusError::Unsupported { interface: self.interface.clone(), what: "extended frame" })
                }
            },
            socketcan::CanFrame::Remote(_) => {
                Err(BusError::Unsupported { interface: self.interface.clone(), what: "remote frame" })
            }
            socketcan::CanFrame::Error(e) => {
                Err(BusError::ErrorFrame { interface: self.interface.clone(), description: e.into_error().to_string() })
            }
        }
    }

    async fn recover(&mut self) -> Result<(), BusError> {
        let fresh = Self::open(&self.interface)?;
        *self = fresh;
        Ok(())
    }

    fn interface(&self) -> &str {
        &self.interface
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_missing_interface_is_a_clear_error() {
        let e = SocketCan::open("nosuchcan9").unwrap_err().to_string();
        assert!(e.contains("nosuchcan9"), "{e}");
    }
}
