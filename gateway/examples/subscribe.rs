//! Watch the rig's telemetry from Rust: connects to the gateway on 127.0.0.1 (peer mode, no
//! scouting, listening nowhere) and prints every sample under `ehps/<rig>/**`.
//!
//!     cargo run --release -p ehps-gateway --example subscribe [-- ENDPOINT [RIG]]

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let mut args = std::env::args().skip(1);
    let endpoint = args.next().unwrap_or_else(|| ehps_telemetry::zconfig::DEFAULT_LISTEN.to_string());
    let rig = args.next().unwrap_or_else(|| "rig".to_string());
    let config = ehps_telemetry::zconfig::loopback(&[], &[endpoint])?;
    let session = zenoh::open(config).await?;
    let subscriber = session.declare_subscriber(format!("ehps/{rig}/**")).await?;
    while let Ok(sample) = subscriber.recv_async().await {
        println!("{} {}", sample.key_expr(), sample.payload().try_to_string()?);
    }
    Ok(())
}
