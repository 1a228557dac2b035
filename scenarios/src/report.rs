//! The accuracy report: per variant and method, the spread of the errors, with the paper's
//! measured numbers beside them. One [`Report`] renders as `report.json`, `report.md` and the
//! terminal table; the three come from the same [`Report::table`] cells.

use std::fmt::Write as _;

use serde::Serialize;
use ultraspot_agent::estimation::Scenario as PassKind;

use crate::evaluation::{Method, PassEvaluation};
use crate::score::Spread;

/// What the paper measured (§IV-B, Fig. 16 and Fig. 18) for one scenario and method.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperNumbers {
    /// Entry-time error, ms.
    pub entry_ms: Option<f64>,
    /// Exit-time error, ms.
    pub exit_ms: Option<f64>,
    /// Entry-position error, cm.
    pub entry_position_cm: Option<f64>,
    /// Estimated width, m (the true one was 1.578 m).
    pub width_m: Option<f64>,
    /// Where the numbers come from.
    pub source: &'static str,
}

/// GNSS was "approximately 40.5 times" worse than Wi-Wi's 54 ms in scenario 1.
const PAPER_GNSS_FACTOR: f64 = 40.5;

impl PaperNumbers {
    /// The paper's numbers for `method` in a pass of `kind`, if it reported any.
    pub fn of(kind: PassKind, method: Method) -> Option<PaperNumbers> {
        let none = PaperNumbers {
            entry_ms: None,
            exit_ms: None,
            entry_position_cm: None,
            width_m: None,
            source: "",
        };
        Some(match (kind, method) {
            (PassKind::OwnerHovering, Method::Paper) => PaperNumbers {
                entry_ms: Some(54.0),
                entry_position_cm: Some(37.16),
                width_m: Some(1.2064),
                source: "Fig. 16 scenario 1 (54 ms); Fig. 18 GS pass (37.16 cm, 1.2064 m of 1.578 m)",
                ..none
            },
            (PassKind::OwnerHovering, Method::Rtk) => {
                PaperNumbers { entry_ms: Some(78.0), source: "Fig. 16 scenario 1", ..none }
            }
            (PassKind::OwnerHovering, Method::Gnss) => PaperNumbers {
                entry_ms: Some(54.0 * PAPER_GNSS_FACTOR),
                source: "Fig. 16 scenario 1: ≈ 40.5 × Wi-Wi",
                ..none
            },
            (PassKind::CounterDirectional, Method::Paper) => {
                PaperNumbers { exit_ms: Some(518.0), source: "Fig. 16 scenario 2 (exit)", ..none }
            }
            (PassKind::CounterDirectional, Method::Rtk) => {
                PaperNumbers { exit_ms: Some(108.0), source: "Fig. 16 scenario 2 (exit)", ..none }
            }
            _ => return None,
        })
    }
}

/// One method on one variant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    pub variant: String,
    /// `scenario-1` (owner hovers) or `scenario-2` (counter-directional).
    pub scenario: &'static str,
    pub method: Method,
    /// Passes the method predicted at the start instant.
    pub n: usize,
    /// Passes evaluated.
    pub passes: usize,
    /// |entry error|, ms.
    pub entry_ms: Option<Spread>,
    /// |exit error|, ms.
    pub exit_ms: Option<Spread>,
    /// Median signed entry error, ms (negative: early).
    pub entry_bias_ms: Option<f64>,
    /// Entry-position error, cm.
    pub entry_position_cm: Option<Spread>,
    /// Estimated width, m.
    pub width_m: Option<Spread>,
    /// Median true width, m.
    pub true_width_m: Option<f64>,
    pub paper: Option<PaperNumbers>,
}

/// A whole report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub scenario: String,
    /// The loss override of the run (share of lost reports on a clear link), if any.
    pub loss: Option<f64>,
    pub seeds: usize,
    pub rows: Vec<Row>,
}

/// Names of the columns of [`Report::table`].
pub const COLUMNS: [&str; 10] = [
    "variant",
    "method",
    "n",
    "entry ms med/p90",
    "exit ms med/p90",
    "entry bias ms",
    "entry pos cm med/p90",
    "width m (true)",
    "paper entry/exit ms",
    "paper pos cm / width m",
];

impl Report {
    /// Summarises `passes` (variant label, pass) of scenario file `scenario`.
    pub fn new<'a>(
        scenario: &str,
        loss: Option<f64>,
        seeds: usize,
        variants: impl IntoIterator<Item = (&'a str, Vec<&'a PassEvaluation>)>,
    ) -> Report {
        let mut rows = Vec::new();
        for (variant, passes) in variants {
            let Some(kind) = passes.first().map(|p| p.kind) else { continue };
            for method in Method::ALL {
                let scores: Vec<_> =
                    passes.iter().filter_map(|p| p.method(method).and_then(|m| m.score)).collect();
                rows.push(Row {
                    variant: variant.to_owned(),
                    scenario: match kind {
                        PassKind::OwnerHovering => "scenario-1",
                        PassKind::CounterDirectional => "scenario-2",
                    },
                    method,
                    n: scores.len(),
                    passes: passes.len(),
                    entry_ms: Spread::of(scores.iter().map(|s| s.entry_error_ms.abs())),
                    exit_ms: Spread::of(scores.iter().map(|s| s.exit_error_ms.abs())),
                    entry_bias_ms: Spread::of(scores.iter().map(|s| s.entry_error_ms)).map(|s| s.median),
                    entry_position_cm: Spread::of(scores.iter().map(|s| s.entry_position_cm)),
                    width_m: Spread::of(scores.iter().map(|s| s.width_m)),
                    true_width_m: Spread::of(passes.iter().map(|p| p.true_width_m)).map(|s| s.median),
                    paper: PaperNumbers::of(kind, method),
                });
            }
        }
        Report { scenario: scenario.to_owned(), loss, seeds, rows }
    }

    /// The cells of the summary table, one row per [`Row`], in [`COLUMNS`] order.
    pub fn table(&self) -> Vec<[String; COLUMNS.len()]> {
        let pair = |s: Option<crate::score::Spread>, digits: usize| {
            s.map_or("–".to_owned(), |s| format!("{:.digits$} / {:.digits$}", s.median, s.p90))
        };
        let maybe = |v: Option<f64>, digits: usize| v.map_or("–".to_owned(), |v| format!("{v:.digits$}"));
        self.rows
            .iter()
            .map(|r| {
                let paper = r.paper.as_ref();
                [
                    format!("{} ({})", r.variant, r.scenario),
                    r.method.name().to_owned(),
                    format!("{}/{}", r.n, r.passes),
                    pair(r.entry_ms, 0),
                    pair(r.exit_ms, 0),
                    maybe(r.entry_bias_ms, 0),
                    pair(r.entry_position_cm, 1),
                    format!("{} ({})", maybe(r.width_m.map(|s| s.median), 3), maybe(r.true_width_m, 3)),
                    paper.map_or("".to_owned(), |p| {
                        format!("{} / {}", maybe(p.entry_ms, 0), maybe(p.exit_ms, 0))
                    }),
                    paper.map_or("".to_owned(), |p| {
                        format!("{} / {}", maybe(p.entry_position_cm, 2), maybe(p.width_m, 4))
                    }),
                ]
            })
            .collect()
    }

    fn title(&self) -> String {
        let loss = self.loss.map_or(String::new(), |l| format!(", loss {:.0} %", 100.0 * l));
        format!("{}: {} seed(s){loss}", self.scenario, self.seeds)
    }

    /// The table aligned for a terminal.
    pub fn to_text(&self) -> String {
        let table = self.table();
        let widths: Vec<usize> = (0..COLUMNS.len())
            .map(|c| {
                table
                    .iter()
                    .map(|r| r[c].chars().count())
                    .chain([COLUMNS[c].chars().count()])
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        let line = |cells: &[String]| {
            let padded: Vec<String> =
                cells.iter().zip(&widths).map(|(c, w)| format!("{c:<w$}", w = *w)).collect();
            padded.join("  ").trim_end().to_owned() + "\n"
        };
        let mut out = self.title() + "\n";
        out += &line(&COLUMNS.map(str::to_owned));
        for row in &table {
            out += &line(row);
        }
        out
    }

    /// The table in Markdown, with a legend.
    pub fn to_markdown(&self) -> String {
        let mut out = format!("# Accuracy report — {}\n\n", self.title());
        out += "Errors are |predicted − true| at the estimator start instant (2.2–3.7 s before the \
                true entry); `med / p90` are the median and 90th percentile over passes. \
                The paper's numbers (Fig. 16, Fig. 18) are beside ours; see scenarios/README.md.\n\n";
        let _ = writeln!(out, "| {} |", COLUMNS.join(" | "));
        let _ = writeln!(out, "|{}", "---|".repeat(COLUMNS.len()));
        for row in self.table() {
            let _ = writeln!(out, "| {} |", row.join(" | "));
        }
        out
    }
}
