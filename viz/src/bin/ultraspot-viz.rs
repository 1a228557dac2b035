//! `ultraspot-viz`: the operator bridge from a Zenoh swarm to the Rerun viewer.
//!
//! `main` only parses flags and opens the sinks; the bridge is `ultraspot_viz::bridge::run`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{ArgGroup, Parser};
use tracing::warn;
use tracing_subscriber::EnvFilter;
use ultraspot_protocol::Keys;
use ultraspot_protocol::tls::TlsFiles;
use ultraspot_viz::bridge::{self, BridgeConfig};
use ultraspot_viz::{Recorder, Sink};

/// Watch an ultraspot swarm in the Rerun viewer.
///
/// Subscribes to every topic under the key prefix (poses, Wi-Wi reports, spots, estimates,
/// plans, schedules, triggers, liveliness) and draws them: UAVs and their trails, beams and
/// spots coloured by state, Wi-Wi links, RSSI / phase / distance / entry-time plots and an
/// event log. Malformed samples are skipped and counted.
///
/// Examples:
///
///   # Record a swarm found by multicast scouting into swarm.rrd; Ctrl-C to stop.
///   ultraspot-viz --save swarm.rrd
///
///   # Live: start the viewer (`rerun`), then join a router and stream to it.
///   ultraspot-viz --mode client -e tcp/192.168.1.10:7447 --connect-viewer
///
///   # The same with a swarm on mutual TLS (an operator's files from `ultraspot keys`).
///   ultraspot-viz --mode client -e tls/192.168.1.10:7447 --tls-ca keys/ca.pem \
///     --tls-certificate keys/ground/cert.pem --tls-private-key keys/ground/key.pem --connect-viewer
///
///   # Start a local viewer on the way (needs `rerun` on PATH: pip install rerun-sdk==0.36.3).
///   ultraspot-viz --spawn
#[derive(Parser)]
#[command(version, verbatim_doc_comment)]
#[command(group(ArgGroup::new("sink").args(["save", "connect_viewer", "spawn"])))]
struct Cli {
    /// Key prefix of the swarm: topics are `<PREFIX>/<uav>/...`.
    #[arg(long, default_value = ultraspot_protocol::keys::DEFAULT_PREFIX)]
    prefix: String,

    /// A Zenoh configuration file (JSON5); the flags below override it.
    #[arg(short, long, value_name = "FILE", help_heading = "Zenoh")]
    config: Option<PathBuf>,
    /// Zenoh session mode: `peer` joins the mesh, `client` goes through a router.
    #[arg(short, long, value_parser = ["peer", "client"], help_heading = "Zenoh")]
    mode: Option<String>,
    /// Endpoint to connect to, e.g. `tcp/192.168.1.10:7447`. Repeat for several.
    #[arg(short = 'e', long, value_name = "ENDPOINT", help_heading = "Zenoh")]
    connect: Vec<String>,
    /// Endpoint to listen on, e.g. `tcp/0.0.0.0:7447`. Repeat for several.
    #[arg(short, long, value_name = "ENDPOINT", help_heading = "Zenoh")]
    listen: Vec<String>,
    /// Do not look for peers by UDP multicast (use with --connect on networks without it).
    #[arg(long, help_heading = "Zenoh")]
    no_multicast_scouting: bool,
    /// The swarm CA's certificate: join over mutual TLS (with --tls-certificate and
    /// --tls-private-key, an operator's files from `ultraspot keys`; endpoints then tls/..).
    #[arg(long, value_name = "FILE", requires_all = ["tls_certificate", "tls_private_key"], help_heading = "Zenoh")]
    tls_ca: Option<PathBuf>,
    /// This operator's certificate (PEM), signed by the swarm CA.
    #[arg(long, value_name = "FILE", requires = "tls_ca", help_heading = "Zenoh")]
    tls_certificate: Option<PathBuf>,
    /// This operator's private key (PKCS#8 PEM).
    #[arg(long, value_name = "FILE", requires = "tls_ca", help_heading = "Zenoh")]
    tls_private_key: Option<PathBuf>,
    /// Any other Zenoh setting, `KEY:JSON5`, e.g. `--cfg 'transport/shared_memory/enabled:false'`.
    #[arg(long, value_name = "KEY:JSON5", value_parser = parse_cfg, help_heading = "Zenoh")]
    cfg: Vec<(String, String)>,

    /// Write the recording to this `.rrd` file (the default, as `ultraspot.rrd`). Open it
    /// later with `rerun FILE`.
    #[arg(long, value_name = "FILE", help_heading = "Viewer")]
    save: Option<PathBuf>,
    /// Stream to a running viewer at this address.
    #[arg(
        long,
        value_name = "URL",
        num_args = 0..=1,
        default_missing_value = "rerun+http://127.0.0.1:9876/proxy",
        help_heading = "Viewer"
    )]
    connect_viewer: Option<String>,
    /// Start a local `rerun` viewer and stream to it.
    #[arg(long, help_heading = "Viewer")]
    spawn: bool,

    /// Seconds between summaries of what was received and skipped.
    #[arg(long, default_value_t = 10, value_name = "SECONDS")]
    summary_every: u64,
}

fn parse_cfg(arg: &str) -> Result<(String, String), String> {
    arg.split_once(':')
        .map(|(key, value)| (key.to_owned(), value.to_owned()))
        .ok_or_else(|| format!("{arg:?} is not KEY:JSON5"))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")))
        // Colour only on a terminal: a log redirected to a file stays plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stdout()))
        .init();
    // zenoh links rustls with ring and rerun with aws-lc-rs: with two providers compiled in,
    // rustls refuses to pick one, so the process chooses before any TLS is set up (aws-lc-rs:
    // rustls' default, with post-quantum key exchange).
    if rustls::crypto::aws_lc_rs::default_provider().install_default().is_err() {
        warn!("a rustls crypto provider was already installed; keeping it");
    }

    let cli = Cli::parse();
    let sink = if cli.spawn {
        if !on_path("rerun") {
            bail!(
                "--spawn needs the `rerun` viewer on PATH: `pip install rerun-sdk==0.36.3` or \
                 `cargo install rerun-cli --version 0.36.3 --locked`; or use --save FILE"
            );
        }
        Sink::Spawn
    } else if let Some(url) = cli.connect_viewer {
        Sink::Connect(url)
    } else {
        Sink::Save(cli.save.unwrap_or_else(|| PathBuf::from("ultraspot.rrd")))
    };
    let config = BridgeConfig {
        keys: Keys::new(&cli.prefix).with_context(|| format!("--prefix {:?}", cli.prefix))?,
        config_file: cli.config,
        mode: cli.mode,
        connect: cli.connect,
        listen: cli.listen,
        multicast_scouting: !cli.no_multicast_scouting,
        // clap makes the three TLS flags come together.
        tls: match (cli.tls_ca, cli.tls_certificate, cli.tls_private_key) {
            (Some(ca), Some(certificate), Some(private_key)) => {
                Some(TlsFiles { ca, certificate, private_key, mtls: true })
            }
            _ => None,
        },
        extra: cli.cfg,
        summary_period: std::time::Duration::from_secs(cli.summary_every.max(1)),
    };

    let mut recorder = Recorder::open(&sink).with_context(|| format!("opening the viewer sink {sink:?}"))?;
    let shutdown = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            warn!("cannot listen for Ctrl-C ({e}); stop the bridge with a signal instead");
            std::future::pending::<()>().await;
        }
    };
    let counts = bridge::run(&config, &mut recorder, shutdown).await.context("bridge failed")?;
    println!("{counts}");
    if let Sink::Save(path) = &sink {
        println!("recording → {}", path.display());
    }
    Ok(())
}

fn on_path(program: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|dir| dir.join(program).is_file()))
}
