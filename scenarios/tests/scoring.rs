//! Scoring is a function of the records alone: a run, its logs and hand-built passes agree.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::Command;

use ultraspot_protocol::log::Truth;
use ultraspot_protocol::{CommonTime, SpotId, SpotRef, UavId};
use ultraspot_scenarios::evaluation::{EvalConfig, Heard, Method, evaluate};
use ultraspot_scenarios::logs::{LogSet, ReadError, log_path, read_log};
use ultraspot_scenarios::score::{Spread, score};
use ultraspot_scenarios::{NetworkConfig, Scenario, Simulation};

/// The paper's hover geometry (h = r = 5 m, w = 0.9 m), but the visitor starts 15 m before the
/// spot and flies at 2 m/s, so a run lasts 17 s instead of 107 s.
pub const TINY_FLYBY: &str = r#"
name = "tiny-flyby"
seeds = [1, 2]
tail_s = 1.0
origin = { lat_deg = 35.71, lon_deg = 139.49, alt_m = 40.0 }

[[uav]]
id = "a"
master = { forward = 0.0, left = 0.0, up = -0.1 }
route = { waypoints = [[0, 0, 50]] }

[[uav]]
id = "b"
route = { waypoints = [[-15, 5, 55], [15, 5, 55]], start_s = 1.0, speed_m_s = 2.0, accel_m_s2 = 1.0 }
[[uav.device]]
id = "w1"
peer = "a"
offset = { forward = 0.3, left = 0.3, up = -0.1 }
[[uav.device]]
id = "w2"
peer = "a"
offset = { forward = -0.3, left = 0.3, up = -0.1 }
[[uav.device]]
id = "w3"
peer = "a"
offset = { forward = -0.3, left = -0.3, up = -0.1 }
[[uav.device]]
id = "w4"
peer = "a"
offset = { forward = 0.3, left = -0.3, up = -0.1 }

[[spot]]
id = "s1"
owner = "a"
centre = { east = 0.0, north = 5.0, up = 5.0 }
"#;

pub fn tiny_flyby() -> Scenario {
    Scenario::parse(TINY_FLYBY, "tiny-flyby.toml").expect("the tiny fly-by parses")
}

/// A fresh, empty directory for one test.
pub fn scratch_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ultraspot-scenarios-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("the temp dir is writable");
    dir
}

fn truth(entry_s: f64, exit_s: f64) -> Truth {
    Truth {
        uav: UavId::new("b").unwrap(),
        spot: SpotRef { owner: UavId::new("a").unwrap(), spot: SpotId::new("s1").unwrap() },
        entry_time: CommonTime::from_secs_f64(entry_s),
        exit_time: CommonTime::from_secs_f64(exit_s),
    }
}

#[test]
fn a_hand_built_pass_scores_the_hand_computed_errors() {
    // True pass 10.000 → 11.578 s at 1 m/s: the paper's 1.578 m spot. Predicted 10.054 →
    // 11.260 s: 54 ms late in, 318 ms early out; 5.4 cm of entry position; 1.206 m wide.
    let s =
        score(CommonTime::from_secs_f64(10.054), CommonTime::from_secs_f64(11.26), &truth(10.0, 11.578), 1.0);
    assert!((s.entry_error_ms - 54.0).abs() < 1e-6, "{s:?}");
    assert!((s.exit_error_ms + 318.0).abs() < 1e-6, "{s:?}");
    assert!((s.entry_position_cm - 5.4).abs() < 1e-6, "{s:?}");
    assert!((s.width_m - 1.206).abs() < 1e-9, "{s:?}");
    // At 2 m/s of closing speed the same 54 ms is 10.8 cm and the width doubles.
    let fast =
        score(CommonTime::from_secs_f64(10.054), CommonTime::from_secs_f64(11.26), &truth(10.0, 11.578), 2.0);
    assert!((fast.entry_position_cm - 10.8).abs() < 1e-6 && (fast.width_m - 2.412).abs() < 1e-9);
}

#[test]
fn spreads_are_the_median_and_the_interpolated_90th_percentile() {
    // 1…10: median 5.5, p90 at position 8.1 → 9.1.
    let spread = Spread::of((1..=10).rev().map(f64::from)).unwrap();
    assert_eq!(spread, Spread { median: 5.5, p90: 9.1 });
    assert_eq!(Spread::of([]), None);
}

#[test]
fn a_log_written_and_read_back_scores_exactly_like_the_run() {
    let scenario = tiny_flyby();
    let sim = Simulation::new(&scenario, 1);
    let records: Vec<_> = sim.records().collect();
    let dir = scratch_dir("round-trip");
    let uavs: Vec<_> = scenario.uavs.iter().map(|u| u.id.clone()).collect();
    let mut logs = LogSet::create(&dir, &uavs).unwrap();
    records.iter().for_each(|r| logs.write(r).unwrap());
    logs.finish().unwrap();

    let config = EvalConfig::default();
    let in_memory = evaluate(&records, &config).unwrap().passes;
    let from_log = evaluate(&read_log(&log_path(&dir, &uavs[1])).unwrap(), &config).unwrap().passes;
    assert_eq!(in_memory.len(), 1, "one pass of b through a/s1");
    assert_eq!(from_log, in_memory, "every prediction and score, bit for bit");
    assert!(in_memory[0].methods.iter().all(|m| m.score.is_some()), "{:?}", in_memory[0].methods);
}

#[test]
fn a_malformed_line_is_reported_with_its_line_number() {
    let dir = scratch_dir("malformed");
    let path = dir.join("b.jsonl");
    let sim = Simulation::new(&tiny_flyby(), 1);
    let meta = serde_json::to_string(&ultraspot_protocol::log::LogRecord::Meta(sim.meta())).unwrap();
    let mut file = std::fs::File::create(&path).unwrap();
    writeln!(file, "{meta}\n{{\"type\":\"wiwi\",\"uav\":\"b\"}}").unwrap();
    let error = read_log(&path).unwrap_err();
    assert!(matches!(&error, ReadError::Record { source, .. } if source.line == 2), "{error:?}");
    assert!(error.to_string().contains("line 2"), "{error}");
}

#[test]
fn the_runner_writes_a_report_with_every_method_and_its_plots() {
    let dir = scratch_dir("runner");
    let file = dir.join("tiny-flyby.toml");
    std::fs::write(&file, TINY_FLYBY).unwrap();
    let out = dir.join("out");
    let status = Command::new(env!("CARGO_BIN_EXE_ultraspot-scenario"))
        .args(["run", file.to_str().unwrap(), "--seeds", "2", "--out", out.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let methods: Vec<&str> =
        report["rows"].as_array().unwrap().iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert_eq!(methods, Method::ALL.map(Method::name));
    assert!(
        report["rows"].as_array().unwrap().iter().all(|r| r["n"] == 2 && r["entry_ms"]["median"].is_number())
    );
    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(markdown.contains("| fusion |"));
    // The legend gives the leads these passes were asked at, drawn in the default 2.2–3.7 s.
    let [lo, hi] = [0, 1].map(|i| report["start_lead_s"][i].as_f64().unwrap());
    assert!(2.2 <= lo && lo <= hi && hi <= 3.7, "{lo}–{hi} s");
    assert!(
        markdown
            .contains(&format!("start instant ({lo:.2}–{hi:.2} s before the true entry in these passes)"))
    );
    // The live row names the network it was flown over: the file has none, so the default.
    assert_eq!(report["live_network"], NetworkConfig::default().to_string().as_str());
    assert!(markdown.contains(&format!("network between agents ({})", NetworkConfig::default())));
    for plot in ["distance", "rssi", "phase", "entry-convergence", "entry-error-cdf"] {
        assert!(out.join("plots/tiny-flyby").join(format!("{plot}.png")).is_file(), "{plot}.png");
    }
}

#[test]
fn a_calibration_run_without_a_pass_reports_nothing_to_score_and_plots_its_devices() {
    // The anechoic turntable, cut to 10 s: six devices turning in front of a master, no spot.
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/files/anechoic-turntable.toml"))
        .unwrap()
        .replace("duration_s = 72.0", "duration_s = 10.0");
    let dir = scratch_dir("calibration");
    let file = dir.join("turntable.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let output = Command::new(env!("CARGO_BIN_EXE_ultraspot-scenario"))
        .args([
            "run",
            file.to_str().unwrap(),
            "--seeds",
            "1",
            "--no-recording",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("1 seed(s)") && stdout.contains("no spot pass to score"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["rows"].as_array().map(Vec::len), Some(0));
    for plot in ["rssi", "phase"] {
        assert!(out.join("plots/anechoic-turntable").join(format!("{plot}.png")).is_file(), "{plot}.png");
    }
}

#[test]
fn a_pass_that_cannot_be_scored_is_reported_with_why_and_the_others_still_are() {
    // The tiny fly-by's pass, and a second truth record for a spot nobody announced: that pass
    // can never lock. The run is not refused for it.
    let records: Vec<_> = Simulation::new(&tiny_flyby(), 1).records().collect();
    let mut with_ghost = records.clone();
    let ghost = with_ghost.iter().find_map(|r| match r {
        ultraspot_protocol::log::LogRecord::Truth(t) => {
            let spot = SpotRef { owner: t.spot.owner.clone(), spot: SpotId::new("s9").unwrap() };
            Some(ultraspot_protocol::log::LogRecord::Truth(Truth { spot, ..t.clone() }))
        }
        _ => None,
    });
    with_ghost.push(ghost.expect("the run has a truth record"));
    let evaluated = evaluate(&with_ghost, &EvalConfig::default()).unwrap();
    assert_eq!((evaluated.passes.len(), evaluated.unscored.len()), (1, 1));
    let why = evaluated.unscored[0].to_string();
    assert_eq!(why, "pass of b through a/s9: the lock rule never held before the start instant");
    let report = ultraspot_scenarios::report::Report::new(
        "tiny-flyby",
        None,
        1,
        [("tiny-flyby", evaluated.passes.iter().collect())],
    )
    .with_unscored(evaluated.unscored.iter().map(|why| ("tiny-flyby", why)));
    let text = report.to_text();
    assert!(text.contains(&format!("not scored: 1 pass of tiny-flyby: {why}\n")), "{text}");
    assert!(
        text.contains("tiny-flyby (scenario-1)  fusion  1/1"),
        "the scored pass is still in the table:\n{text}"
    );
}

#[test]
fn rtk_lost_while_leaving_the_hover_leaves_the_fusion_on_time() {
    // counter-flyby-rtk-lost at 2.5 m/s, 20 % loss: RTK goes at 8 s, two seconds before the
    // UAVs, closing at 1 m/s², reach their speed. The velocity's slow error, free from then on,
    // took a part of the speed state's lag behind the departure (11 cm/s) and kept it, so that
    // every entry came late: seeds 1–5, fusion 136 ms late at the median before the speed
    // state was opened to manoeuvres (estimation's `MANOEUVRE_SIGMAS`), 33 ms after.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("files/counter-flyby-rtk-lost.toml");
    let file = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let fast = file.with_sweep_speeds(vec![2.5], "speeds").unwrap_or_else(|e| panic!("{e}"));
    let variants = fast.variants();
    let [variant] = variants.as_slice() else { panic!("{} variants", variants.len()) };
    let mut scenario = variant.scenario.clone();
    scenario.channel = scenario.channel.with_clear_loss(0.2);
    let mut errors_ms: Vec<f64> = (1..=5)
        .flat_map(|seed| {
            let records: Vec<_> = Simulation::new(&scenario, seed).records().collect();
            let heard = Some(Heard { network: scenario.network.clone(), seed });
            let config = EvalConfig { heard, ..EvalConfig::of(&scenario) };
            let passes = evaluate(&records, &config).unwrap_or_else(|e| panic!("seed {seed}: {e}")).passes;
            assert_eq!(passes.len(), 1, "seed {seed}");
            passes.into_iter().map(move |pass| {
                let fusion = pass.method(Method::Fusion).and_then(|m| m.score);
                fusion.unwrap_or_else(|| panic!("seed {seed}: no fusion prediction")).entry_error_ms.abs()
            })
        })
        .collect();
    errors_ms.sort_by(f64::total_cmp);
    assert!(errors_ms[2] < 70.0, "median {} ms of {errors_ms:?}", errors_ms[2]);
}
