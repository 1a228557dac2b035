//! Tables, the machine they were measured on, and the sections of BENCHMARKS.md.

use std::fmt::Write as _;
use std::path::Path;

/// One benchmark's result: a title, notes that say what was measured and how, one table.
pub struct Section {
    /// Names the section in BENCHMARKS.md, so that a re-run replaces only its own.
    pub key: &'static str,
    pub title: String,
    pub notes: Vec<String>,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Each target with its verdict, e.g. "agent p99 ≤ 1.5 × raw: met (1.1×)".
    pub verdicts: Vec<String>,
}

impl Section {
    pub fn new(key: &'static str, title: &str, header: &[&str]) -> Self {
        Section {
            key,
            title: title.to_owned(),
            notes: Vec::new(),
            header: header.iter().map(|h| (*h).to_owned()).collect(),
            rows: Vec::new(),
            verdicts: Vec::new(),
        }
    }

    pub fn render(&self, command: &str, machine: &Machine) -> String {
        let mut out = format!("### {}\n\n```sh\n{command}\n```\n\n{}\n\n", self.title, machine.describe());
        let _ = writeln!(out, "| {} |", self.header.join(" | "));
        let _ = writeln!(out, "|{}", "---|".repeat(self.header.len()));
        for row in &self.rows {
            let _ = writeln!(out, "| {} |", row.join(" | "));
        }
        if !self.verdicts.is_empty() {
            out.push('\n');
            for v in &self.verdicts {
                let _ = writeln!(out, "- {v}");
            }
        }
        for note in &self.notes {
            let _ = write!(out, "\n{note}\n");
        }
        out
    }
}

/// "met" or "not met", for a verdict line.
pub fn met(ok: bool) -> &'static str {
    if ok { "**met**" } else { "**not met**" }
}

/// The machine at the start of a run: cores, CPU model, load.
pub struct Machine {
    cores: usize,
    model: String,
    load: String,
    date: String,
}

impl Machine {
    pub fn now() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let model = cpuinfo
            .lines()
            .find_map(|l| l.strip_prefix("model name"))
            .and_then(|l| l.split_once(':'))
            .map_or_else(|| "unknown CPU".to_owned(), |(_, m)| m.trim().to_owned());
        let load = std::fs::read_to_string("/proc/loadavg")
            .ok()
            .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
            .unwrap_or_else(|| "unknown".to_owned());
        let date = std::process::Command::new("date")
            .args(["-u", "+%Y-%m-%d %H:%M UTC"])
            .output()
            .ok()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
            .unwrap_or_default();
        Machine { cores: std::thread::available_parallelism().map_or(0, usize::from), model, load, date }
    }

    fn describe(&self) -> String {
        format!(
            "Measured {} on {} cores ({}), shared with other work: load average {} at the start.",
            self.date, self.cores, self.model, self.load
        )
    }
}

/// How this run was started, as a command to paste: the release build's cargo invocation.
pub fn command_line() -> String {
    let args: Vec<String> = std::env::args().skip(1).collect();
    format!("cargo run --release -p ultraspot-tests --bin ultraspot-bench -- {}", args.join(" "))
}

/// Nanoseconds as a µs table cell.
pub fn us(ns: i64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

const PREAMBLE: &str = "# Benchmarks\n\n\
Every table below was produced by the command above it, on the machine it names, with the \
release build (`ultraspot-bench` in `tests/`, see `tests/src/bin/ultraspot-bench/`). Each \
section is rewritten by its own command only.\n";

/// Replaces the section `key` of the file at `path` (between its markers), or appends it.
pub fn write_section(path: &Path, key: &str, text: &str) -> std::io::Result<()> {
    let existing = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => PREAMBLE.to_owned(),
        Err(e) => return Err(e),
    };
    let (open, close) = (format!("<!-- bench:{key} -->"), format!("<!-- /bench:{key} -->"));
    let block = format!("{open}\n{text}{close}");
    let updated = match (existing.find(&open), existing.find(&close)) {
        (Some(start), Some(end)) if end > start => {
            format!("{}{block}{}", &existing[..start], &existing[end + close.len()..])
        }
        _ => format!("{}\n{block}\n", existing.trim_end()),
    };
    std::fs::write(path, updated)
}
