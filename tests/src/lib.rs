//! # ultraspot-tests
//!
//! The harness of the multi-process tests in `tests/tests/`: it starts real `ultraspot agent`
//! processes on loopback, watches the swarm through a Zenoh session of its own, and stops
//! every process it started by its process id (also when a test fails: [`AgentProcess`] kills
//! on drop). [`swarm`] starts a whole scenario's swarm, in a peer mesh or through a router.

pub mod scenarios;
pub mod swarm;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use ultraspot_agent::security::keys::tls_files;
use ultraspot_protocol::signed::decode_unverified;
use ultraspot_protocol::{Keys, Message, Topic};

/// The workspace root, where `configs/` and `scenarios/` live.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The `ultraspot` binary of this build, built first if it is not there yet (running only this
/// package's tests does not build another package's binaries), in the same profile.
pub fn ultraspot_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable has a path");
    // Test executables live in <target>/<profile>/deps/, binaries of this package (the
    // benchmark) in <target>/<profile>/ itself.
    let exe_dir = exe.parent().expect("an executable lives in a directory");
    let profile_dir = if exe_dir.ends_with("deps") { exe_dir.parent().unwrap_or(exe_dir) } else { exe_dir };
    let binary = profile_dir.join("ultraspot");
    if !binary.exists() {
        // Cargo's `dev` profile builds into `debug/`; every other profile into its own name.
        let profile = match profile_dir.file_name().and_then(|n| n.to_str()) {
            Some("debug") | None => "dev",
            Some(name) => name,
        };
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "--profile", profile, "-p", "ultraspot-agent", "--bin", "ultraspot"])
            .current_dir(workspace())
            .status()
            .expect("cargo runs");
        assert!(status.success(), "building the ultraspot binary ({profile} profile) failed");
    }
    assert!(binary.exists(), "no ultraspot binary at {}", binary.display());
    binary
}

/// A free TCP port on 127.0.0.1, released for the agent to take, below the kernel's ephemeral
/// range. A port the OS picks (binding port 0) comes from that range, which every outgoing
/// connection draws its source port from too: in the 13-agent mesh one of them took a
/// listener's port before its agent bound it, that agent could not listen, and a peer dialling
/// the port connected to itself. Each test process starts at its own place in the range, so
/// that tests running at once rarely try the same ports.
pub fn free_port() -> u16 {
    static TRIED: AtomicU32 = AtomicU32::new(0);
    let below = ephemeral_start().saturating_sub(FIRST_PORT);
    if below < 1_000 {
        // An ephemeral range that starts this low leaves nothing below it: let the OS pick.
        return std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map(|a| a.port())
            .expect("a free loopback port");
    }
    let start = std::process::id().wrapping_mul(7919) % below;
    for _ in 0..below {
        let offset = (start + TRIED.fetch_add(1, Ordering::Relaxed)) % below;
        let port = u16::try_from(FIRST_PORT + offset).expect("below the ephemeral range");
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
    panic!("no free loopback port in {FIRST_PORT}..{}", FIRST_PORT + below);
}

/// The lowest port handed out by [`free_port`].
const FIRST_PORT: u32 = 10_000;

/// The first port of the kernel's ephemeral range (Linux: `ip_local_port_range`, 32768 by
/// default).
fn ephemeral_start() -> u32 {
    std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|range| range.split_whitespace().next()?.parse().ok())
        .unwrap_or(32_768)
}

/// A free UDP port on 127.0.0.1 (the OS picks it; it is released for the test to hand out).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free loopback UDP port")
}

pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// A Unix time `lead` from now, for `--sim-start`: every agent of one simulated swarm gets
/// the same, so they play one world on one accelerated clock.
pub fn sim_start_in(lead: Duration) -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).expect("after 1970").as_secs_f64() + lead.as_secs_f64()
}

/// A running `ultraspot agent` (or `ultraspot router`); killed by its pid when dropped.
pub struct AgentProcess {
    pub name: String,
    child: Child,
    /// Standard output and error.
    pub log: PathBuf,
    /// The agent's flight log (`--log`), `log_dir/<name>.jsonl`; `None` for a router.
    pub flight_log: Option<PathBuf>,
}

impl AgentProcess {
    /// Starts `ultraspot agent --config <config> --log <log_dir>/<name>.jsonl
    /// --log-decisions-only <args>`, its output to `log_dir/<name>.log`.
    pub fn start(name: &str, config: &Path, args: &[String], log_dir: &Path) -> AgentProcess {
        AgentProcess::start_with(&ultraspot_binary(), name, config, args, log_dir)
    }

    /// [`AgentProcess::start`] with a binary already located.
    pub fn start_with(
        binary: &Path,
        name: &str,
        config: &Path,
        args: &[String],
        log_dir: &Path,
    ) -> AgentProcess {
        let flight_log = log_dir.join(format!("{name}.jsonl"));
        let mut all = vec!["agent".to_owned(), "--config".to_owned(), config.display().to_string()];
        // Decisions only: measurements would add a few % of a core per agent to the loaded
        // test machine, and no test reads them from here.
        all.extend(["--log".to_owned(), flight_log.display().to_string(), "--log-decisions-only".to_owned()]);
        all.extend_from_slice(args);
        let mut process = AgentProcess::spawn(binary, name, &all, log_dir);
        process.flight_log = Some(flight_log);
        process
    }

    /// Every record of the agent's flight log so far (all of them once it has stopped).
    pub fn records(&self) -> Vec<ultraspot_protocol::log::LogRecord> {
        self.flight_log.as_deref().map(read_flight_log).unwrap_or_default()
    }

    /// Starts `ultraspot router --listen tcp/127.0.0.1:<port>`.
    pub fn router(name: &str, port: u16, log_dir: &Path) -> AgentProcess {
        AgentProcess::spawn(
            &ultraspot_binary(),
            name,
            &["router".into(), "--listen".into(), endpoint(port)],
            log_dir,
        )
    }

    fn spawn(binary: &Path, name: &str, args: &[String], log_dir: &Path) -> AgentProcess {
        std::fs::create_dir_all(log_dir).expect("log dir");
        let log = log_dir.join(format!("{name}.log"));
        let out = std::fs::File::create(&log).expect("log file");
        let child = Command::new(binary)
            .args(args)
            .env("NO_COLOR", "1")
            // `ULTRASPOT_AGENT_LOG` overrides the agents' filter, e.g. to see why a link closes
            // (`info,zenoh_transport=debug,zenoh_link_tls=trace`).
            .env(
                "RUST_LOG",
                std::env::var("ULTRASPOT_AGENT_LOG").unwrap_or_else(|_| "info,zenoh=warn".into()),
            )
            .stdin(Stdio::null())
            .stdout(out.try_clone().expect("log file"))
            .stderr(out)
            .spawn()
            .expect("ultraspot starts");
        AgentProcess { name: name.into(), child, log, flight_log: None }
    }

    /// The operating system's id of the process (for `/proc/<pid>/stat`).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Kills the process with SIGKILL, as a crash would end it, and reaps it.
    pub fn kill(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }

    /// Sends SIGTERM: a graceful stop (schedules aborted, token withdrawn).
    pub fn terminate(&self) {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
    }

    /// [`AgentProcess::terminate`]s it and waits up to `within` for the exit; kills it after
    /// that.
    pub fn stop(mut self, within: Duration) -> ExitStatus {
        self.terminate();
        self.wait(within).unwrap_or_else(|| {
            let _ = self.child.kill();
            self.child.wait().expect("the agent is reaped")
        })
    }

    /// Waits up to `within` for the process to exit on its own; `None` if it still runs.
    pub fn wait(&mut self, within: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + within;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// What the agent wrote so far.
    pub fn output(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for AgentProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A Zenoh session of the test itself, connected to the given agents' endpoints, that collects
/// every decoded message of one kind under `<prefix>/**`.
pub struct Observer {
    session: zenoh::Session,
    keys: Keys,
}

impl Observer {
    pub async fn connect(ports: &[u16]) -> Observer {
        let endpoints: Vec<String> = ports.iter().map(|p| endpoint(*p)).collect();
        Observer::connect_to(&endpoints).await
    }

    /// A peer session connected to these endpoints (agents' or a router's).
    pub async fn connect_to(endpoints: &[String]) -> Observer {
        let mut config = zenoh::Config::default();
        let set =
            |c: &mut zenoh::Config, k: &str, v: String| c.insert_json5(k, &v).expect("valid zenoh setting");
        set(&mut config, "mode", "\"peer\"".into());
        set(&mut config, "scouting/multicast/enabled", "false".into());
        set(&mut config, "listen/endpoints", format!("[\"{}\"]", endpoint(free_port())));
        set(&mut config, "connect/endpoints", serde_json::to_string(endpoints).expect("json"));
        Observer::open(config).await
    }

    /// An observer on a session of the given configuration (e.g. [`client_config`]).
    pub async fn open(config: zenoh::Config) -> Observer {
        let session = zenoh::open(config).await.expect("the observer's session opens");
        Observer { session, keys: Keys::default() }
    }

    /// The observer's own session, for subscriptions that need more than [`Observer::watch`].
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Subscribes to `selector` and returns a channel of `(topic, message)` for every sample
    /// that decodes as an `M`.
    pub async fn watch<M: Message + Send + 'static>(
        &self,
        selector: &str,
    ) -> tokio::sync::mpsc::UnboundedReceiver<(Topic, M)> {
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let subscriber = self.session.declare_subscriber(selector.to_owned()).await.expect("subscribes");
        let keys = self.keys.clone();
        tokio::spawn(async move {
            while let Ok(sample) = subscriber.recv_async().await {
                let Ok(topic) = keys.parse(sample.key_expr().as_str()) else { continue };
                let payload = sample.payload().to_bytes();
                if let Ok(msg) = decode_unverified::<M>(&payload, &sample.encoding().to_string())
                    && tx.send((topic, msg)).is_err()
                {
                    break;
                }
            }
        });
        rx
    }

    /// Publishes `msg` on `topic`'s key in postcard, as an agent would.
    pub async fn publish<M: Message>(&self, topic: &Topic, msg: &M) {
        let bytes =
            ultraspot_protocol::encode(msg, ultraspot_protocol::WireFormat::Postcard).expect("encodes");
        self.session
            .put(self.keys.key(topic), bytes)
            .encoding(ultraspot_protocol::WireFormat::Postcard.encoding())
            .await
            .expect("the observer publishes");
    }

    /// Announces `spot` unsigned, as an owner's agent does: on its SPEC key and on the key of
    /// the cell holding its centre, which is the one agents hear.
    pub async fn announce(&self, spot: &ultraspot_protocol::SpotAnnouncement) {
        let (owner, id) = (spot.owner.clone(), spot.spot.clone());
        let cell = ultraspot_protocol::area::Cell::of(&spot.centre);
        self.publish(&Topic::Spot { owner: owner.clone(), spot: id.clone() }, spot).await;
        self.publish(&Topic::AreaSpot { cell, owner, spot: id }, spot).await;
    }

    pub async fn close(self) {
        let _ = self.session.close().await;
    }
}

/// A key set written by `ultraspot keys` into a fresh temporary directory, removed on drop.
pub struct KeyDir {
    pub path: PathBuf,
}

impl KeyDir {
    /// Runs `ultraspot keys --out <tmp>/<name> --uav .. --operator ..`: every member a client.
    pub fn generate(name: &str, uavs: &[&str], operators: &[&str]) -> KeyDir {
        Self::generate_with(name, uavs, operators, &[])
    }

    /// [`KeyDir::generate`] with more arguments of `ultraspot keys`, e.g. the
    /// `--listen-host a=127.0.0.2` of a member that accepts links.
    pub fn generate_with(name: &str, uavs: &[&str], operators: &[&str], extra: &[&str]) -> KeyDir {
        let path = std::env::temp_dir().join(format!("ultraspot-keys-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        let mut command = Command::new(ultraspot_binary());
        command.arg("keys").arg("--out").arg(&path);
        for uav in uavs {
            command.args(["--uav", uav]);
        }
        for operator in operators {
            command.args(["--operator", operator]);
        }
        command.args(extra);
        let output = command.output().expect("ultraspot keys runs");
        assert!(output.status.success(), "ultraspot keys: {}", String::from_utf8_lossy(&output.stderr));
        KeyDir { path }
    }

    /// The `[tls]` table of member `id`.
    pub fn tls_table(&self, id: &str) -> String {
        let tls = tls_files(&self.path, id);
        format!(
            "[tls]\nca = {:?}\ncertificate = {:?}\nprivate_key = {:?}\n",
            tls.ca, tls.certificate, tls.private_key
        )
    }

    /// The `[signing]` table of UAV `id`.
    pub fn signing_table(&self, id: &str) -> String {
        format!(
            "[signing]\nkey = {:?}\nroster = {:?}\n",
            self.path.join(id).join("signing.pem"),
            self.path.join("roster.toml")
        )
    }

    /// The `[tls]` and `[signing]` tables of UAV `id`: an agent with `[tls]` must sign too.
    pub fn secure_tables(&self, id: &str) -> String {
        format!("{}\n{}", self.tls_table(id), self.signing_table(id))
    }

    /// A router on `tls/127.0.0.1:<port>` with the key set's `router.json5` (mTLS and the
    /// roster's access control), in this process.
    pub async fn router(&self, port: u16) -> zenoh::Session {
        let mut config =
            zenoh::Config::from_file(self.path.join("router.json5")).expect("router.json5 loads");
        config
            .insert_json5("listen/endpoints", &format!("[\"tls/127.0.0.1:{port}\"]"))
            .expect("valid zenoh setting");
        zenoh::open(config).await.expect("the router starts")
    }
}

impl Drop for KeyDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// A client session's configuration: connect to `tls/127.0.0.1:<router_port>` with member
/// `id`'s certificate from `keys`.
pub fn client_config(keys: &KeyDir, id: &str, router_port: u16) -> zenoh::Config {
    client_config_at(keys, id, &format!("tls/127.0.0.1:{router_port}"))
}

/// A client session's configuration: connect to `endpoint` with member `id`'s certificate.
pub fn client_config_at(keys: &KeyDir, id: &str, endpoint: &str) -> zenoh::Config {
    let mut config = zenoh::Config::default();
    let mut settings = vec![
        ("mode", "\"client\"".to_owned()),
        ("scouting/multicast/enabled", "false".to_owned()),
        ("connect/endpoints", format!("[{endpoint:?}]")),
    ];
    settings.extend(tls_files(&keys.path, id).zenoh_settings());
    for (key, value) in settings {
        config.insert_json5(key, &value).expect("valid zenoh setting");
    }
    config
}

/// Writes `<dir>/<name>.toml`: the agent configuration `base` (e.g. `configs/hover-flyby/owner.toml`)
/// with its simulation scenario made absolute, its `[zenoh]` table replaced by `zenoh` (TOML
/// lines of that table) and `extra` (whole tables, e.g. [`KeyDir::tls_table`]) appended.
pub fn agent_config(base: &Path, dir: &Path, name: &str, zenoh: &str, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(base).expect("the base configuration reads");
    let mut table: toml::Table = text.parse().expect("the base configuration parses");
    table.remove("zenoh");
    let sim = table.get_mut("source").and_then(|s| s.get_mut("sim")).and_then(toml::Value::as_table_mut);
    if let Some(sim) = sim
        && let Some(scenario) = sim.get("scenario").and_then(toml::Value::as_str)
    {
        let absolute = base.parent().expect("a file has a directory").join(scenario);
        sim.insert("scenario".into(), absolute.to_string_lossy().into_owned().into());
    }
    std::fs::create_dir_all(dir).expect("config dir");
    let path = dir.join(format!("{name}.toml"));
    let text = format!("{}\n[zenoh]\n{zenoh}\n{extra}", toml::to_string(&table).expect("serialises"));
    std::fs::write(&path, text).expect("the configuration is written");
    path
}

/// How many payloads an agent's signature verifier refused for `reason`, from its flight log's
/// closing summary; `None` without a summary (it did not stop cleanly) or without `[signing]`.
pub fn rejected(
    records: &[ultraspot_protocol::log::LogRecord],
    reason: ultraspot_protocol::signed::Rejection,
) -> Option<u64> {
    swarm::summary_in(records)?.signatures.map(|s| s.rejected(reason))
}

/// Waits until `n` messages have arrived on `rx` or `within` has passed; returns what came.
pub async fn collect<T>(
    rx: &mut tokio::sync::mpsc::UnboundedReceiver<T>,
    n: usize,
    within: Duration,
) -> Vec<T> {
    let mut got = Vec::new();
    let _ = tokio::time::timeout(within, async {
        while got.len() < n {
            match rx.recv().await {
                Some(item) => got.push(item),
                None => break,
            }
        }
    })
    .await;
    got
}

/// Every record of a flight log; empty when there is no file (an agent that never started).
/// A malformed line fails the test: agents write nothing a reader refuses. Only the last line
/// of a log without its line end may be cut short (the agent was killed while writing it).
pub fn read_flight_log(path: &Path) -> Vec<ultraspot_protocol::log::LogRecord> {
    let Ok(bytes) = std::fs::read(path) else { return Vec::new() };
    let complete = bytes.last().is_none_or(|b| *b == b'\n');
    let results: Vec<_> = ultraspot_protocol::log::LogReader::new(bytes.as_slice()).collect();
    let last = results.len();
    results
        .into_iter()
        .enumerate()
        .filter_map(|(i, r)| match r {
            Ok(record) => Some(record),
            Err(_) if !complete && i + 1 == last => None,
            Err(e) => panic!("{}: {e}", path.display()),
        })
        .collect()
}

#[cfg(test)]
mod port_tests {
    use super::*;

    #[test]
    fn listener_ports_are_below_the_range_outgoing_connections_draw_from() {
        let ports: Vec<u16> = (0..50).map(|_| free_port()).collect();
        let ephemeral = ephemeral_start();
        assert!(ports.iter().all(|&p| u32::from(p) >= FIRST_PORT && u32::from(p) < ephemeral), "{ports:?}");
        let mut distinct = ports.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), ports.len(), "one process never gets a port twice: {ports:?}");
    }
}
