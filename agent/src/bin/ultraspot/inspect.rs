//! `ultraspot inspect`: what a flight log holds, per UAV and device.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufRead, BufReader};
use std::path::Path;

use anyhow::{Context, bail};
use ultraspot_protocol::log::{LogError, LogReader, LogRecord};
use ultraspot_protocol::{CommonTime, DeviceId, UavId};

/// Errors printed in full before the rest are only counted.
const ERRORS_SHOWN: usize = 10;

pub fn run(path: &Path, strict: bool) -> anyhow::Result<()> {
    let reader: Box<dyn BufRead> = if path == Path::new("-") {
        Box::new(BufReader::new(io::stdin()))
    } else {
        let file = File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        Box::new(BufReader::new(file))
    };
    let mut summary = Summary::default();
    for result in LogReader::new(reader) {
        summary.add(result);
    }
    print!("{}", summary.render(&path.display().to_string()));
    if summary.errors > 0 && strict {
        bail!("{} malformed line(s) in {}", summary.errors, path.display());
    }
    Ok(())
}

/// Per-device statistics.
#[derive(Default)]
struct Device {
    samples: u64,
    first_seq: Option<u32>,
    last_seq: u32,
    rssi_sum_dbm: f64,
    rssi_min_dbm: f64,
    rssi_max_dbm: f64,
}

impl Device {
    fn add(&mut self, seq: u32, rssi_dbm: f64) {
        if self.first_seq.is_none() {
            self.first_seq = Some(seq);
            self.rssi_min_dbm = rssi_dbm;
            self.rssi_max_dbm = rssi_dbm;
        }
        self.last_seq = seq;
        self.samples += 1;
        self.rssi_sum_dbm += rssi_dbm;
        self.rssi_min_dbm = self.rssi_min_dbm.min(rssi_dbm);
        self.rssi_max_dbm = self.rssi_max_dbm.max(rssi_dbm);
    }

    /// Share of reports missing between the first and last sequence number seen.
    fn loss(&self) -> f64 {
        let expected = self.first_seq.map_or(0, |first| u64::from(self.last_seq.wrapping_sub(first)) + 1);
        if expected == 0 { 0.0 } else { 1.0 - self.samples as f64 / expected as f64 }
    }
}

/// One schedule's life: how often each event happened, in the order they first did.
#[derive(Default)]
struct Life {
    events: Vec<(&'static str, u64)>,
    last_epoch: u32,
}

#[derive(Default)]
struct Summary {
    counts: BTreeMap<&'static str, u64>,
    devices: BTreeMap<(UavId, DeviceId), Device>,
    span: Option<(CommonTime, CommonTime)>,
    meta: Vec<String>,
    truths: Vec<String>,
    spots: BTreeMap<String, String>,
    schedules: BTreeMap<String, Life>,
    fired: Vec<String>,
    errors: u64,
    shown_errors: Vec<String>,
}

impl Summary {
    fn add(&mut self, result: Result<LogRecord, LogError>) {
        let record = match result {
            Ok(r) => r,
            Err(e) => {
                self.errors += 1;
                if self.shown_errors.len() < ERRORS_SHOWN {
                    self.shown_errors.push(e.to_string());
                }
                return;
            }
        };
        let (kind, time) = match &record {
            LogRecord::Meta(m) => {
                self.meta.push(format!(
                    "log version {}, λ = {:.5} m, origin {:.6}° {:.6}° {:.1} m, UAVs [{}], {} devices",
                    m.version,
                    m.lambda_m,
                    m.origin.lat_deg,
                    m.origin.lon_deg,
                    m.origin.alt_m,
                    m.uavs.iter().map(UavId::as_str).collect::<Vec<_>>().join(", "),
                    m.devices.len()
                ));
                ("meta", None)
            }
            LogRecord::Pose(p) => ("pose", Some(p.time)),
            LogRecord::Gnss(g) => ("gnss", Some(g.time)),
            LogRecord::Wiwi(w) => {
                self.devices.entry((w.uav.clone(), w.device.clone())).or_default().add(w.seq, w.rssi_dbm);
                ("wiwi", Some(w.time))
            }
            LogRecord::Spot(s) => {
                self.spots.insert(
                    format!("{}/{}", s.owner, s.spot),
                    format!(
                        "half-width {:.2} m, range {:.2} m, epoch {}",
                        s.half_width_m,
                        s.range_m(),
                        s.epoch
                    ),
                );
                ("spot", None)
            }
            LogRecord::Truth(t) => {
                self.truths.push(format!(
                    "{} in {}/{}: enters {}, leaves {} ({:.3} s inside)",
                    t.uav,
                    t.spot.owner,
                    t.spot.spot,
                    t.entry_time,
                    t.exit_time,
                    t.exit_time.secs_since(t.entry_time)
                ));
                ("truth", None)
            }
            LogRecord::Devices(_) => ("devices", None),
            LogRecord::Estimate(e) => ("estimate", Some(e.time)),
            LogRecord::Schedule(r) => {
                let step = r.change.step();
                let event = r.change.event();
                let life = self.schedules.entry(step.schedule.to_string()).or_default();
                match life.events.iter_mut().find(|(e, _)| *e == event) {
                    Some((_, n)) => *n += 1,
                    None => life.events.push((event, 1)),
                }
                life.last_epoch = life.last_epoch.max(step.epoch);
                ("schedule", Some(r.time))
            }
            LogRecord::Request(r) => ("request", Some(r.time)),
            LogRecord::Armed(r) => ("armed", Some(r.time)),
            LogRecord::Fired(e) => {
                self.fired.push(format!(
                    "{} {:?} {} at {} ({:+.3} ms late)",
                    e.uav,
                    e.edge,
                    e.schedule,
                    e.actual_time,
                    e.lateness_ns() as f64 / 1e6
                ));
                ("fired", Some(e.actual_time))
            }
            LogRecord::Peer(r) => ("peer", Some(r.time)),
            LogRecord::Summary(_) => ("summary", None),
        };
        *self.counts.entry(kind).or_default() += 1;
        if let Some(t) = time {
            let (lo, hi) = self.span.get_or_insert((t, t));
            *lo = (*lo).min(t);
            *hi = (*hi).max(t);
        }
    }

    fn render(&self, name: &str) -> String {
        let mut out = format!("{name}\n");
        for m in &self.meta {
            out += &format!("  meta: {m}\n");
        }
        let counts: Vec<String> = self.counts.iter().map(|(k, n)| format!("{n} {k}")).collect();
        out += &format!("  records: {}\n", if counts.is_empty() { "none".into() } else { counts.join(", ") });
        if let Some((lo, hi)) = self.span {
            out += &format!("  time: {lo} … {hi} ({:.3} s)\n", hi.secs_since(lo));
        }
        if !self.devices.is_empty() {
            out += "  Wi-Wi devices:\n    uav          device   samples   loss   RSSI mean   min     max (dBm)\n";
            for ((uav, dev), d) in &self.devices {
                out += &format!(
                    "    {:<12} {:<8} {:>7} {:>6.1}%  {:>8.1} {:>7.1} {:>7.1}\n",
                    uav.as_str(),
                    dev.as_str(),
                    d.samples,
                    100.0 * d.loss(),
                    d.rssi_sum_dbm / d.samples as f64,
                    d.rssi_min_dbm,
                    d.rssi_max_dbm
                );
            }
        }
        for (spot, s) in &self.spots {
            out += &format!("  spot {spot}: {s}\n");
        }
        for t in &self.truths {
            out += &format!("  truth: {t}\n");
        }
        for (schedule, life) in &self.schedules {
            let events: Vec<String> = life.events.iter().map(|(e, n)| format!("{e} {n}")).collect();
            out += &format!("  schedule {schedule}: {}; last epoch {}\n", events.join(", "), life.last_epoch);
        }
        for f in &self.fired {
            out += &format!("  fired: {f}\n");
        }
        if self.errors > 0 {
            out += &format!("  {} malformed line(s):\n", self.errors);
            for e in &self.shown_errors {
                out += &format!("    {e}\n");
            }
            if self.errors as usize > self.shown_errors.len() {
                out += &format!("    … and {} more\n", self.errors as usize - self.shown_errors.len());
            }
        }
        out
    }
}
