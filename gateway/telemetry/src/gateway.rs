//! The gateway loop: every frame on the bus into telemetry samples, through a bounded queue, to
//! publishers with `CongestionControl::Drop`, batched by Zenoh (not `express`: one frame per
//! write capped a router's throughput near 10 000 frames/s here, batched it carries 50 000 without
//! loss, at the same latency within the benchmark's spread). The bus side never waits for Zenoh: when the
//! queue is full a sample is dropped and counted (and the count is published in `bus`).
//!
//! What it does: declare the liveliness token `alive/gateway` and one publisher per [`Key`]
//! (`application/json`, `text/plain` for `raw`); read the bus and translate with
//! [`Telemetry`]; serialise each typed payload ([`crate::schema`]) beside the reader, so that the
//! publishing task only puts.
//!
//! Each sample carries its per-key sequence number as attachment ([`sequence_attachment`]); the
//! gateway keeps the recent past of each key ([`crate::history`]) and answers `get` on
//! `ehps/<rig>/history/**` from it.
//!
//! What it does not do: send on the bus, subscribe to anything, or retry a dropped sample.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime};

use ehps_bus::Transport;
use tokio::sync::mpsc;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;

use crate::history::{History, HistoryConfig};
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
    /// How much of the recent past `ehps/<rig>/history/**` answers with.
    pub history: HistoryConfig,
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
    let zerr = |e: zenoh::Error| GatewayError::Zenoh(crate::zenoh_words(e));
    let _alive =
        session.liveliness().declare_token(format!("ehps/{}/alive/gateway", config.rig)).await.map_err(zerr)?;
    let mut publishers = Vec::new();
    for key in Key::ALL {
        let encoding = if key == Key::Raw { Encoding::TEXT_PLAIN } else { Encoding::APPLICATION_JSON };
        let p = session
            .declare_publisher(format!("ehps/{}/{}", config.rig, key.suffix()))
            .encoding(encoding)
            .congestion_control(CongestionControl::Drop)
            .express(false)
            .await
            .map_err(zerr)?;
        publishers.push(p);
    }
    let history = Arc::new(Mutex::new(History::<Arc<[u8]>>::new(config.history)));
    let queryable = session.declare_queryable(format!("ehps/{}/history/**", config.rig)).await.map_err(zerr)?;
    let answering = answer_history(queryable, history.clone(), config.rig.clone());
    let (tx, mut rx) = mpsc::channel::<(Key, u64, String)>(config.queue_capacity.max(1));
    let publish_counters = counters.clone();
    let publishing = async move {
        while let Some((key, seq, text)) = rx.recv().await {
            let p = &publishers[key.index()];
            let kept: Arc<[u8]> = Arc::from(text.as_bytes());
            match p.put(text).attachment(sequence_attachment(seq).to_vec()).await {
                Ok(()) => {
                    publish_counters.published.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => tracing::warn!("zenoh put: {}", crate::zenoh_words(e)),
            }
            if let Ok(mut h) = history.lock() {
                h.push(key, unix_now_s(), seq, kept);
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
    let history_task = tokio::spawn(answering);
    let result = reading.await;
    drop(tx);
    let _ = publisher_task.await;
    history_task.abort();
    result
}

/// Zenoh's `_time` selector parsed and resolved against now; `Err` with what to tell the asker.
/// zenoh-util's parser panics on some malformed input (`now(-s)`, a negative duration), which a
/// remote query must not be able to do to the gateway: the panic is caught here.
fn time_range(text: &str) -> Result<zenoh_util::time_range::TimeRange<SystemTime>, String> {
    use std::str::FromStr;
    // zenoh's parser takes `now(-NaNs)` and `now(-infs)` and the range then holds every sample:
    // a duration that is no number is the asker's mistake, answered as one
    let lower = text.to_ascii_lowercase();
    if lower.contains("nan") || lower.contains("inf") {
        return Err(format!("_time={text}: a duration must be a number of units (e.g. _time=[now(-5s)..])"));
    }
    let parsed = std::panic::catch_unwind(|| {
        zenoh_util::time_range::TimeRange::from_str(text).map(zenoh_util::time_range::TimeRange::resolve)
    });
    match parsed {
        Ok(Ok(range)) => Ok(range),
        // in words: zenoh's error text ends in its source's path on the machine that built the
        // gateway, which the remote asker has no use for
        Ok(Err(e)) => Err(format!("_time={text}: {} (e.g. _time=[now(-5s)..])", crate::zenoh_words(e))),
        Err(_) => Err(format!("_time={text}: not a time range (e.g. _time=[now(-5s)..])")),
    }
}

/// History queries answered at once; one more is told the gateway is busy. Why: each query's
/// replies go out on a blocking thread that waits on its asker, and an asker that does not read
/// held its thread and a few MB of Zenoh's buffers: 200 unread queries took the gateway from
/// 21 MB and 9 threads to 852 MB and 210, and kept the demo from ending until they went away.
const MAX_HISTORY_SENDERS: usize = 4;

/// Answers each `get` on `ehps/<rig>/history/...` ([`crate::history`]): for each key whose
/// numbered history keys `…/history/<key>/<seq>` the selector covers, every kept sample in its
/// `_time` range (all without one) whose numbered key it covers, oldest first; for a key the
/// selector names exactly (`…/history/<key>`), the latest sample in range on that key. The
/// replies go out from a blocking thread: a reply waits while the asker's link is congested, and
/// that must hold up neither the publishers nor the next query.
async fn answer_history(
    queryable: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>,
    history: Arc<Mutex<History<Arc<[u8]>>>>,
    rig: String,
) {
    use zenoh::key_expr::KeyExpr;
    let names: Vec<(Key, String, Option<KeyExpr<'static>>, Option<KeyExpr<'static>>)> = Key::ALL
        .into_iter()
        .map(|key| {
            let plain = format!("ehps/{rig}/history/{}", key.suffix());
            let numbered = KeyExpr::try_from(format!("{plain}/*")).ok();
            (key, plain.clone(), KeyExpr::try_from(plain).ok(), numbered)
        })
        .collect();
    let senders = Arc::new(tokio::sync::Semaphore::new(MAX_HISTORY_SENDERS));
    while let Ok(query) = queryable.recv_async().await {
        let Ok(permit) = senders.clone().try_acquire_owned() else {
            let busy = format!("busy: {MAX_HISTORY_SENDERS} history queries are being answered; ask again shortly");
            let _ = query.reply_err(busy).await;
            continue;
        };
        let range = match query.parameters().get("_time").map(time_range) {
            None => None,
            Some(Ok(r)) => Some(r),
            Some(Err(message)) => {
                let _ = query.reply_err(message).await;
                continue;
            }
        };
        let in_range = |t_s: f64| {
            let at = SystemTime::UNIX_EPOCH + Duration::from_secs_f64(t_s.max(0.0));
            range.as_ref().is_none_or(|r| r.contains(at))
        };
        let mut replies = Vec::new();
        if let Ok(h) = history.lock() {
            for (key, plain, exact, numbered) in &names {
                let covers = |k: &Option<KeyExpr<'static>>| k.as_ref().is_some_and(|k| query.key_expr().intersects(k));
                if covers(numbered) {
                    for k in h.select(*key, in_range) {
                        let on = format!("{plain}/{}", k.seq);
                        if KeyExpr::try_from(on.as_str()).is_ok_and(|ke| query.key_expr().intersects(&ke)) {
                            replies.push((*key, on, k));
                        }
                    }
                } else if covers(exact) {
                    if let Some(k) = h.latest(*key, in_range) {
                        replies.push((*key, plain.clone(), k));
                    }
                }
            }
        }
        let sending = tokio::task::spawn_blocking(move || {
            use zenoh::Wait;
            let _permit = permit; // released once every reply is out
            for (key, on, kept) in replies {
                let encoding = if key == Key::Raw { Encoding::TEXT_PLAIN } else { Encoding::APPLICATION_JSON };
                let payload = kept.payload.to_vec();
                let reply =
                    query.reply(on, payload).encoding(encoding).attachment(sequence_attachment(kept.seq).to_vec());
                if let Err(e) = reply.wait() {
                    tracing::debug!("history reply: {e}");
                }
            }
        });
        drop(sending);
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_malformed_time_range_is_an_error_not_a_panic() {
        for bad in [
            "[now(-s)..]",
            "[2026-01-01T00:00:00Z;-1s]",
            "[now(-5x)..]",
            "yesterday",
            "[now(-NaNs)..]",
            "[now(-infs)..]",
            "[now(-INFs)..now()]",
        ] {
            assert!(super::time_range(bad).is_err(), "{bad}");
        }
        assert!(super::time_range("[now(-5s)..]").is_ok());
        let e = super::time_range("now").expect_err("not a range");
        assert!(!e.contains(".rs:") && !e.contains("/.cargo/"), "no build path in a reply: {e}");
    }
}
