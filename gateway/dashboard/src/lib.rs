//! The live browser dashboard of ehps-hil: a Zenoh subscriber on `ehps/*/**` (every rig) that
//! serves one page with live plots of each rig's telemetry.
//!
//! What it does: subscribe to every rig's keys and to the gateways' liveliness tokens
//! (`ehps/<rig>/alive/gateway`); keep per rig the latest values, the nodes' states and faults and
//! the samples lost per key (the gaps in the sequence numbers of the samples' attachments), in the
//! sans-IO [`model::Hub`]; push each rig's updates to the pages at most 30 times a second over
//! Server-Sent Events (`/events`; the latest value of each series and its minimum and maximum
//! since the previous update); and serve the page (`/`), whose HTML, JavaScript and CSS are
//! embedded in the binary, with plots drawn on `<canvas>` by its own script: x and x_ref, the
//! tracking error, p1 and p2, the pump speed, the bus load over the last 10 s, the nodes' states,
//! the loss rate, and a rig selector. `/api/state` gives the same as JSON, for scripts.
//!
//! What it does not do: send anything over Zenoh or to the bus (it is read-only, like the
//! telemetry), record or replay, authenticate the page's readers (bind it to 127.0.0.1, the
//! default, or put it behind a proxy that does), or fetch anything from outside (no CDN, no
//! external fonts). Its connections are bounded in number and closed when idle
//! ([`ConnectionLimits`]), so an unauthenticated client cannot hold the memory or keep the
//! program running.

mod guard;
pub mod model;

pub use guard::ConnectionLimits;

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, SystemTime};

use axum::extract::State;
use axum::http::header;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::IntoResponse;
use axum::routing::get;
use axum::Router;
use futures_util::stream::{self, Stream, StreamExt};
use model::{Hub, Message};
use tokio::sync::{broadcast, watch};
use zenoh::sample::{Sample, SampleKind};

/// What can go wrong with the dashboard.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// The HTTP address could not be bound (taken by another program, or not this machine's).
    #[error("cannot serve the dashboard on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// A Zenoh subscriber (the telemetry's or the liveliness tokens') could not be declared.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The HTTP server failed while serving.
    #[error("serving the dashboard: {0}")]
    Serve(std::io::Error),
}

/// The page, its script and its style, embedded.
const INDEX_HTML: &str = include_str!("../assets/index.html");
const APP_JS: &str = include_str!("../assets/app.js");
const STYLE_CSS: &str = include_str!("../assets/style.css");

/// Messages a page may fall behind by before it misses some (it then skips to the newest).
const CHANNEL_CAPACITY: usize = 1024;

/// How often pending updates are flushed when no sample brings them out.
const FLUSH_INTERVAL: Duration = Duration::from_millis(10);

/// How long the server waits, once stopping, for its connections to end by themselves. Why:
/// axum's graceful shutdown waits for every one, and a client that never finishes its request
/// (`GET /ap` and no more) or never reads its event stream kept `gateway demo` and `gateway
/// dashboard` running for as long as it stayed (Ctrl-C twice did nothing). Past this, the
/// connections are left to the runtime, which drops them as the program ends.
pub const SHUTDOWN_GRACE: Duration = Duration::from_secs(1);

fn unix_now_s() -> f64 {
    SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// The hub and the channel its messages go out on, shared by the Zenoh callbacks, the flusher
/// and the page handlers.
struct Shared {
    hub: Mutex<Hub>,
    tx: broadcast::Sender<Arc<str>>,
}

impl Shared {
    fn with_hub<R>(&self, f: impl FnOnce(&mut Hub) -> R) -> R {
        let mut hub = self.hub.lock().unwrap_or_else(PoisonError::into_inner);
        f(&mut hub)
    }

    fn send(&self, messages: Vec<Message>) {
        for m in messages {
            // no page connected is not an error
            let _ = self.tx.send(Arc::from(m.to_json()));
        }
    }

    fn on_sample(&self, sample: &Sample) {
        let seq = sample.attachment().and_then(|a| ehps_telemetry::sequence_of(&a.to_bytes()));
        let payload = sample.payload().to_bytes();
        let key = sample.key_expr().as_str();
        let now = unix_now_s();
        let messages = self.with_hub(|hub| hub.on_sample(key, &payload, seq, now));
        self.send(messages);
    }

    fn on_liveliness(&self, sample: &Sample) {
        let alive = sample.kind() == SampleKind::Put;
        let messages = self.with_hub(|hub| hub.on_liveliness(sample.key_expr().as_str(), alive));
        self.send(messages);
    }
}

#[derive(Clone)]
struct AppState {
    shared: Arc<Shared>,
    stopping: watch::Receiver<bool>,
    keep_alive: Duration,
    event_slots: Arc<tokio::sync::Semaphore>,
}

/// The event stream's keep-alive comment: every 5 s, or often enough that a stream without
/// data still writes three times within the connections' idle timeout (which would close it).
fn keep_alive_interval(limits: &ConnectionLimits) -> Duration {
    Duration::from_secs(5).min(limits.write_idle_timeout / 3)
}

/// The dashboard: its HTTP listener, bound; [`Dashboard::serve`] runs it.
#[derive(Debug)]
pub struct Dashboard {
    listener: tokio::net::TcpListener,
    addr: SocketAddr,
    limits: ConnectionLimits,
}

impl Dashboard {
    /// Binds the HTTP listener on `addr` now (so a port taken fails here, before anything runs).
    pub async fn bind(addr: SocketAddr) -> Result<Dashboard, DashboardError> {
        let bind = |source| DashboardError::Bind { addr, source };
        let listener = tokio::net::TcpListener::bind(addr).await.map_err(bind)?;
        let addr = listener.local_addr().map_err(bind)?;
        Ok(Dashboard { listener, addr, limits: ConnectionLimits::default() })
    }

    /// The same dashboard with other bounds on its connections (the defaults suit a lab), taken
    /// into their ranges ([`ConnectionLimits::clamped`]).
    pub fn with_limits(self, limits: ConnectionLimits) -> Self {
        Self { limits: limits.clamped(), ..self }
    }

    /// The address bound (with the port the system chose for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The page's address, `http://127.0.0.1:8080/` (an unspecified address such as 0.0.0.0
    /// shows as 127.0.0.1, where a browser on this machine reaches it).
    pub fn url(&self) -> String {
        let mut addr = self.addr;
        if addr.ip().is_unspecified() {
            addr.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
        }
        format!("http://{addr}/")
    }

    /// Subscribes on `session` to every rig's telemetry and serves the page until `stop`
    /// completes; then the pages' event streams end and the server stops.
    pub async fn serve(
        self,
        session: zenoh::Session,
        stop: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> Result<(), DashboardError> {
        let zerr = |e: zenoh::Error| DashboardError::Zenoh(ehps_telemetry::zenoh_words(e));
        let (tx, _) = broadcast::channel(CHANNEL_CAPACITY);
        let shared = Arc::new(Shared { hub: Mutex::new(Hub::default()), tx });
        let on_sample = shared.clone();
        let subscriber = session
            .declare_subscriber("ehps/*/**")
            .callback(move |sample| on_sample.on_sample(&sample))
            .await
            .map_err(zerr)?;
        let on_token = shared.clone();
        let tokens = session
            .liveliness()
            .declare_subscriber("ehps/*/alive/gateway")
            .history(true)
            .callback(move |sample| on_token.on_liveliness(&sample))
            .await
            .map_err(zerr)?;

        let (stop_tx, stopping) = watch::channel(false);
        let flusher = {
            let shared = shared.clone();
            let mut stopping = stopping.clone();
            tokio::spawn(async move {
                let mut tick = tokio::time::interval(FLUSH_INTERVAL);
                tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                loop {
                    tokio::select! {
                        _ = tick.tick() => {
                            let now = unix_now_s();
                            let messages = shared.with_hub(|hub| hub.poll(now));
                            shared.send(messages);
                        }
                        _ = stopping.wait_for(|s| *s) => break,
                    }
                }
            })
        };

        let app = Router::new()
            .route("/", get(|| async { ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], INDEX_HTML) }))
            .route("/app.js", get(|| async { ([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], APP_JS) }))
            .route("/style.css", get(|| async { ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], STYLE_CSS) }))
            .route("/events", get(events))
            .route("/api/state", get(state))
            .with_state(AppState {
                shared,
                stopping,
                keep_alive: keep_alive_interval(&self.limits),
                event_slots: Arc::new(tokio::sync::Semaphore::new(self.limits.max_event_streams)),
            });
        tracing::info!("dashboard on {}", self.url());
        let mut stopped = stop_tx.subscribe();
        let listener = guard::GuardedListener::new(self.listener, self.limits);
        let server = axum::serve(listener, app).with_graceful_shutdown(async move {
            stop.await;
            let _ = stop_tx.send(true);
        });
        let result = tokio::select! {
            result = server => result.map_err(DashboardError::Serve),
            _ = async {
                let _ = stopped.wait_for(|s| *s).await;
                tokio::time::sleep(SHUTDOWN_GRACE).await;
            } => {
                tracing::debug!("dashboard: connections still open {SHUTDOWN_GRACE:?} after the stop, left behind");
                Ok(())
            }
        };
        let _ = flusher.await;
        let _ = subscriber.undeclare().await;
        let _ = tokens.undeclare().await;
        result
    }
}

/// `/events`: the snapshot, then every message, until the dashboard stops; 503 when
/// [`ConnectionLimits::max_event_streams`] are open.
async fn events(State(app): State<AppState>) -> axum::response::Response {
    let Ok(slot) = app.event_slots.clone().try_acquire_owned() else {
        let busy = "busy: every event stream slot is taken; ask again shortly";
        // closed, so that a refused page's retries do not each keep a connection slot
        let headers = [(header::CONNECTION, "close"), (header::RETRY_AFTER, "5")];
        return (axum::http::StatusCode::SERVICE_UNAVAILABLE, headers, busy).into_response();
    };
    event_stream(app, slot).into_response()
}

/// The stream of `/events`, holding its slot until it ends.
fn event_stream(
    app: AppState,
    slot: tokio::sync::OwnedSemaphorePermit,
) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    // subscribe before the snapshot, so that nothing falls between them
    let rx = app.shared.tx.subscribe();
    let snapshot: Vec<Arc<str>> =
        app.shared.with_hub(|hub| hub.snapshot(unix_now_s())).into_iter().map(|m| Arc::from(m.to_json())).collect();
    let live = stream::unfold(rx, |mut rx| async move {
        loop {
            match rx.recv().await {
                Ok(text) => return Some((text, rx)),
                Err(broadcast::error::RecvError::Lagged(n)) => tracing::debug!("a page fell {n} messages behind"),
                Err(broadcast::error::RecvError::Closed) => return None,
            }
        }
    });
    let mut stopping = app.stopping.clone();
    let stopped = async move {
        let _ = stopping.wait_for(|s| *s).await;
    };
    let stream = stream::iter(snapshot).chain(live).take_until(Box::pin(stopped)).map(move |text| {
        // the slot goes back when the stream is dropped: its end, or the page gone
        let _held = &slot;
        Ok(Event::default().data(&*text))
    });
    Sse::new(stream).keep_alive(KeepAlive::new().interval(app.keep_alive))
}

/// `/api/state`: the snapshot as one JSON array (the rig list, then one update per rig).
async fn state(State(app): State<AppState>) -> impl IntoResponse {
    let messages = app.shared.with_hub(|hub| hub.snapshot(unix_now_s()));
    let json = serde_json::to_string(&messages).unwrap_or_else(|_| "[]".into());
    ([(header::CONTENT_TYPE, "application/json")], json)
}
