//! The bus crate's one error type.

/// What the bus can report.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The interface could not be opened (missing, down, no permission); the text says which.
    #[error("cannot open CAN interface {interface}: {source} ({})", open_hint(interface, source))]
    Open {
        /// Interface name.
        interface: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The transmit queue is full (ENOBUFS): the bus is saturated or the controller is off the bus.
    #[error("transmit buffer full on {interface}")]
    BufferFull {
        /// Interface name.
        interface: String,
    },
    /// The controller reported an error frame (bus-off, error passive, lost arbitration, …).
    #[error("error frame on {interface}: {description}")]
    ErrorFrame {
        /// Interface name.
        interface: String,
        /// The kernel's error class, decoded.
        description: String,
    },
    /// Reading or writing the socket failed otherwise.
    #[error("CAN I/O on {interface}: {source}")]
    Io {
        /// Interface name.
        interface: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A frame that cannot be carried (remote or CAN FD received, or an identifier out of range to send).
    #[error("unsupported frame on {interface}: {what}")]
    Unsupported {
        /// Interface name.
        interface: String,
        /// What kind of frame.
        what: &'static str,
    },
    /// The in-process bus overran this endpoint's queue: `lost` frames were dropped for it.
    #[error("in-process bus: {lost} frames lost by a slow receiver")]
    Lagged {
        /// Frames dropped.
        lost: u64,
    },
    /// Every other endpoint of the in-process bus is gone.
    #[error("in-process bus closed")]
    Closed,
    /// Writing the candump recording failed.
    #[error("recording to {path}: {source}")]
    Record {
        /// The log file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
}

impl BusError {
    /// True for trouble that passes (buffer full, error frames, a lagging receiver, a socket
    /// error that a reopen may fix); false for the end of the bus.
    pub fn is_transient(&self) -> bool {
        !matches!(self, BusError::Closed | BusError::Record { .. })
    }

    /// True only for a failing socket, which a reopen may fix. An error frame reports the bus's
    /// state (the socket is fine: reopening it would only drop the frames queued), a full queue
    /// wants time, a lagging in-process receiver has already lost what it lost.
    pub fn needs_reopen(&self) -> bool {
        matches!(self, BusError::Io { .. })
    }
}

/// What to try for an interface that would not open: a missing one is created (or the name is
/// wrong), one that exists is brought up, or the user lacks the right to open it.
fn open_hint(interface: &str, source: &std::io::Error) -> String {
    // Linux's IFNAMSIZ is 16 with the terminating zero
    if interface.is_empty() || interface.len() > 15 {
        return format!(
            "`{interface}` cannot be an interface name (1 to 15 characters, as `can0` or `vcan0`; \
             `ip link show` lists them)"
        );
    }
    match source.raw_os_error() {
        // EAFNOSUPPORT: the kernel has no SocketCAN (module `can`), whatever the interface
        Some(97) => "this kernel has no SocketCAN support: load it (`modprobe can can_raw`, and `vcan` for a \
                     virtual bus), or run on a kernel that has it (the project's VM harness, tests/vm/)"
            .to_string(),
        // ENODEV: no interface of that name, or (binding a CAN socket) one that is not CAN
        Some(19) if std::path::Path::new("/sys/class/net").join(interface).exists() => format!(
            "`{interface}` is a network interface but not a CAN one: `ip -details link show` names the \
             CAN ones (`can0`, `vcan0`)"
        ),
        Some(19) => format!(
            "no interface of that name: check `ip link show`; a virtual one is made with \
             `ip link add dev {interface} type vcan && ip link set {interface} up` (module vcan; if that \
             says `Unknown device type`, this kernel has no vcan)"
        ),
        // EACCES, EPERM
        Some(13) | Some(1) => "not permitted: run with CAP_NET_RAW (or as root)".to_string(),
        _ => format!("is it up? `ip link set {interface} up`"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_open_error_says_what_to_try() {
        let open =
            |errno| BusError::Open { interface: "nosuchcan9".into(), source: std::io::Error::from_raw_os_error(errno) };
        let missing = open(19).to_string();
        assert!(missing.contains("ip link add dev nosuchcan9 type vcan"), "{missing}");
        assert!(open(1).to_string().contains("CAP_NET_RAW"));
        assert!(open(100).to_string().contains("ip link set nosuchcan9 up"));
        assert!(open(97).to_string().contains("no SocketCAN support"), "the kernel of this machine");
        assert!(open(19).to_string().contains("no interface of that name"), "no such interface anywhere");
        let lo = BusError::Open { interface: "lo".into(), source: std::io::Error::from_raw_os_error(19) };
        assert!(lo.to_string().contains("not a CAN one"), "{lo}");
        let fifteen =
            BusError::Open { interface: "fifteen-chars-a".into(), source: std::io::Error::from_raw_os_error(19) };
        assert!(fifteen.to_string().contains("no interface of that name"), "{fifteen}");
        for name in ["", "sixteen-chars-ab"] {
            let e = BusError::Open { interface: name.into(), source: std::io::Error::from_raw_os_error(19) };
            assert!(e.to_string().contains("cannot be an interface name"), "{e}");
        }
    }
}
