//! The dashboard served for real on 127.0.0.1: a Zenoh publisher (peer, scouting off, loopback)
//! feeds it, and plain HTTP reads the page, the state and the event stream; a port taken fails at
//! bind; `stop` ends the server even with an event stream open.

#![allow(clippy::unwrap_used)]

use std::io::{Read, Write};
use std::time::Duration;

use ehps_dashboard::{Dashboard, DashboardError};
use ehps_telemetry::zconfig;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// `GET path` over HTTP/1.1, reading until the server closes or `limit` bytes came.
fn get(addr: std::net::SocketAddr, path: &str, limit: usize) -> String {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    while out.len() < limit {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => out.extend_from_slice(&buf[..n]),
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// A publisher and a viewer session, loopback only, the viewer connected to the publisher; and a
/// dashboard bound on a port of the system's choice.
async fn sessions_and_a_dashboard() -> (zenoh::Session, zenoh::Session, Dashboard) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let publisher = zenoh::open(zconfig::loopback(std::slice::from_ref(&endpoint), &[]).unwrap()).await.unwrap();
    let viewer = zenoh::open(zconfig::loopback(&[], &[endpoint]).unwrap()).await.unwrap();
    let dashboard = Dashboard::bind("127.0.0.1:0".parse().unwrap()).await.unwrap();
    (publisher, viewer, dashboard)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serves_the_page_the_state_and_the_events() {
    let (publisher, viewer, dashboard) = sessions_and_a_dashboard().await;
    let addr = dashboard.local_addr();
    assert_eq!(dashboard.url(), format!("http://127.0.0.1:{}/", addr.port()));
    let taken = Dashboard::bind(addr).await;
    assert!(matches!(taken, Err(DashboardError::Bind { .. })), "{taken:?}");

    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(dashboard.serve(viewer.clone(), async move {
        let _ = stop_rx.await;
    }));

    let _token = publisher.liveliness().declare_token("ehps/t1/alive/gateway").await.unwrap();
    let sensors = r#"{"t_s":5.0,"counter":1,"x_m":0.2468,"p1_pa":3000000.0,"p2_pa":1000000.0,"lost_frames":0}"#;
    // until the viewer's subscription has reached the publisher: the sample shows in the state
    // (the same sequence number each time: a repeat is not a loss)
    let mut state = String::new();
    for _ in 0..100 {
        publisher.put("ehps/t1/sensors", sensors).attachment(0u64.to_le_bytes().to_vec()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        state = tokio::task::spawn_blocking(move || get(addr, "/api/state", 1 << 20)).await.unwrap();
        if state.contains(r#""received":"#) && !state.contains(r#""received":0"#) {
            break;
        }
    }
    let received_before = received_of(&state);
    // then 1, 2, 5, 6: 3 and 4 lost
    for seq in [1u64, 2, 5, 6] {
        publisher.put("ehps/t1/sensors", sensors).attachment(seq.to_le_bytes().to_vec()).await.unwrap();
    }
    for _ in 0..100 {
        tokio::time::sleep(Duration::from_millis(50)).await;
        state = tokio::task::spawn_blocking(move || get(addr, "/api/state", 1 << 20)).await.unwrap();
        if received_of(&state) >= received_before + 4 {
            break;
        }
    }
    assert!(state.contains("application/json"), "{state}");
    assert!(state.contains(r#""rig":"t1","alive":true"#), "{state}");
    assert!(state.contains(r#""x_m":{"t_s":5.0,"v":0.2468"#), "{state}");
    assert!(state.contains(r#""lost":2"#), "{state}");

    let page = tokio::task::spawn_blocking(move || get(addr, "/", 1 << 20)).await.unwrap();
    assert!(page.starts_with("HTTP/1.1 200") && page.contains("<canvas id=\"plot_position\">"), "{page}");
    let script = tokio::task::spawn_blocking(move || get(addr, "/app.js", 1 << 20)).await.unwrap();
    assert!(script.contains("text/javascript") && script.contains("new EventSource('/events')"));
    assert!(!page.contains("http://") && !page.contains("https://"), "nothing from outside");

    // an event stream stays open: it gets the snapshot, and stop ends it and the server
    let events = tokio::task::spawn_blocking(move || get(addr, "/events", 1 << 20));
    tokio::time::sleep(Duration::from_millis(500)).await;
    stop_tx.send(()).unwrap();
    let events = tokio::time::timeout(Duration::from_secs(10), events).await.unwrap().unwrap();
    assert!(events.contains("text/event-stream"), "{events}");
    assert!(events.contains(r#"data: {"type":"rigs""#) && events.contains(r#""snapshot":true"#), "{events}");
    tokio::time::timeout(Duration::from_secs(10), server).await.unwrap().unwrap().unwrap();
    viewer.close().await.unwrap();
    publisher.close().await.unwrap();
}

/// The first `"received":N` of the state's JSON.
fn received_of(state: &str) -> u64 {
    state
        .split(r#""received":"#)
        .nth(1)
        .and_then(|rest| rest.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0)
}

/// Defect: a client that never finished its request (`GET /ap` and no more) kept the server,
/// and with it `gateway demo` and `gateway dashboard`, running after the stop for as long as the
/// client stayed. The server now ends within its grace period whatever the client does.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_half_sent_request_does_not_hold_the_stop() {
    let (publisher, viewer, dashboard) = sessions_and_a_dashboard().await;
    let addr = dashboard.local_addr();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(dashboard.serve(viewer.clone(), async move {
        let _ = stop_rx.await;
    }));
    let mut half = std::net::TcpStream::connect(addr).unwrap();
    half.write_all(b"GET /ap").unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    stop_tx.send(()).unwrap();
    // the client stays connected throughout: before, the server waited for it
    let ended = tokio::time::timeout(ehps_dashboard::SHUTDOWN_GRACE + Duration::from_secs(10), server).await;
    assert!(ended.is_ok(), "the server did not end while a half-sent request stayed open");
    ended.unwrap().unwrap().unwrap();
    drop(half);
    viewer.close().await.unwrap();
    publisher.close().await.unwrap();
}

/// Reads until the server closes the connection (`Ok(0)` or a reset), or `limit` passes.
/// Returns whether it closed, and what came.
fn read_until_closed(s: &mut std::net::TcpStream, limit: Duration) -> (bool, String) {
    let end = std::time::Instant::now() + limit;
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let closed = loop {
        // over the whole call: an event stream's keep-alive comments end every single read
        let left = end.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            break false;
        }
        s.set_read_timeout(Some(left)).unwrap();
        match s.read(&mut buf) {
            Ok(0) => break true,
            Ok(n) => out.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => break false,
            Err(_) => break true,
        }
    };
    (closed, String::from_utf8_lossy(&out).into_owned())
}

/// Serves a dashboard with `limits` on 127.0.0.1, runs `checks` against its address on a
/// blocking thread (plain `std::net` clients), then stops it and closes the sessions.
async fn with_a_dashboard(
    limits: ehps_dashboard::ConnectionLimits,
    checks: impl FnOnce(std::net::SocketAddr) + Send + 'static,
) {
    let (publisher, viewer, dashboard) = sessions_and_a_dashboard().await;
    let dashboard = dashboard.with_limits(limits);
    let addr = dashboard.local_addr();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(dashboard.serve(viewer.clone(), async move {
        let _ = stop_rx.await;
    }));
    tokio::task::spawn_blocking(move || checks(addr)).await.unwrap();
    stop_tx.send(()).unwrap();
    server.await.unwrap().unwrap();
    viewer.close().await.unwrap();
    publisher.close().await.unwrap();
}

/// Defect: a request head that never ends held its connection, and its buffer, for as long as
/// the client liked (1000 such took the dashboard to 424 MB). Now a connection the server has
/// written nothing to for the idle timeout is closed; a request is still answered, and an event
/// stream without data stays open past the timeout on its keep-alive comments.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_connection_the_server_never_answers_is_closed_when_idle() {
    let idle = Duration::from_millis(600);
    let limits = ehps_dashboard::ConnectionLimits { write_idle_timeout: idle, ..Default::default() };
    with_a_dashboard(limits, move |addr| {
        // the deadline starts at the accept, after this
        let started = std::time::Instant::now();
        let mut half = std::net::TcpStream::connect(addr).unwrap();
        half.write_all(b"GET /ap").unwrap();
        let (closed, text) = read_until_closed(&mut half, Duration::from_secs(10));
        assert!(closed && text.is_empty(), "the half-sent request's connection stayed open: {text:?}");
        assert!(started.elapsed() >= idle, "closed before the idle timeout: {:?}", started.elapsed());
        assert!(get(addr, "/", 1 << 20).starts_with("HTTP/1.1 200"), "a whole request is answered");
        // answered, then idle on keep-alive: closed once the timeout has passed since the answer
        let mut kept = std::net::TcpStream::connect(addr).unwrap();
        write!(kept, "GET /api/state HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
        let (closed, text) = read_until_closed(&mut kept, Duration::from_secs(10));
        assert!(closed && text.starts_with("HTTP/1.1 200"), "the idle keep-alive connection: {text:?}");
        let mut events = std::net::TcpStream::connect(addr).unwrap();
        write!(events, "GET /events HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
        let (closed, text) = read_until_closed(&mut events, idle * 3);
        assert!(!closed && text.starts_with("HTTP/1.1 200"), "the event stream was closed: {text:?}");
    })
    .await;
}

/// At most `max_connections` are accepted at once: a third client of two slots, both held by
/// requests that never end, is not answered until one of them goes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_beyond_the_limit_wait_for_a_slot() {
    let limits = ehps_dashboard::ConnectionLimits {
        max_connections: 2,
        write_idle_timeout: Duration::from_secs(60),
        ..Default::default()
    };
    with_a_dashboard(limits, move |addr| {
        let held: Vec<std::net::TcpStream> = (0..2)
            .map(|_| {
                let mut s = std::net::TcpStream::connect(addr).unwrap();
                s.write_all(b"GET /ap").unwrap();
                s
            })
            .collect();
        std::thread::sleep(Duration::from_millis(200));
        let mut third = std::net::TcpStream::connect(addr).unwrap();
        write!(third, "GET /api/state HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
        let (closed, text) = read_until_closed(&mut third, Duration::from_millis(500));
        assert!(!closed && text.is_empty(), "answered beyond the limit: {text:?}");
        drop(held);
        let (closed, text) = read_until_closed(&mut third, Duration::from_secs(10));
        assert!(closed && text.starts_with("HTTP/1.1 200"), "not answered once a slot was free: {text:?}");
    })
    .await;
}

/// A slot held by a request that never ends comes back when the idle timeout closes it: with one
/// slot, a whole request behind it is answered after the timeout.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slot_held_by_an_idle_connection_comes_back_at_the_timeout() {
    let idle = Duration::from_millis(400);
    let limits =
        ehps_dashboard::ConnectionLimits { max_connections: 1, write_idle_timeout: idle, ..Default::default() };
    with_a_dashboard(limits, move |addr| {
        let started = std::time::Instant::now();
        let mut half = std::net::TcpStream::connect(addr).unwrap();
        half.write_all(b"GET /ap").unwrap();
        std::thread::sleep(Duration::from_millis(100));
        let answer = get(addr, "/api/state", 1 << 20);
        assert!(answer.starts_with("HTTP/1.1 200"), "{answer:?}");
        assert!(started.elapsed() >= idle, "answered before the held slot's timeout: {:?}", started.elapsed());
        drop(half);
    })
    .await;
}

/// At most `max_event_streams` event streams: one more is answered 503 while the page's other
/// requests are still served, and a stream's slot comes back when its page goes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn event_streams_beyond_their_limit_are_answered_busy() {
    let limits = ehps_dashboard::ConnectionLimits { max_event_streams: 1, ..Default::default() };
    with_a_dashboard(limits, move |addr| {
        let open_stream = || {
            let mut s = std::net::TcpStream::connect(addr).unwrap();
            write!(s, "GET /events HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
            let (closed, text) = read_until_closed(&mut s, Duration::from_millis(500));
            (s, closed, text)
        };
        let (first, _, text) = open_stream();
        assert!(text.starts_with("HTTP/1.1 200"), "{text:?}");
        // refused and closed: a page's retries must not each keep a connection slot
        let (_, closed, text) = open_stream();
        assert!(closed && text.starts_with("HTTP/1.1 503") && text.contains("busy"), "{text:?}");
        assert!(get(addr, "/api/state", 1 << 20).starts_with("HTTP/1.1 200"));
        drop(first);
        std::thread::sleep(Duration::from_millis(300));
        let (_, _, text) = open_stream();
        assert!(text.starts_with("HTTP/1.1 200"), "the slot did not come back: {text:?}");
    })
    .await;
}
