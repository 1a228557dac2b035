//! The accuracy report: per variant and method, the spread of the errors, with the paper's
//! measured numbers beside them. One [`Report`] renders as `report.json`, `report.md` and the
//! terminal table; the three come from the same [`Report::table`] cells.

use std::fmt::Write as _;

use serde::Serialize;
use ultraspot_estimation::Scenario as PassKind;

use crate::evaluation::{Method, PassEvaluation};
use crate::live::LivePass;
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
    /// Whether the method's σ is honest: per edge, the share of passes whose error is within
    /// ±2σ of the prediction (95 % for a Gaussian) and the median |error|/σ (0.67).
    pub sigma: SigmaCheck,
    pub paper: Option<PaperNumbers>,
}

/// How a method's stated σ compares with its errors, over the passes it predicted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SigmaCheck {
    /// Share of passes with |entry error| ≤ 2σ_entry, 0–1.
    pub entry_within_2_sigma: Option<f64>,
    /// The same for exit.
    pub exit_within_2_sigma: Option<f64>,
    /// Median |entry error| / σ_entry.
    pub entry_error_over_sigma: Option<f64>,
    /// Median |exit error| / σ_exit.
    pub exit_error_over_sigma: Option<f64>,
}

impl SigmaCheck {
    /// From (|error| ms, σ ms) pairs of entry and of exit.
    fn of(entry: &[(f64, f64)], exit: &[(f64, f64)]) -> SigmaCheck {
        let within = |pairs: &[(f64, f64)]| {
            (!pairs.is_empty())
                .then(|| pairs.iter().filter(|(e, s)| *e <= 2.0 * s).count() as f64 / pairs.len() as f64)
        };
        let ratio =
            |pairs: &[(f64, f64)]| Spread::of(pairs.iter().map(|(e, s)| e / s.max(1e-6))).map(|s| s.median);
        SigmaCheck {
            entry_within_2_sigma: within(entry),
            exit_within_2_sigma: within(exit),
            entry_error_over_sigma: ratio(entry),
            exit_error_over_sigma: ratio(exit),
        }
    }
}

/// The windows the agents' own cores fired on one variant (the `live` row).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveRow {
    pub variant: String,
    /// Passes a window was fired for / passes.
    pub fired: usize,
    pub passes: usize,
    /// |fired on − true entry|, ms.
    pub on_ms: Option<Spread>,
    /// Median fired on − true entry, ms (negative: on before the visitor is inside).
    pub on_bias_ms: Option<f64>,
    /// |fired off − true exit|, ms.
    pub off_ms: Option<Spread>,
    /// Median fired off − true exit, ms (positive: off after the visitor has left).
    pub off_bias_ms: Option<f64>,
    /// Share of passes whose whole stay the window covered, 0–1 (passes without a window
    /// count as not covered).
    pub covered: f64,
    /// Mean share of each pass the window covered, 0–1.
    pub covered_share: f64,
    /// Mean share of fired beam time with no visitor inside, 0–1, over the fired windows.
    pub waste: Option<f64>,
    /// Passes whose owner fired a different window than the visitor (where the owner's
    /// triggers are known).
    pub disagreements: usize,
}

impl LiveRow {
    pub fn new(variant: &str, passes: &[&LivePass]) -> LiveRow {
        let ms = |ns: i64| ns as f64 / 1e6;
        let on: Vec<f64> = passes.iter().filter_map(|p| p.on_error_ns()).map(ms).collect();
        let off: Vec<f64> = passes.iter().filter_map(|p| p.off_error_ns()).map(ms).collect();
        let wastes: Vec<f64> = passes.iter().filter_map(|p| p.waste()).collect();
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        let share = |n: usize| n as f64 / passes.len().max(1) as f64;
        LiveRow {
            variant: variant.to_owned(),
            fired: on.len(),
            passes: passes.len(),
            on_ms: Spread::of(on.iter().map(|e| e.abs())),
            on_bias_ms: Spread::of(on.iter().copied()).map(|s| s.median),
            off_ms: Spread::of(off.iter().map(|e| e.abs())),
            off_bias_ms: Spread::of(off.iter().copied()).map(|s| s.median),
            covered: share(passes.iter().filter(|p| p.covered()).count()),
            covered_share: mean(&passes.iter().map(|p| p.covered_share()).collect::<Vec<_>>()).unwrap_or(0.0),
            waste: mean(&wastes),
            disagreements: passes
                .iter()
                .filter(|p| p.owner_seen && p.fired.is_some() && p.owner_fired != p.fired)
                .count(),
        }
    }
}

/// A whole report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub scenario: String,
    /// The loss override of the run (share of lost reports on a clear link), if any.
    pub loss: Option<f64>,
    pub seeds: usize,
    /// The first of the seeds when they did not start at 1 (`run --first-seed`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_seed: Option<u64>,
    pub rows: Vec<Row>,
    /// The agents' own windows, per variant.
    pub live: Vec<LiveRow>,
    /// The network between the agents flown in process for `live`, as words; `None` when the
    /// windows are what agents' flight logs say they fired.
    pub live_network: Option<String>,
    /// Passes no method could be scored on, per variant and reason.
    pub unscored: Vec<Unscored>,
    /// The shortest and the longest lead of the passes' start instants before their true
    /// entries, s; `None` without passes.
    pub start_lead_s: Option<[f64; 2]>,
}

/// Passes of a variant that could not be scored, for one reason.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Unscored {
    pub variant: String,
    pub reason: String,
    pub passes: usize,
}

/// Names of the columns of [`Report::table`].
pub const COLUMNS: [&str; 12] = [
    "variant",
    "method",
    "n",
    "entry ms med/p90",
    "exit ms med/p90",
    "entry bias ms",
    "±2σ entry/exit %",
    "|e|/σ entry/exit",
    "entry pos cm med/p90",
    "width m (true)",
    "paper entry/exit ms",
    "paper pos cm / width m",
];

/// Names of the columns of [`Report::live_table`].
pub const LIVE_COLUMNS: [&str; 8] = [
    "variant",
    "live: fired",
    "on − entry ms med/p90",
    "on bias ms",
    "off − exit ms med/p90",
    "off bias ms",
    "covered: whole / mean %",
    "waste %",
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
        let mut start_lead_s: Option<[f64; 2]> = None;
        for (variant, passes) in variants {
            for lead_s in passes.iter().map(|p| p.lead_s) {
                start_lead_s =
                    Some(start_lead_s.map_or([lead_s; 2], |[lo, hi]| [lo.min(lead_s), hi.max(lead_s)]));
            }
            let Some(kind) = passes.first().map(|p| p.kind) else { continue };
            for method in Method::ALL {
                let runs: Vec<_> = passes.iter().filter_map(|p| p.method(method)).collect();
                let scores: Vec<_> = runs.iter().filter_map(|m| m.score).collect();
                let sigma_pairs =
                    |edge: fn(&crate::score::Score) -> f64,
                     sigma: fn(&ultraspot_estimation::Prediction) -> i64| {
                        runs.iter()
                            .filter_map(|m| Some((edge(&m.score?).abs(), sigma(&m.at_start?) as f64 / 1e6)))
                            .collect::<Vec<_>>()
                    };
                let sigma = SigmaCheck::of(
                    &sigma_pairs(|s| s.entry_error_ms, |p| p.entry_sigma_ns),
                    &sigma_pairs(|s| s.exit_error_ms, |p| p.exit_sigma_ns),
                );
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
                    sigma,
                    paper: PaperNumbers::of(kind, method),
                });
            }
        }
        Report {
            scenario: scenario.to_owned(),
            loss,
            seeds,
            first_seed: None,
            rows,
            live: Vec::new(),
            live_network: None,
            unscored: Vec::new(),
            start_lead_s,
        }
    }

    /// Says that the seeds began at `first` (shown when it is not 1).
    pub fn from_seed(mut self, first: u64) -> Report {
        self.first_seed = (first != 1).then_some(first);
        self
    }

    /// Says that the `live` rows were flown in process over `network`.
    pub fn flown_over(mut self, network: &ultraspot_sim::network::NetworkConfig) -> Report {
        self.live_network = Some(network.to_string());
        self
    }

    /// Adds the `live` row of each variant: the windows the agents fired.
    pub fn with_live<'a>(
        mut self,
        variants: impl IntoIterator<Item = (&'a str, Vec<&'a LivePass>)>,
    ) -> Report {
        self.live = variants
            .into_iter()
            .filter(|(_, passes)| !passes.is_empty())
            .map(|(variant, passes)| LiveRow::new(variant, &passes))
            .collect();
        self
    }

    /// Adds the passes that could not be scored, (variant, why) each, counted per reason.
    pub fn with_unscored<'a>(
        mut self,
        passes: impl IntoIterator<Item = (&'a str, &'a crate::evaluation::EvalError)>,
    ) -> Report {
        for (variant, why) in passes {
            let reason = why.to_string();
            match self.unscored.iter_mut().find(|u| u.variant == variant && u.reason == reason) {
                Some(known) => known.passes += 1,
                None => self.unscored.push(Unscored { variant: variant.to_owned(), reason, passes: 1 }),
            }
        }
        self
    }

    /// One line per reason passes were not scored: `not scored: 3 passes of v: why`.
    fn unscored_lines(&self) -> String {
        self.unscored
            .iter()
            .map(|u| {
                let plural = if u.passes == 1 { "" } else { "es" };
                format!("not scored: {} pass{plural} of {}: {}\n", u.passes, u.variant, u.reason)
            })
            .collect()
    }

    /// The cells of the live table, one row per [`LiveRow`], in [`LIVE_COLUMNS`] order.
    pub fn live_table(&self) -> Vec<[String; LIVE_COLUMNS.len()]> {
        let pair =
            |s: Option<Spread>| s.map_or("–".to_owned(), |s| format!("{:.0} / {:.0}", s.median, s.p90));
        let maybe = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{v:.0}"));
        self.live
            .iter()
            .map(|r| {
                [
                    r.variant.clone(),
                    format!("{}/{}", r.fired, r.passes),
                    pair(r.on_ms),
                    maybe(r.on_bias_ms),
                    pair(r.off_ms),
                    maybe(r.off_bias_ms),
                    format!("{:.0} / {:.0}", 100.0 * r.covered, 100.0 * r.covered_share),
                    maybe(r.waste.map(|w| 100.0 * w)),
                ]
            })
            .collect()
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
                    format!(
                        "{} / {}",
                        maybe(r.sigma.entry_within_2_sigma.map(|v| 100.0 * v), 0),
                        maybe(r.sigma.exit_within_2_sigma.map(|v| 100.0 * v), 0)
                    ),
                    format!(
                        "{} / {}",
                        maybe(r.sigma.entry_error_over_sigma, 2),
                        maybe(r.sigma.exit_error_over_sigma, 2)
                    ),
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
        let from = self.first_seed.map_or(String::new(), |first| format!(" from {first}"));
        format!("{}: {} seed(s){from}{loss}", self.scenario, self.seeds)
    }

    /// The tables aligned for a terminal.
    pub fn to_text(&self) -> String {
        let mut out = self.title() + "\n" + &aligned(&COLUMNS, &self.table());
        if !self.live.is_empty() {
            out += "\n";
            out += &aligned(&LIVE_COLUMNS, &self.live_table());
        }
        out + &self.unscored_lines()
    }

    /// The tables in Markdown, with a legend.
    pub fn to_markdown(&self) -> String {
        let mut out = format!("# Accuracy report — {}\n\n", self.title());
        let leads = self.start_lead_s.map_or(String::new(), |[lo, hi]| {
            format!(" ({lo:.2}–{hi:.2} s before the true entry in these passes)")
        });
        out += &format!("Errors are |predicted − true| at the estimator start instant{leads}; ");
        out += "`med / p90` are the median and 90th percentile over passes. \
                `±2σ` is the share of passes whose error lies within twice the σ the method \
                stated (95 % when σ is honest), `|e|/σ` the median ratio (0.67). The paper's \
                numbers (Fig. 16, Fig. 18) are beside ours; see scenarios/README.md.\n\n";
        out += &markdown(&COLUMNS, &self.table());
        if !self.live.is_empty() {
            out += &match &self.live_network {
                Some(network) => format!(
                    "\nThe agents themselves (`live`): every seed flown through the coordinator, \
                     negotiation and trigger planning of the `ultraspot` binary, in process on the \
                     scenario clock, over the scenario's network between agents ({network}). "
                ),
                None => "\nThe agents themselves (`live`): the windows their flight logs say they \
                         fired (`fired` records). "
                    .to_owned(),
            };
            out += "`on − entry` and `off − exit` are the fired window's edges against the true \
                    stay (negative: before), `covered` the share of passes whose whole stay the \
                    window covered and the mean covered share of a stay, `waste` the mean share of \
                    fired beam time with no visitor inside.\n\n";
            out += &markdown(&LIVE_COLUMNS, &self.live_table());
        }
        if !self.unscored.is_empty() {
            out += "\n";
            out += &self.unscored_lines();
        }
        out
    }
}

/// `rows` under `columns`, padded to align on a terminal.
fn aligned<const N: usize>(columns: &[&str; N], rows: &[[String; N]]) -> String {
    let widths: Vec<usize> = (0..N)
        .map(|c| {
            rows.iter().map(|r| r[c].chars().count()).chain([columns[c].chars().count()]).max().unwrap_or(0)
        })
        .collect();
    let line = |cells: &[String]| {
        let padded: Vec<String> =
            cells.iter().zip(&widths).map(|(c, w)| format!("{c:<w$}", w = *w)).collect();
        padded.join("  ").trim_end().to_owned() + "\n"
    };
    let mut out = line(&columns.map(str::to_owned));
    for row in rows {
        out += &line(row);
    }
    out
}

/// `rows` under `columns` as a Markdown table.
fn markdown<const N: usize>(columns: &[&str; N], rows: &[[String; N]]) -> String {
    let mut out = format!("| {} |\n|{}\n", columns.join(" | "), "---|".repeat(N));
    for row in rows {
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    out
}
