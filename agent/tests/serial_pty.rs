//! The serial source against a real pseudo-terminal pair made by `socat`: good lines arrive,
//! garbage, partial, oversized and corrupt lines are counted, and a port that disappears (socat
//! stopped) is reopened when it comes back (socat started again on the same names).
//!
//! Needs `socat` (`apt-get install -y socat`); without it the test fails, it never skips.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use tokio::time::timeout;
use ultraspot_agent::source::{PortCounters, PortSpec, SerialSettings, SerialSource, Source, SourceEvent};
use ultraspot_protocol::serial::{FramerCounters, MAX_LINE_BYTES, SerialReport};
use ultraspot_protocol::{CommonTime, DeviceId, UavId};

/// Longest any wait may take before the test fails instead of hanging.
const PATIENCE: Duration = Duration::from_secs(10);

/// A socat process joining two pseudo-terminals, reachable as `dir/a` (the device side, which
/// the test writes) and `dir/b` (the agent side).
struct Socat {
    child: Child,
}

impl Socat {
    fn start(dir: &Path) -> Socat {
        let end = |name: &str| format!("pty,raw,echo=0,link={}", dir.join(name).display());
        let child = Command::new("socat")
            .args(["-d", "-d", &end("a"), &end("b")])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("this test needs socat (apt-get install -y socat): {e}"));
        let socat = Socat { child };
        wait_for("socat to create its pty links", || dir.join("a").exists() && dir.join("b").exists());
        socat
    }

    /// Stops socat by its pid with SIGTERM, so it removes its links as an unplugged USB adapter
    /// removes its device node.
    fn stop(mut self) {
        let pid = self.child.id().to_string();
        let status = Command::new("kill").args(["-TERM", &pid]).status();
        assert!(status.is_ok_and(|s| s.success()), "kill -TERM {pid} failed");
        let _ = self.child.wait();
    }
}

impl Drop for Socat {
    fn drop(&mut self) {
        // Only reached when a test failed before `stop`: do not leave socat behind.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[track_caller]
fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let started = Instant::now();
    while !done() {
        assert!(started.elapsed() < PATIENCE, "waited {PATIENCE:?} for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn id<T>(make: fn(String) -> Result<T, ultraspot_protocol::IdError>, s: &str) -> T {
    make(s.to_owned()).unwrap_or_else(|e| panic!("{e}"))
}

fn line(device: &str, seq: u32) -> String {
    let report = SerialReport {
        device: id(DeviceId::new, device),
        seq,
        time: CommonTime(1_735_689_600_000_000_000 + i64::from(seq) * 50_000_000),
        phase_rad: 0.5,
        rssi_dbm: -60.0,
    };
    report.to_line()
}

fn device_side(dir: &Path) -> File {
    OpenOptions::new().write(true).open(dir.join("a")).unwrap_or_else(|e| panic!("cannot open the pty: {e}"))
}

/// The seqs of the next `n` samples.
async fn receive(source: &mut SerialSource, n: usize) -> Vec<u32> {
    let mut seqs = Vec::new();
    while seqs.len() < n {
        match timeout(PATIENCE, source.next()).await {
            Ok(Some(SourceEvent::WiWi(sample))) => seqs.push(sample.seq),
            Ok(other) => panic!("expected a Wi-Wi sample, got {other:?}"),
            Err(_) => panic!("only {seqs:?} of {n} samples within {PATIENCE:?}"),
        }
    }
    seqs
}

fn port(source: &SerialSource) -> PortCounters {
    source.counters().into_iter().next().unwrap_or_else(|| panic!("the source has one port"))
}

#[tokio::test]
async fn the_serial_source_survives_noise_and_an_unplugged_port() {
    let dir = std::env::temp_dir().join(format!("ultraspot-pty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let socat = Socat::start(&dir);
    let settings = SerialSettings {
        backoff_min: Duration::from_millis(50),
        backoff_max: Duration::from_millis(400),
        read_timeout: Duration::from_millis(50),
        ..SerialSettings::default()
    };
    let spec = PortSpec { path: dir.join("b"), device: id(DeviceId::new, "w1"), peer: id(UavId::new, "a") };
    let mut source = SerialSource::open(id(UavId::new, "b"), vec![spec], settings);
    // The port flushes its input when it opens: write only once it is open.
    wait_for("the port to open", || port(&source).connected);

    let mut device = device_side(&dir);
    let oversized = format!("${}\r\n", "A".repeat(200));
    let corrupt = line("w1", 5).replace("*", "0*");
    let stream = [
        "boot banner\r\n".to_owned(), // 13 bytes before any '$': garbage
        line("w1", 1),
        line("w1", 2),
        "$WIWI,w1,3,10".to_owned(), // cut short by the next '$': partial
        line("w1", 4),
        oversized,     // 128 bytes buffered, then overflow: 72 'A' and "\r\n" are garbage
        corrupt,       // checksum mismatch: bad
        line("w2", 6), // a good report of another device: dropped
        line("w1", 7),
    ];
    device.write_all(stream.concat().as_bytes()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(receive(&mut source, 4).await, [1, 2, 4, 7]);
    wait_for("the counters of the first batch", || port(&source).framer.reports == 5);
    let garbage = 13 + (200 - MAX_LINE_BYTES as u64) + 2;
    let counters = port(&source);
    assert_eq!(
        counters.framer,
        FramerCounters {
            reports: 5,
            bad_lines: 1,
            oversized_lines: 1,
            partial_lines: 1,
            garbage_bytes: garbage
        }
    );
    assert_eq!((counters.other_device_reports, counters.reopens), (1, 0));

    // Unplug in the middle of a line: the half line is lost and counted as partial.
    device.write_all(b"$WIWI,w1,8,1").unwrap_or_else(|e| panic!("{e}"));
    std::thread::sleep(Duration::from_millis(200));
    drop(device);
    socat.stop();
    wait_for("the source to notice the unplug", || !port(&source).connected);
    assert_eq!(port(&source).framer.partial_lines, 2);

    // Plug back in: socat again on the same link names.
    let socat = Socat::start(&dir);
    wait_for("the port to reopen", || port(&source).connected);
    let mut device = device_side(&dir);
    device.write_all((line("w1", 9) + &line("w1", 10)).as_bytes()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(receive(&mut source, 2).await, [9, 10]);
    wait_for("the counters of the second batch", || port(&source).framer.reports == 7);
    let counters = port(&source);
    assert_eq!((counters.reopens, counters.framer.partial_lines, counters.framer.bad_lines), (1, 2, 1));

    drop(device);
    drop(source);
    socat.stop();
    let _ = std::fs::remove_dir_all(&dir);
}
