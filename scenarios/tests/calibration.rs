//! Issue 4's calibration, as far as it holds under the one lock rule the agent and the
//! evaluator share: on the two-device variants of the paper's UAV-to-UAV flights
//! (`files/*-pair.toml`, see scenarios/README.md), over seeds 1–100,
//! - the paper baseline lands within a factor of 2 of the paper's scenario-2 exit error (518 ms)
//!   and within a factor of 3 of its scenario-1 entry error (54 ms). Issue 4 had the latter
//!   within 2× (92 ms) with d0 taken up to a report period before phase tracking began; carried
//!   to the first Wi-Wi report, as the shared pass model does, d0 is 1–2.5 cm shorter, which
//!   no longer offsets the baseline's antenna-averaging bias (129 ms, early);
//! - the fusion's median entry error is at most 0.3 × the baseline's in both scenarios;
//! - and at 80 % loss it stays at or below the baseline's at 20 % loss (seeds 1–20: the
//!   baseline errs by seconds there, the fusion by tens of milliseconds).

use std::path::Path;

use ultraspot_scenarios::Scenario;
use ultraspot_scenarios::evaluation::Method;
use ultraspot_scenarios::report::{Report, Row};
use ultraspot_scenarios::runner::{RunOptions, run};

/// The report of `file` over seeds 1–`seeds`, with every clear link losing `loss` if given.
fn report(file: &str, seeds: u64, loss: Option<f64>) -> Report {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("files").join(file);
    let scenario = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let options = RunOptions { seeds: Some(seeds), loss, ..RunOptions::default() };
    let result = run(&scenario, &options, |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
    let passes =
        result.variants.iter().map(|v| (v.label.as_str(), v.passes.iter().map(|(_, p)| p).collect()));
    Report::new(&result.name, loss, seeds as usize, passes)
}

fn row(report: &Report, method: Method) -> &Row {
    let row = report.rows.iter().find(|r| r.method == method).expect("a row per method");
    assert_eq!(row.n, row.passes, "{method:?} predicted every pass");
    row
}

/// Median |entry error| and |exit error|, ms.
fn medians(report: &Report, method: Method) -> (f64, f64) {
    let row = row(report, method);
    (row.entry_ms.expect("scored").median, row.exit_ms.expect("scored").median)
}

/// The fusion's median entry error at 80 % loss is at most the baseline's at 20 %.
#[track_caller]
fn assert_fusion_at_80_percent_loss_no_worse_than_the_baseline_at_20(file: &str) {
    let (paper_at_20, _) = medians(&report(file, 20, Some(0.2)), Method::Paper);
    let (fusion_at_80, _) = medians(&report(file, 20, Some(0.8)), Method::Fusion);
    assert!(
        fusion_at_80 <= paper_at_20,
        "fusion at 80 % loss {fusion_at_80} ms, baseline at 20 % {paper_at_20} ms"
    );
}

#[test]
fn scenario_1_the_baseline_is_within_3x_of_54_ms_and_the_fusion_within_0_3x_of_the_baseline() {
    let clear = report("hover-flyby-pair.toml", 100, None);
    let (paper, _) = medians(&clear, Method::Paper);
    let (fusion, _) = medians(&clear, Method::Fusion);
    assert!((18.0..=162.0).contains(&paper), "paper baseline {paper} ms against the paper's 54 ms");
    assert!(fusion <= 0.3 * paper, "fusion {fusion} ms against the baseline's {paper} ms");
    assert_fusion_at_80_percent_loss_no_worse_than_the_baseline_at_20("hover-flyby-pair.toml");
}

#[test]
fn scenario_2_the_baselines_exit_is_within_2x_of_518_ms_and_the_fusion_within_0_3x_of_the_baseline() {
    let clear = report("counter-flyby-pair.toml", 100, None);
    let (paper_entry, paper_exit) = medians(&clear, Method::Paper);
    let (fusion, _) = medians(&clear, Method::Fusion);
    assert!(
        (259.0..=1036.0).contains(&paper_exit),
        "paper baseline exit {paper_exit} ms against the paper's 518 ms"
    );
    assert!(fusion <= 0.3 * paper_entry, "fusion {fusion} ms against the baseline's {paper_entry} ms");
    assert_fusion_at_80_percent_loss_no_worse_than_the_baseline_at_20("counter-flyby-pair.toml");
}
