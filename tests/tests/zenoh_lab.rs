//! The lab's Zenoh router (`config/zenohd-lab.json5`, loaded by the `zenoh` crate's router mode,
//! the engine of `zenohd`, on 127.0.0.1 with scouting off) and its access control: rigs log in
//! and publish only under their own rig, the viewer only watches, and a refused login ends the
//! gateway at once with exit code 2 and a message about authentication; two rigs' demos share it.
//! When a `zenohd` is on `PATH` the refused-login case runs against it too.
#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ehps_integration_tests::{bin, repo_root};
use ehps_telemetry::zconfig::{self, Credentials};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The shipped router configuration, listening on `port` (and reading its users from the
/// repository, wherever the test runs).
fn lab_config(port: u16) -> zenoh::Config {
    let root = repo_root();
    let mut config = zenoh::Config::from_file(root.join("config/zenohd-lab.json5")).unwrap();
    config.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]")).unwrap();
    let users = root.join("config/zenoh/users.txt");
    config
        .insert_json5("transport/auth/usrpwd/dictionary_file", &format!("{:?}", users.display().to_string()))
        .unwrap();
    config
}

async fn router(port: u16) -> zenoh::Session {
    zenoh::open(lab_config(port)).await.unwrap()
}

fn login(user: &str) -> Credentials {
    let password = std::fs::read_to_string(repo_root().join(format!("config/zenoh/{user}.password"))).unwrap();
    Credentials { user: user.into(), password: password.trim().into() }
}

async fn client(port: u16, user: &str) -> zenoh::Session {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    within(zconfig::open(zconfig::client(&[endpoint], Some(&login(user))).unwrap())).await.unwrap()
}

/// A session opened, or refused, within 10 s: a hang fails the test rather than hanging it.
async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(10), f).await.expect("zenoh open hung")
}

/// Puts `n` samples on `key` from `session`, a few ms apart (declarations reach the router
/// asynchronously), and returns what `sub` received in that time and shortly after.
async fn exchange(
    session: &zenoh::Session,
    keys: &[&str],
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> Vec<String> {
    for _ in 0..30 {
        for key in keys {
            session.put(*key, "x").await.unwrap();
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut got = Vec::new();
    while let Ok(Some(s)) = sub.try_recv() {
        got.push(s.key_expr().as_str().to_string());
    }
    got.sort();
    got.dedup();
    got
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rig_publishes_only_under_its_own_name() {
    let port = free_port();
    let _router = router(port).await;
    let viewer = client(port, "viewer").await;
    let sub = viewer.declare_subscriber("ehps/**").await.unwrap();
    let rig2 = client(port, "rig2").await;
    let got = exchange(&rig2, &["ehps/rig2/sensors", "ehps/rig1/sensors"], &sub).await;
    assert_eq!(got, ["ehps/rig2/sensors"], "rig2's own key arrives, rig1's does not");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_subscribes_but_its_puts_reach_nobody() {
    let port = free_port();
    let _router = router(port).await;
    let watcher = client(port, "viewer").await;
    let sub = watcher.declare_subscriber("ehps/**").await.unwrap();
    let viewer = client(port, "viewer").await;
    let rig1 = client(port, "rig1").await;
    // both at once, so that the control case proves the subscription was in place
    let puts = async {
        tokio::join!(exchange(&viewer, &["ehps/rig1/viewer_put"], &sub), exchange(&rig1, &["ehps/rig1/sensors"], &sub))
    };
    let (a, b) = puts.await;
    let mut got = [a, b].concat();
    got.sort();
    got.dedup();
    assert_eq!(got, ["ehps/rig1/sensors"], "rig1's put arrives, the viewer's does not");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_login_is_an_authentication_error_not_a_hang() {
    let port = free_port();
    let _router = router(port).await;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let none = within(zconfig::open(zconfig::client(std::slice::from_ref(&endpoint), None).unwrap())).await;
    let e = none.map(|_| ()).expect_err("no credentials, no session").to_string();
    assert!(e.contains("authentication failed (no credentials were given)"), "{e}");
    let wrong = Credentials { user: "rig1".into(), password: "not-it".into() };
    let e = within(zconfig::open(zconfig::client(&[endpoint], Some(&wrong)).unwrap())).await;
    let e = e.map(|_| ()).expect_err("refused").to_string();
    assert!(e.contains("was not accepted"), "{e}");
}

/// `gateway demo` as a user runs it against the router: without credentials, with a wrong
/// password, and on a port already taken, it ends at once (before its 60 s loop) with exit code 2.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_demo_fails_at_once_without_a_valid_login_or_on_a_taken_port() {
    let port = free_port();
    let _router = router(port).await;
    let dir = tempfile::tempdir().unwrap();
    let wrong = dir.path().join("wrong.password");
    std::fs::write(&wrong, "not-it\n").unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let out = dir.path().join("out").display().to_string();
    let demo = ["demo", "--duration", "60", "--rig", "rig1", "--out", out.as_str()];
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--connect".into(), endpoint.clone()], "authentication failed (no credentials were given)"),
        (
            vec![
                "--connect".into(),
                endpoint.clone(),
                "--zenoh-user".into(),
                "rig1".into(),
                "--zenoh-password-file".into(),
                wrong.display().to_string(),
            ],
            "was not accepted",
        ),
        // the router holds the port: a second "demo" listening there
        (vec!["--listen".into(), endpoint.clone()], "the port is taken"),
        (vec!["--connect".into(), format!("tcp/127.0.0.1:{}", free_port())], "no Zenoh router or gateway answers"),
    ];
    for (extra, needle) in cases {
        let started = Instant::now();
        let o = Command::new(bin("gateway"))
            .args(demo)
            .args(&extra)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {stderr}");
        assert!(stderr.contains(needle), "{extra:?}: expected `{needle}` in {stderr}");
        assert!(!stderr.contains("demo: proposed on"), "{extra:?}: the rig started: {stderr}");
        assert!(started.elapsed() < Duration::from_secs(30), "{extra:?} took {:?}", started.elapsed());
    }
}

/// Two demos, rig1 and rig2 each with its login, share the router and reach one viewer, which can
/// also ask for a rig's recent past (`ehps/<rig>/history/**`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_logged_in_rigs_share_the_router_and_reach_a_viewer() {
    let port = free_port();
    let _router = router(port).await;
    let viewer = client(port, "viewer").await;
    let sub = viewer.declare_subscriber("ehps/*/sensors").await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut demos: Vec<_> = ["rig1", "rig2"]
        .into_iter()
        .map(|rig| {
            let password = repo_root().join(format!("config/zenoh/{rig}.password")).display().to_string();
            let out = dir.path().join(rig).display().to_string();
            Command::new(bin("gateway"))
                .args(["demo", "--duration", "30", "--rig", rig, "--out", out.as_str(), "--connect", endpoint.as_str()])
                .args(["--zenoh-user", rig, "--zenoh-password-file", password.as_str()])
                .env("RUST_LOG", "warn")
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    let (mut rig1, mut rig2) = (0, 0);
    let deadline = Instant::now() + Duration::from_secs(60);
    while (rig1 < 100 || rig2 < 100) && Instant::now() < deadline {
        if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(200), sub.recv_async()).await {
            match s.key_expr().as_str() {
                "ehps/rig1/sensors" => rig1 += 1,
                "ehps/rig2/sensors" => rig2 += 1,
                other => panic!("{other}"),
            }
        }
    }
    let history = viewer.get("ehps/rig1/history/sensors/**?_time=[now(-10s)..]").await.unwrap();
    let mut seqs = Vec::new();
    while let Ok(reply) = history.recv_async().await {
        if let Ok(sample) = reply.result() {
            let seq = sample.attachment().and_then(|a| ehps_telemetry::sequence_of(&a.to_bytes())).unwrap();
            assert_eq!(sample.key_expr().as_str(), format!("ehps/rig1/history/sensors/{seq}"));
            seqs.push(seq);
        }
    }
    seqs.sort_unstable();
    // stopped as a user stops them, once the viewer has what it asked for
    for demo in &mut demos {
        let _ = Command::new("kill").args(["-INT", &demo.id().to_string()]).status();
    }
    for demo in &mut demos {
        let status = demo.wait().unwrap();
        assert!(status.success(), "{status:?}");
    }
    assert!(rig1 >= 100 && rig2 >= 100, "sensors samples at the viewer: rig1 {rig1}, rig2 {rig2}");
    // the history holds at least what reached the viewer live before the query, without a gap
    assert!(seqs.len() >= 100, "history answered with {} samples", seqs.len());
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
}

/// The same router configuration in `zenohd` itself, when one is on `PATH`.
#[test]
fn zenohd_refuses_a_demo_without_credentials() {
    let Ok(zenohd) = which("zenohd") else {
        eprintln!("no zenohd on PATH: skipped (cargo install zenohd --locked adds it)");
        return;
    };
    let port = free_port();
    let root = repo_root();
    let mut router = Command::new(zenohd)
        .current_dir(&root)
        .args(["-c", "config/zenohd-lab.json5", "--no-multicast-scouting", "-l", &format!("tcp/127.0.0.1:{port}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out").display().to_string();
    let o = Command::new(bin("gateway"))
        .args(["demo", "--duration", "60", "--rig", "rig1", "--out", out.as_str(), "--connect", endpoint.as_str()])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let _ = router.kill();
    let _ = router.wait();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("authentication failed"), "{stderr}");
}

fn which(name: &str) -> Result<std::path::PathBuf, ()> {
    let path = std::env::var_os("PATH").ok_or(())?;
    std::env::split_paths(&path).map(|d| d.join(name)).find(|p| p.is_file()).ok_or(())
}
