//! `ultraspot router`: a Zenoh router between agents in client mode, for when a swarm outgrows
//! a peer mesh (N agents make N(N−1)/2 peer links) or spans several machines. It routes only;
//! it is what `zenohd` does with no plugins, without a second binary to install.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

#[derive(Args)]
pub struct RouterArgs {
    /// Endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(short, long, value_name = "ENDPOINT", required = true)]
    listen: Vec<String>,
    /// Another router to connect to (repeatable), for a chain of routers.
    #[arg(short = 'e', long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// A Zenoh JSON5 configuration to start from (TLS, ACL, …); the flags win over it.
    #[arg(short, long, value_name = "FILE")]
    config: Option<PathBuf>,
}

/// Runs the router until Ctrl-C or SIGTERM.
pub fn run(args: RouterArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("reading {}", path.display()))?,
        None => zenoh::Config::default(),
    };
    // Endpoints are ASCII locators, for which Rust's string quoting is JSON5's.
    let list = |items: &[String]| {
        let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
        format!("[{}]", quoted.join(","))
    };
    let mut settings = vec![
        ("mode", "\"router\"".to_owned()),
        // Routers are wired explicitly: nothing is found by multicast.
        ("scouting/multicast/enabled", "false".to_owned()),
        ("listen/endpoints", list(&args.listen)),
    ];
    if !args.connect.is_empty() {
        settings.push(("connect/endpoints", list(&args.connect)));
    }
    for (key, value) in settings {
        config.insert_json5(key, &value).map_err(|e| anyhow::anyhow!("zenoh {key}: {e}"))?;
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async {
        let session = zenoh::open(config).await.map_err(|e| anyhow::anyhow!("opening the router: {e}"))?;
        tracing::info!(listen = ?args.listen, connect = ?args.connect, "router up");
        crate::shutdown_signal().await;
        session.close().await.map_err(|e| anyhow::anyhow!("closing the router: {e}"))?;
        tracing::info!("router stopped");
        Ok(())
    })
}
