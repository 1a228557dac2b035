//! Counts over a record stream: what a `simulate` run prints and a runner can check.

use std::collections::BTreeMap;
use std::fmt;

use ultraspot_protocol::log::{LogRecord, Truth};
use ultraspot_protocol::{CommonTime, DeviceId, UavId};

/// Reports of one device.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DeviceCounts {
    /// Reports received.
    pub received: u64,
    pub first_seq: Option<u32>,
    pub last_seq: u32,
    /// Sum of RSSI of the received reports, dBm (for the mean).
    rssi_sum_dbm: f64,
}

impl DeviceCounts {
    /// Share of the reports between the first and the last received seq that are missing.
    pub fn loss_rate(&self) -> f64 {
        let Some(first) = self.first_seq else { return 1.0 };
        let span = u64::from(self.last_seq.wrapping_sub(first)) + 1;
        1.0 - self.received as f64 / span as f64
    }

    /// Mean RSSI of the received reports, dBm.
    pub fn mean_rssi_dbm(&self) -> f64 {
        self.rssi_sum_dbm / self.received.max(1) as f64
    }
}

/// Totals of one run.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Scenario time 0: the times printed are seconds from it.
    pub start: CommonTime,
    pub records: u64,
    pub poses: u64,
    pub fixes: u64,
    pub spots: u64,
    pub devices: BTreeMap<(UavId, DeviceId), DeviceCounts>,
    pub truth: Vec<Truth>,
    /// Time of the first and of the last timed record.
    pub span: Option<(CommonTime, CommonTime)>,
}

impl Summary {
    /// An empty summary of a run that starts at `start` (see `Simulation::span`).
    pub fn new(start: CommonTime) -> Summary {
        Summary {
            start,
            records: 0,
            poses: 0,
            fixes: 0,
            spots: 0,
            devices: BTreeMap::new(),
            truth: Vec::new(),
            span: None,
        }
    }

    pub fn observe(&mut self, record: &LogRecord) {
        self.records += 1;
        let time = match record {
            LogRecord::Meta(_) => None,
            LogRecord::Pose(p) => {
                self.poses += 1;
                Some(p.time)
            }
            LogRecord::Gnss(g) => {
                self.fixes += 1;
                Some(g.time)
            }
            LogRecord::Spot(_) => {
                self.spots += 1;
                None
            }
            LogRecord::Wiwi(w) => {
                let counts = self.devices.entry((w.uav.clone(), w.device.clone())).or_default();
                counts.received += 1;
                counts.first_seq.get_or_insert(w.seq);
                counts.last_seq = w.seq;
                counts.rssi_sum_dbm += w.rssi_dbm;
                Some(w.time)
            }
            LogRecord::Truth(t) => {
                self.truth.push(t.clone());
                None
            }
            other => other.time(),
        };
        if let Some(t) = time {
            self.span = Some(self.span.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
        }
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let duration = self.span.map_or(0.0, |(_, end)| end.secs_since(self.start));
        writeln!(
            f,
            "duration {duration:.1} s, {} records ({} pose, {} gnss/rtk, {} spot)",
            self.records, self.poses, self.fixes, self.spots
        )?;
        for ((uav, device), c) in &self.devices {
            writeln!(
                f,
                "  {}/{}: {} reports, loss {:.1} %, mean RSSI {:.1} dBm",
                uav.as_str(),
                device.as_str(),
                c.received,
                100.0 * c.loss_rate(),
                c.mean_rssi_dbm()
            )?;
        }
        let start = self.start;
        for t in &self.truth {
            writeln!(
                f,
                "  truth {} in {}/{}: entry {:.6} s, exit {:.6} s ({:.3} s inside)",
                t.uav.as_str(),
                t.spot.owner.as_str(),
                t.spot.spot.as_str(),
                t.entry_time.secs_since(start),
                t.exit_time.secs_since(start),
                t.exit_time.secs_since(t.entry_time)
            )?;
        }
        Ok(())
    }
}
