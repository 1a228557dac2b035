//! The agent's own flight log (`[log] file`, `--log`): an agent replaying a log writes what it
//! measured, what it published about itself, and its counters at the stop, in records a
//! reader takes back without an error.

use std::path::PathBuf;
use std::time::Duration;

use ultraspot_agent::config::{AgentConfig, Overrides};
use ultraspot_agent::runtime::RunReport;
use ultraspot_protocol::log::{LogReader, LogRecord, LogWriter, MASTER_DEVICE};
use ultraspot_protocol::time::NANOS_PER_SEC;
use ultraspot_protocol::{CommonTime, DeviceId, Enu, FixKind, Pose, Quaternion, UavId, WiWiSample};

const T0: CommonTime = CommonTime(1_735_689_600 * NANOS_PER_SEC);

fn uav(id: &str) -> UavId {
    UavId::new(id).unwrap_or_else(|e| panic!("{e}"))
}

fn dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ultraspot-agent-flight-log-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    dir
}

/// Ten poses of b, 100 ms apart, flying east at 1 m/s, and a Wi-Wi report from its device
/// `w1` after each.
fn replayed() -> Vec<LogRecord> {
    let mut records = Vec::new();
    for i in 0..10 {
        let time = T0 + i * NANOS_PER_SEC / 10;
        records.push(LogRecord::Pose(Pose {
            uav: uav("b"),
            time,
            position: Enu::new(i as f64 * 0.1, 0.0, 50.0),
            orientation: Quaternion::IDENTITY,
            velocity: Enu::new(1.0, 0.0, 0.0),
            fix: FixKind::Rtk,
        }));
        records.push(LogRecord::Wiwi(WiWiSample {
            uav: uav("b"),
            device: DeviceId::new("w1").unwrap_or_else(|e| panic!("{e}")),
            peer: uav("a"),
            seq: i as u32,
            time: time + 1_000_000,
            phase_rad: 0.5,
            rssi_dbm: -60.0,
        }));
    }
    records
}

/// Replays [`replayed`] through an agent with `[log] measurements = {measurements}` for 2 s;
/// returns its flight log and its run report.
async fn fly(name: &str, measurements: bool) -> (Vec<LogRecord>, RunReport) {
    let dir = dir(name);
    let input = dir.join("input.jsonl");
    let mut writer = LogWriter::new(Vec::new());
    for record in replayed() {
        writer.write(&record).unwrap_or_else(|e| panic!("{e}"));
    }
    std::fs::write(&input, writer.into_inner()).unwrap_or_else(|e| panic!("{e}"));
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or_else(|e| panic!("{e}"));
    let toml = format!(
        r#"
uav = "b"
master = {{ forward = 0.0, left = 0.0, up = -0.1 }}

[route]
waypoints = [[0, 0, 50], [100, 0, 50]]
speed_m_s = 1.0

[[device]]
id = "w1"
peer = "a"
offset = {{ forward = 0.3, left = 0.3, up = -0.1 }}

[source.replay]
log = {input:?}
speed = 0.0

[zenoh]
mode = "peer"
listen = ["tcp/127.0.0.1:{port}"]
multicast_scouting = false

[log]
file = "flight.jsonl"
measurements = {measurements}
"#
    );
    let path = dir.join("agent.toml");
    std::fs::write(&path, toml).unwrap_or_else(|e| panic!("{e}"));
    let config = AgentConfig::load(&path, &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(config.log.file.as_deref(), Some(dir.join("flight.jsonl").as_path()), "relative to the file");
    let report = ultraspot_agent::runtime::run(config, tokio::time::sleep(Duration::from_secs(2)))
        .await
        .unwrap_or_else(|e| panic!("{e}"));

    let file = std::fs::File::open(dir.join("flight.jsonl")).unwrap_or_else(|e| panic!("{e}"));
    let records: Vec<LogRecord> = LogReader::new(std::io::BufReader::new(file))
        .map(|r| r.unwrap_or_else(|e| panic!("every line reads back: {e}")))
        .collect();
    (records, report)
}

fn count(records: &[LogRecord], kind: fn(&LogRecord) -> bool) -> usize {
    records.iter().filter(|r| kind(r)).count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replaying_agent_logs_what_it_measured_and_its_counters_at_the_stop() {
    let (records, report) = fly("all", true).await;
    let LogRecord::Meta(meta) = &records[0] else { panic!("the log opens with meta: {:?}", records[0]) };
    assert_eq!(meta.uavs, [uav("b")]);
    let devices: Vec<&str> = meta.devices.iter().map(|d| d.device.as_str()).collect();
    assert_eq!(devices, [MASTER_DEVICE, "w1"], "its master and its slave, with their mounts");
    let count = |kind: fn(&LogRecord) -> bool| count(&records, kind);
    assert_eq!(
        count(|r| matches!(r, LogRecord::Pose(p) if p.uav.as_str() == "b")),
        10,
        "every pose it published"
    );
    assert_eq!(count(|r| matches!(r, LogRecord::Wiwi(_))), 10, "every Wi-Wi report");
    assert!(
        count(|r| matches!(r, LogRecord::Devices(d) if d.uav.as_str() == "b")) >= 1,
        "the devices it published"
    );
    let Some(LogRecord::Summary(summary)) = records.last() else { panic!("the log ends with the summary") };
    let summary: RunReport = serde_json::from_value(summary.clone()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(summary, RunReport { log_errors: 0, ..report.clone() }, "the counters the run reported");
    assert!(summary.run_ms >= 2_000, "it ran until the 2 s shutdown: {} ms", summary.run_ms);
    assert_eq!((summary.poses, summary.wiwi_samples), (10, 10));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_decisions_only_log_leaves_the_measurements_out_and_keeps_the_rest() {
    let (records, report) = fly("decisions", false).await;
    assert!(matches!(records.first(), Some(LogRecord::Meta(_))), "{:?}", records.first());
    let measured =
        count(&records, |r| matches!(r, LogRecord::Pose(_) | LogRecord::Gnss(_) | LogRecord::Wiwi(_)));
    assert_eq!(measured, 0, "no pose, fix or Wi-Wi report");
    assert!(
        count(&records, |r| matches!(r, LogRecord::Devices(_))) >= 1,
        "its devices are a decision's input"
    );
    let Some(LogRecord::Summary(summary)) = records.last() else { panic!("the log ends with the summary") };
    let summary: RunReport = serde_json::from_value(summary.clone()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((summary.poses, summary.wiwi_samples), (report.poses, report.wiwi_samples));
    assert_eq!(summary.poses, 10, "the agent still measured them all");
}
