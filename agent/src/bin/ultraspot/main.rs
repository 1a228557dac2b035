//! `ultraspot`: the agent that runs on every UAV of the swarm, and its tools.

mod inspect;
mod router;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use ultraspot_agent::config::{AgentConfig, Overrides};
use ultraspot_agent::security::keys::KeySet;
use ultraspot_agent::source::SourceCounters;
use ultraspot_protocol::{Keys, UavId};

/// The ultraspot agent: Wi-Wi ranging, ultra-spot prediction and common-time trigger schedules
/// for 60 GHz links between UAVs.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the agent of one UAV: publish its pose and Wi-Wi samples, rank the spots along its
    /// route, estimate entry and exit, negotiate trigger windows and fire them on time.
    ///
    /// Example (two agents of the simulated hover fly-by, on one machine):
    ///   start=$(($(date +%s) + 3))
    ///   ultraspot agent --config configs/hover-flyby/owner.toml --sim-start $start &
    ///   ultraspot agent --config configs/hover-flyby/visitor.toml --sim-start $start
    ///
    /// On a drone: give `[source.serial]` for the Wi-Wi devices and `[mavlink]` for the
    /// autopilot, e.g. endpoint = "udpin:127.0.0.1:14540" next to PX4 SITL,
    /// "serial:/dev/ttyAMA0:921600" on a flight controller's TELEM port (see the README).
    /// Setpoints go to the autopilot only with `[guidance] send_to_autopilot = true`.
    ///
    /// Stop with Ctrl-C or SIGTERM: open schedules are aborted and the UAV's liveliness token
    /// is withdrawn. Logs go to standard error; set RUST_LOG (e.g. RUST_LOG=debug) for more.
    Agent(AgentArgs),
    /// Run a Zenoh router for agents in client mode (`[zenoh] mode = "client"`), e.g. one per
    /// ground station when the swarm spans several machines.
    ///
    /// Example: ultraspot router --listen tcp/0.0.0.0:7447
    Router(router::RouterArgs),
    /// Read a JSON Lines flight log and summarise it: UAVs, devices, packet loss per device,
    /// RSSI, spots and ground truth. Every bad line is reported with its line number.
    ///
    /// Example: ultraspot inspect protocol/testdata/sample-flight.jsonl
    Inspect {
        /// The flight log (SPEC §6 format), or `-` for standard input.
        log: PathBuf,
        /// Exit with an error if any line is malformed (default: report and go on).
        #[arg(long)]
        strict: bool,
    },
    /// Create a swarm CA, a TLS certificate and an ed25519 signing key per UAV and operator
    /// (the certificate's common name is the id), the roster of public keys, and a Zenoh
    /// router configuration with mutual TLS and the roster's access control. For tests and
    /// small deployments; keep ca.key off the drones.
    ///
    /// Only the router's certificate serves the router's names; a member's is a client's
    /// unless --listen-host gives it addresses of its own to accept links at (a peer mesh).
    ///
    /// Example: ultraspot keys --out keys --uav a --uav b --operator ground
    ///   then in each agent.toml: [tls] ca = "keys/ca.pem", certificate = "keys/b/cert.pem",
    ///   private_key = "keys/b/key.pem"; [signing] key = "keys/b/signing.pem",
    ///   roster = "keys/roster.toml"
    ///
    /// A lost or expiring member, re-keyed under the same CA:
    ///   ultraspot keys --out keys --reissue b     (then kill -HUP every agent: new roster)
    Keys(KeysArgs),
}

#[derive(Args)]
struct KeysArgs {
    /// Directory to write to (created; refused if it holds a CA already). With --reissue, the
    /// key set to re-issue in.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// A UAV of the swarm (repeatable).
    #[arg(long = "uav", value_name = "ID", required_unless_present = "reissue")]
    uavs: Vec<UavId>,
    /// An operator: reads the swarm, publishes nothing (repeatable).
    #[arg(long = "operator", value_name = "ID")]
    operators: Vec<UavId>,
    /// A DNS name or IP address of the router besides localhost and 127.0.0.1, on the
    /// router's certificate only (repeatable).
    #[arg(long = "router-host", value_name = "NAME")]
    router_hosts: Vec<String>,
    /// A member that accepts links (a peer mesh) and a DNS name or IP address it is reached
    /// at, e.g. a=10.0.0.2 (repeatable); none of the router's. Members without one get a
    /// client's certificate.
    #[arg(long = "listen-host", value_name = "ID=HOST", value_parser = parse_listen_host)]
    listen_hosts: Vec<(UavId, String)>,
    /// Days the certificates are valid.
    #[arg(long, default_value_t = 365)]
    valid_days: u32,
    /// Key prefix of the swarm, for the access control.
    #[arg(long, default_value = ultraspot_protocol::keys::DEFAULT_PREFIX)]
    prefix: String,
    /// Where the router of router.json5 listens (repeatable).
    #[arg(long, value_name = "ENDPOINT", default_value = "tls/127.0.0.1:7447")]
    router_listen: Vec<String>,
    /// Re-issue one member's TLS certificate and key and its signing key (the roster gets the
    /// new public key), or the router's certificate (`router`), under the set's existing CA;
    /// --listen-host ID=… or --router-host say what the new certificate serves.
    #[arg(long, value_name = "ID", conflicts_with_all = ["uavs", "operators", "router_listen"])]
    reissue: Option<String>,
}

fn parse_listen_host(text: &str) -> Result<(UavId, String), String> {
    let (id, host) = text.split_once('=').ok_or_else(|| format!("{text:?} is not ID=HOST"))?;
    let id = id.parse::<UavId>().map_err(|e| format!("{id:?}: {e}"))?;
    if host.is_empty() {
        return Err(format!("{text:?} names no host"));
    }
    Ok((id, host.to_owned()))
}

#[derive(Args)]
struct AgentArgs {
    /// The agent's configuration (TOML): UAV id, route, spots, devices, source, Zenoh.
    #[arg(short, long, value_name = "FILE")]
    config: PathBuf,
    /// Use this UAV id instead of the file's `uav`.
    #[arg(long)]
    uav: Option<UavId>,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447; replaces the file's.
    #[arg(short = 'e', long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447; replaces the file's.
    #[arg(short, long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Sim source: the Unix time (s) at which the scenario starts, the same for every agent of
    /// the simulated swarm so they share one accelerated clock.
    #[arg(long, value_name = "UNIX_S")]
    sim_start: Option<f64>,
    /// Sim source: play this seed of the scenario instead of the file's (the same for every
    /// agent of the simulated swarm).
    #[arg(long, value_name = "N")]
    sim_seed: Option<u64>,
    /// Write the agent's own flight log here (JSON Lines, replaces the file's `[log] file`):
    /// what it measured and heard, its estimates, schedules, requests, armed and fired
    /// triggers, and a closing summary. Read it with `ultraspot inspect FILE`; score its
    /// fired windows with `ultraspot-scenario score FILE --truth TRUTH.jsonl`.
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Keep only the decisions in the flight log (estimates, schedules, requests, triggers,
    /// peers, devices, spots, the summary), not the measurements and peers' poses
    /// (`[log] measurements = false`).
    #[arg(long)]
    log_decisions_only: bool,
    /// Also write a Rerun recording of everything the agent publishes and hears (needs a build
    /// with `--features viz`; open it with `rerun FILE`).
    #[arg(long, value_name = "FILE")]
    rrd: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Agent(args) => agent(args),
        Command::Router(args) => {
            init_logging();
            router::run(args)
        }
        Command::Inspect { log, strict } => inspect::run(&log, strict),
        Command::Keys(args) => keys(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .with_writer(std::io::stderr)
        // Colour only on a terminal: a log redirected to a file stays plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

fn agent(args: AgentArgs) -> anyhow::Result<()> {
    init_logging();
    let overrides = Overrides {
        uav: args.uav,
        connect: args.connect,
        listen: args.listen,
        sim_start_unix_s: args.sim_start,
        sim_seed: args.sim_seed,
    };
    let mut config = AgentConfig::load(&args.config, &overrides)?;
    // Relative to where the command runs, unlike the file's own paths.
    if let Some(path) = args.log {
        config.log.file = Some(path);
    }
    if args.log_decisions_only {
        config.log.measurements = false;
    }
    // Zenoh needs a multi-thread runtime; two workers leave room for the trigger's final spin.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let tap = args.rrd.as_deref().map(recording).transpose()?;
    let report = runtime.block_on(ultraspot_agent::runtime::run_with_tap(config, shutdown_signal(), tap))?;
    eprintln!(
        "agent stopped: {} poses, {} Wi-Wi samples, {} estimates, {} plans published; {} schedule \
         requests sent, {} answered, {} dropped by fault injection; {} triggers fired; {} bad payloads \
         dropped, {} publish errors",
        report.poses,
        report.wiwi_samples,
        report.estimates,
        report.plans,
        report.requests_sent,
        report.requests_answered,
        report.negotiation_dropped,
        report.triggers,
        report.bad_payloads,
        report.publish_errors
    );
    eprintln!(
        "heard: {}; {} dropped with the loop behind, {} for naming another UAV than their key",
        report.heard, report.inbound_overflows, report.misattributed
    );
    if report.log_errors > 0 {
        eprintln!("flight log: {} records could not be written", report.log_errors);
    }
    match &report.source {
        Some(SourceCounters::Serial(ports)) => {
            for p in ports {
                let f = &p.framer;
                eprintln!(
                    "serial {}: {} reports; dropped: {} bad lines, {} oversized, {} partial, {} garbage \
                     bytes, {} of another device; {} reopens, {} failed opens",
                    p.path.display(),
                    f.reports,
                    f.bad_lines,
                    f.oversized_lines,
                    f.partial_lines,
                    f.garbage_bytes,
                    p.other_device_reports,
                    p.reopens,
                    p.failed_opens
                );
            }
        }
        Some(SourceCounters::Replay(r)) => eprintln!(
            "replay: {} events, {} records of others skipped, {} bad lines{}",
            r.events,
            r.skipped,
            r.bad_lines,
            r.last_bad_line.map(|l| format!(" (the last at line {l})")).unwrap_or_default()
        ),
        None => {}
    }
    if let Some(counts) = &report.signatures {
        eprintln!("signatures: {counts}");
    }
    if let Some(m) = report.mavlink {
        let f = m.frames;
        eprintln!(
            "mavlink: {} frames, {} poses ({} waiting for clock or attitude), {} guidance published, \
             {} setpoints sent; rejected: {} malformed, {} unsigned, {} bad signatures, {} truncated, \
             {} MAVLink 1, {} unknown messages, {} garbage bytes, {} from other systems",
            f.frames,
            m.poses,
            m.poses_waiting,
            report.guidance,
            m.setpoints,
            f.malformed,
            f.unsigned,
            f.bad_signatures,
            f.truncated,
            f.mavlink1,
            f.unknown_messages,
            f.garbage_bytes,
            m.other_sources
        );
    }
    Ok(())
}

fn keys(args: KeysArgs) -> anyhow::Result<()> {
    use ultraspot_agent::security::keys::{self, ROUTER_ID, Reissue};
    let mut listen_hosts: BTreeMap<UavId, Vec<String>> = BTreeMap::new();
    for (id, host) in args.listen_hosts {
        listen_hosts.entry(id).or_default().push(host);
    }
    let written = match args.reissue {
        Some(id) => {
            let hosts = if id == ROUTER_ID {
                args.router_hosts
            } else {
                let others: Vec<&UavId> = listen_hosts.keys().filter(|other| other.as_str() != id).collect();
                if let Some(other) = others.first() {
                    anyhow::bail!("--listen-host {other}=…: only {id} is re-issued");
                }
                listen_hosts.into_values().flatten().collect()
            };
            let reissue = Reissue { dir: args.out, id: id.clone(), hosts, valid_days: args.valid_days };
            let written = keys::reissue(&reissue)?;
            if id != ROUTER_ID {
                eprintln!(
                    "{id} re-keyed: send SIGHUP to every agent (kill -HUP <pid>) to take the new roster; {id}'s \
                     old signing key is refused from then on, its old certificate links up until it expires"
                );
            }
            written
        }
        None => keys::generate(&KeySet {
            out: args.out,
            uavs: args.uavs,
            operators: args.operators,
            router_hosts: args.router_hosts,
            listen_hosts,
            valid_days: args.valid_days,
            keys: Keys::new(&args.prefix).with_context(|| format!("--prefix {:?}", args.prefix))?,
            router_listen: args.router_listen,
        })?,
    };
    for path in &written {
        println!("{}", path.display());
    }
    eprintln!("{} files written; ca.key and every key.pem and signing.pem are secrets", written.len());
    Ok(())
}

/// Completes on Ctrl-C or SIGTERM.
pub(crate) async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(mut term) => {
            tokio::select! {
                _ = ctrl_c => {}
                _ = term.recv() => {}
            }
        }
        Err(_) => {
            let _ = ctrl_c.await;
        }
    }
}

/// A tap that writes what the agent sees to a Rerun recording at `path`.
#[cfg(feature = "viz")]
fn recording(path: &std::path::Path) -> anyhow::Result<ultraspot_agent::runtime::Tap> {
    use ultraspot_agent::runtime::Observed;
    use ultraspot_viz::WireMessage;
    // zenoh and rerun each bring a rustls crypto provider; with two, rustls picks none.
    let _ = rustls::crypto::aws_lc_rs::default_provider().install_default();
    let mut recorder =
        ultraspot_viz::Recorder::save(path).with_context(|| format!("creating {}", path.display()))?;
    let mut failures = 0u64;
    Ok(Box::new(move |observed| {
        let result = match observed {
            Observed::Pose(m) => recorder.log_message(&WireMessage::Pose(m.clone())),
            Observed::WiWi(m) => recorder.log_message(&WireMessage::WiWi(m.clone())),
            Observed::Spot(m) => recorder.log_message(&WireMessage::Spot(m.clone())),
            Observed::Estimate(m) => recorder.log_message(&WireMessage::Estimate(m.clone())),
            Observed::Plan(m) => recorder.log_message(&WireMessage::Plan(m.clone())),
            Observed::Trigger(m) => recorder.log_message(&WireMessage::Trigger(m.clone())),
            // Its schedules step by step (accepted, countered, why one ended): a subscriber sees
            // only the windows, in the plans.
            Observed::Record(record) => recorder.log_record(record),
        };
        if let Err(e) = result {
            failures += 1;
            if failures == 1 {
                tracing::warn!("writing the Rerun recording: {e}");
            }
        }
    }))
}

#[cfg(not(feature = "viz"))]
fn recording(_path: &std::path::Path) -> anyhow::Result<ultraspot_agent::runtime::Tap> {
    anyhow::bail!(
        "this ultraspot was built without Rerun support: rebuild it with `--features viz` for --rrd"
    )
}
