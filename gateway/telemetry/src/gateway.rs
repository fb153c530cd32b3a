//! The gateway loop: every frame on the bus into telemetry samples, through a bounded queue, to
//! express publishers with `CongestionControl::Drop`. The bus side never waits for Zenoh: when the
//! queue is full a sample is dropped and counted (and the count is published in `bus`).
//!
//! What it does: declare the liveliness token `alive/gateway` and one publisher per [`Key`]
//! (`application/json`, `text/plain` for `raw`); read the bus and translate with
//! [`Telemetry`]; serialise each typed payload ([`crate::schema`]) beside the reader, so that the
//! publishing task only puts.
//!
//! What it does not do: send on the bus, subscribe to anything, or retry a dropped sample.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use ehps_bus::Transport;
use tokio::sync::mpsc;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;

use crate::telemetry::{Key, Telemetry, TelemetryConfig};
use crate::GatewayError;

/// Settings of a gateway run.
#[derive(Debug, Clone)]
pub struct GatewayConfig {
    /// Rig name: keys are `ehps/<rig>/...`.
    pub rig: String,
    /// Frame translation (IDs, bitrate, decimation).
    pub telemetry: TelemetryConfig,
    /// Samples the queue between the bus reader and the publishers holds.
    pub queue_capacity: usize,
}

/// Counters shared with whoever watches the gateway (the demo's progress line, tests).
#[derive(Debug, Default)]
pub struct GatewayCounters {
    /// Frames read from the bus.
    pub frames: AtomicU64,
    /// Samples published.
    pub published: AtomicU64,
    /// Samples dropped because the queue was full.
    pub queue_drops: AtomicU64,
}

/// The sample's sequence number as its attachment carries it: 8 bytes, little-endian, counted per
/// key from 0 at the gateway's start. A subscriber that sees a gap lost samples (in the gateway's
/// queue, or to Zenoh's drop congestion control, which counts nothing itself).
pub fn sequence_attachment(seq: u64) -> [u8; 8] {
    seq.to_le_bytes()
}

/// Reads a sequence number back from a sample's attachment bytes (see [`sequence_attachment`]).
pub fn sequence_of(attachment: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(attachment.try_into().ok()?))
}

/// Checks a rig name.
pub fn validate_rig(rig: &str) -> Result<(), GatewayError> {
    let ok = !rig.is_empty() && rig.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(GatewayError::BadRig(rig.to_string()))
    }
}

fn unix_now_s() -> f64 {
    SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// Runs the gateway until `stop` completes or the bus fails for good.
pub async fn run_gateway<T: Transport>(
    mut transport: T,
    session: &zenoh::Session,
    config: GatewayConfig,
    counters: Arc<GatewayCounters>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<(), GatewayError> {
    validate_rig(&config.rig)?;
    let zerr = |e: zenoh::Error| GatewayError::Zenoh(e.to_string());
    let _alive =
        session.liveliness().declare_token(format!("ehps/{}/alive/gateway", config.rig)).await.map_err(zerr)?;
    let mut publishers = Vec::new();
    for key in Key::ALL {
        let encoding = if key == Key::Raw { Encoding::TEXT_PLAIN } else { Encoding::APPLICATION_JSON };
        let p = session
            .declare_publisher(format!("ehps/{}/{}", config.rig, key.suffix()))
            .encoding(encoding)
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .await
            .map_err(zerr)?;
        publishers.push(p);
    }
    let (tx, mut rx) = mpsc::channel::<(Key, u64, String)>(config.queue_capacity.max(1));
    let publish_counters = counters.clone();
    let publishing = async move {
        while let Some((key, seq, text)) = rx.recv().await {
            let p = &publishers[key.index()];
            match p.put(text).attachment(sequence_attachment(seq).to_vec()).await {
                Ok(()) => {
                    publish_counters.published.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => tracing::warn!("zenoh put: {e}"),
            }
        }
    };
    let mut telemetry = Telemetry::new(config.telemetry.clone());
    // numbered before the queue, so that a sample the queue drops is a gap too
    let mut next_seq = [0u64; Key::COUNT];
    let start = tokio::time::Instant::now();
    let reading = async {
        let mut samples = Vec::with_capacity(8);
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        tokio::pin!(stop);
        loop {
            tokio::select! {
                biased;
                () = &mut stop => break Ok(()),
                frame = transport.recv() => match frame {
                    Ok(frame) => {
                        counters.frames.fetch_add(1, Ordering::Relaxed);
                        telemetry.on_frame(start.elapsed().as_micros() as u64, unix_now_s(), &frame, &mut samples);
                    }
                    Err(e) if e.is_transient() => {
                        tracing::warn!("{}: {e}", transport.interface());
                        tokio::time::sleep(Duration::from_millis(10)).await;
                        if let Err(e) = transport.recover().await {
                            tracing::warn!("{}: {e}", transport.interface());
                        }
                    }
                    Err(e) => break Err(GatewayError::Bus(e)),
                },
                _ = tick.tick() => {
                    let drops = counters.queue_drops.load(Ordering::Relaxed);
                    telemetry.statistics(start.elapsed().as_micros() as u64, unix_now_s(), drops, &mut samples);
                }
            }
            // Serialised here, on the reader's side: the publisher is the throughput's bottleneck
            // (one task, one put at a time), and the two run on different threads of the runtime.
            for s in samples.drain(..) {
                let seq = &mut next_seq[s.key.index()];
                let numbered = (s.key, *seq, s.payload.to_text());
                *seq += 1;
                if tx.try_send(numbered).is_err() {
                    counters.queue_drops.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    };
    let publisher_task = tokio::spawn(publishing);
    let result = reading.await;
    drop(tx);
    let _ = publisher_task.await;
    result
}
