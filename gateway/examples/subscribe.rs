//! Watch the rig's telemetry from Rust: connects to the gateway on 127.0.0.1 (peer mode, no
//! scouting, listening nowhere), reads every sample under `ehps/<rig>/**` into its key's typed
//! payload (`ehps_telemetry::schema`) and prints it; a sample that does not fit its key's schema
//! is printed as received, with the reason.
//!
//!     cargo run --release -p ehps-gateway --example subscribe [-- ENDPOINT [RIG]]

use ehps_telemetry::schema::{Key, Payload};

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let mut args = std::env::args().skip(1);
    let endpoint = args.next().unwrap_or_else(|| ehps_telemetry::zconfig::DEFAULT_LISTEN.to_string());
    let rig = args.next().unwrap_or_else(|| "rig".to_string());
    let config = ehps_telemetry::zconfig::loopback(&[], &[endpoint])?;
    let session = zenoh::open(config).await?;
    let prefix = format!("ehps/{rig}/");
    let subscriber = session.declare_subscriber(format!("{prefix}**")).await?;
    while let Ok(sample) = subscriber.recv_async().await {
        let name = sample.key_expr().as_str();
        let bytes = sample.payload().to_bytes();
        let Some(key) = name.strip_prefix(&prefix).and_then(Key::from_suffix) else {
            println!("{name} (not a telemetry key) {}", String::from_utf8_lossy(&bytes));
            continue;
        };
        match Payload::decode(key, &bytes) {
            Ok(Payload::Raw(line)) => println!("{name} {}", line.0),
            Ok(payload) => println!("{name} {payload:?}"),
            Err(e) => println!("{name} (does not fit the schema: {e}) {}", String::from_utf8_lossy(&bytes)),
        }
    }
    Ok(())
}
