//! Per-UAV flight logs in the JSON Lines format of SPEC §6.
//!
//! Each UAV's log holds what its agent would have seen: the `meta` record, every `spot`
//! announcement, every UAV's `pose` and `gnss` (shared over the swarm, as the paper's drone
//! mapper shares positions), but only its own `wiwi` reports and its own `truth` passes.

use std::fs::File;
use std::io::{self, BufReader, BufWriter};
use std::path::{Path, PathBuf};

use ultraspot_protocol::UavId;
use ultraspot_protocol::log::{LogError, LogReader, LogRecord, LogWriter};

use crate::simulation::record_uav;

/// Whether `record` belongs in the log of `uav`.
pub fn belongs_to(record: &LogRecord, uav: &UavId) -> bool {
    match record {
        LogRecord::Meta(_) | LogRecord::Pose(_) | LogRecord::Gnss(_) | LogRecord::Spot(_) => true,
        // Wi-Wi reports, truth and an agent's own records: the UAV's alone.
        _ => record_uav(record) == Some(uav),
    }
}

/// The log file of `uav` in `dir`.
pub fn log_path(dir: &Path, uav: &UavId) -> PathBuf {
    dir.join(format!("{}.jsonl", uav.as_str()))
}

/// One open log file per UAV.
pub struct LogSet {
    logs: Vec<(UavId, LogWriter<BufWriter<File>>)>,
}

impl LogSet {
    /// Creates `dir` and one `<uav>.jsonl` per UAV in it, replacing older logs.
    pub fn create(dir: &Path, uavs: &[UavId]) -> io::Result<LogSet> {
        std::fs::create_dir_all(dir)?;
        let logs = uavs
            .iter()
            .map(|uav| Ok((uav.clone(), LogWriter::new(BufWriter::new(File::create(log_path(dir, uav))?)))))
            .collect::<io::Result<_>>()?;
        Ok(LogSet { logs })
    }

    /// Appends `record` to every log it belongs in.
    pub fn write(&mut self, record: &LogRecord) -> io::Result<()> {
        for (uav, log) in &mut self.logs {
            if belongs_to(record, uav) {
                log.write(record)?;
            }
        }
        Ok(())
    }

    pub fn finish(mut self) -> io::Result<()> {
        self.logs.iter_mut().try_for_each(|(_, log)| log.flush())
    }
}

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot open {path}: {source}")]
    Open { path: PathBuf, source: io::Error },
    /// The error carries the 1-based line number.
    #[error("{path}: {source}")]
    Record { path: PathBuf, source: LogError },
}

/// Every record of the JSON Lines log at `path`, any writer's; stops at the first bad line.
pub fn read_log(path: &Path) -> Result<Vec<LogRecord>, ReadError> {
    let file = File::open(path).map_err(|source| ReadError::Open { path: path.to_owned(), source })?;
    LogReader::new(BufReader::new(file))
        .collect::<Result<_, _>>()
        .map_err(|source| ReadError::Record { path: path.to_owned(), source })
}
