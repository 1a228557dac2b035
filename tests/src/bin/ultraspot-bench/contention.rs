//! (e) Beam time under contention, in process: the same simulated flights flown by the agents'
//! own cores (`ultraspot_scenarios::live`) with first-come allocation (the rule before the
//! allocation by value), with allocation by value, and with allocation by value under
//! negotiation loss; scored against the offline optimum of the same passes
//! (`ultraspot_scenarios::contention`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use ultraspot_coordination::allocation::{Candidate, LinkModel, Policy, best_disjoint};
use ultraspot_coordination::negotiation::Span;
use ultraspot_protocol::CommonTime;
use ultraspot_protocol::log::LogRecord;
use ultraspot_scenarios::Scenario;
use ultraspot_scenarios::contention::{Delivery, commitments, delivered, optimum};
use ultraspot_scenarios::live::{LiveFlight, LiveOptions, fly_logged};
use ultraspot_sim::simulation::Simulation;

use crate::report::{Section, met};

#[derive(clap::Args)]
pub struct ContentionArgs {
    /// Seeds per scenario file.
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// Share of schedule requests and replies lost in the lossy run, %.
    #[arg(long, default_value_t = 30.0)]
    loss_percent: f64,
}

/// The scenario files, and whether their passes contend.
const FILES: [&str; 3] = ["contention-crossing", "contention-ten-by-three", "contention-grid"];

/// One file's totals over its seeds.
#[derive(Default)]
struct FileRun {
    first_come: Delivery,
    by_value: Delivery,
    optimum: Delivery,
    lossy: Delivery,
    contended: usize,
    allocated: usize,
    committed: usize,
    violations: Vec<String>,
    /// Passes whose fired windows differ between first come and by value.
    differing: usize,
}

fn fly(
    scenario: &Scenario,
    records: &[LogRecord],
    policy: Policy,
    loss: f64,
    seed: u64,
) -> anyhow::Result<LiveFlight> {
    let mut options = LiveOptions { negotiation_loss: loss, seed, ..LiveOptions::default() };
    options.allocation.policy = policy;
    fly_logged(scenario, records, &options).with_context(|| format!("flying {} seed {seed}", scenario.name))
}

fn run_file(scenario: &Scenario, seeds: u64, loss: f64) -> anyhow::Result<FileRun> {
    let link = LinkModel::default();
    let mut run = FileRun::default();
    for seed in 1..=seeds {
        let records: Vec<LogRecord> = Simulation::new(scenario, seed).records().collect();
        let first_come = fly(scenario, &records, Policy::FirstCome, 0.0, seed)?;
        let by_value = fly(scenario, &records, Policy::Value, 0.0, seed)?;
        let lossy = fly(scenario, &records, Policy::Value, loss, seed)?;
        run.first_come.add(&delivered(scenario, &records, &first_come, &link)?);
        run.by_value.add(&delivered(scenario, &records, &by_value, &link)?);
        run.lossy.add(&delivered(scenario, &records, &lossy, &link)?);
        let (best, contended) = optimum(scenario, &records, &first_come, &link)?;
        run.optimum.add(&best);
        run.contended += contended;
        let kept = commitments(&lossy);
        run.allocated += kept.allocated;
        run.committed += kept.committed;
        run.violations.extend(kept.violations);
        run.violations.extend(commitments(&by_value).violations);
        run.differing +=
            first_come.passes.iter().zip(&by_value.passes).filter(|(a, b)| a.fired != b.fired).count();
        eprintln!("{} seed {seed}: done", scenario.name);
    }
    Ok(run)
}

fn gbit(d: &Delivery) -> String {
    format!("{:.1} / {:.0} %", d.bits / 1e9, 100.0 * d.utilisation())
}

/// How long one owner decision takes: the exact choice among `n` overlapping proposals, µs.
fn decision_cost_us(n: usize) -> f64 {
    // Proposals 1–3 s long, starting every 0.4 s: each overlaps several others.
    let candidates: Vec<Candidate> = (0..n)
        .map(|i| {
            let start = CommonTime(i as i64 * 400_000_000);
            let end = start + (1_000_000_000 + (i as i64 * 7919 % 2000) * 1_000_000);
            Candidate { span: Span { start, end }, weight: (i * 31 % 17) as f64 + 1.0 }
        })
        .collect();
    let rounds = 2000;
    let started = Instant::now();
    let mut chosen = 0;
    for _ in 0..rounds {
        chosen += std::hint::black_box(best_disjoint(std::hint::black_box(&candidates))).len();
    }
    std::hint::black_box(chosen);
    started.elapsed().as_secs_f64() * 1e6 / rounds as f64
}

pub async fn run(args: &ContentionArgs) -> anyhow::Result<Section> {
    let loss = args.loss_percent / 100.0;
    let mut section = Section::new(
        "contention",
        "(e) Beam time under contention: first come, by value, and the offline optimum",
        &[
            "scenario",
            "passes",
            "contended",
            "first come: Gbit / utilisation",
            "by value: Gbit / utilisation",
            "offline optimum: Gbit / utilisation",
            "by value ÷ optimum",
            "by value ÷ first come",
            &format!("by value at {:.0} % loss: committed / allocated, Gbit", args.loss_percent),
        ],
    );
    let mut files: Vec<(String, Scenario)> = Vec::new();
    for name in FILES {
        let path: PathBuf = ultraspot_tests::workspace().join("scenarios/files").join(format!("{name}.toml"));
        let scenario = Scenario::load(&path).with_context(|| format!("loading {}", path.display()))?;
        files.push((name.to_owned(), scenario));
    }
    let free = ultraspot_tests::scenarios::ten_visitors_three_owners();
    files.push((
        "ten-visitors-three-owners (no contention)".to_owned(),
        Scenario::parse(&free, "ten-visitors-three-owners").context("the swarm tests' fleet")?,
    ));
    let (mut optimum_ok, mut over_first_come_ok, mut identical_ok, mut commits_ok) = (true, true, true, true);
    let mut violations = Vec::new();
    for (name, scenario) in &files {
        let run = tokio::task::block_in_place(|| run_file(scenario, args.seeds, loss))?;
        let of_optimum = run.by_value.bits / run.optimum.bits.max(1.0);
        let over_first_come = run.by_value.bits / run.first_come.bits.max(1.0);
        let committed_share = run.committed as f64 / run.allocated.max(1) as f64;
        if run.contended > 0 {
            optimum_ok &= of_optimum >= 0.95;
            over_first_come_ok &= over_first_come >= 1.3;
        } else {
            identical_ok &= run.differing == 0;
        }
        commits_ok &= committed_share >= 0.95;
        violations.extend(run.violations.iter().cloned());
        section.rows.push(vec![
            name.clone(),
            run.first_come.passes.to_string(),
            run.contended.to_string(),
            gbit(&run.first_come),
            gbit(&run.by_value),
            gbit(&run.optimum),
            format!("{:.1} %", 100.0 * of_optimum),
            format!("{over_first_come:.2}×"),
            format!(
                "{} / {} ({:.1} %), {:.1}",
                run.committed,
                run.allocated,
                100.0 * committed_share,
                run.lossy.bits / 1e9
            ),
        ]);
        if run.contended == 0 {
            section.notes.push(format!(
                "{name}: {} of {} passes fired a different window by value than first come.",
                run.differing, run.first_come.passes
            ));
        }
    }
    section.verdicts = vec![
        format!("by value ≥ 95 % of the offline optimum in every file with contention: {}", met(optimum_ok)),
        format!("by value ≥ 1.3 × first come in every file with contention: {}", met(over_first_come_ok)),
        format!("identical to first come without contention (every fired window): {}", met(identical_ok)),
        format!(
            "≥ 95 % of allocated passes committed at {:.0} % loss: {}",
            args.loss_percent,
            met(commits_ok)
        ),
        format!(
            "no trigger outside its window or after its schedule ended: {} ({} found)",
            met(violations.is_empty()),
            violations.len()
        ),
    ];
    let costs: Vec<String> =
        [8, 64, 256].iter().map(|&n| format!("{n} proposals: {:.1} µs", decision_cost_us(n))).collect();
    let networks: std::collections::BTreeSet<String> =
        files.iter().map(|(_, scenario)| scenario.network.to_string()).collect();
    let networks = networks.into_iter().collect::<Vec<_>>().join("; ");
    section.notes.push(format!(
        "{} seeds per file, every seed simulated once and flown three times by the agents' own cores in process \
         (`ultraspot_scenarios::live`, over the files' network between agents: {networks}): first come (`[allocation] policy = \"first-come\"`, the rule \
         before this allocation: the first request holds the beam), by value (the default), and by value with {:.0} % of \
         the schedule requests and of the replies lost, each independently. Delivered data: while the visitor is inside \
         the spot (the simulation's truth) and both radios are on (the windows both sides fired), at the rate of the \
         default 60 GHz link budget (`[allocation.link]`: 802.11ad, 4.62 Gbit/s at most) along the planned route; a \
         visitor's radio serves one spot at a time. Utilisation: delivered time over the time some visitor was inside \
         each beam's spot. The offline optimum: every pass the first-come run proposed, with its proposed window, the \
         subset worth most with no two windows of one spot overlapping (guards included) and no two stays of one \
         visitor overlapping, solved exactly by branch and bound (`allocation::best_independent`, checked against exhaustive search in its tests). Contended: passes in conflict with \
         another. Visitors carry no Wi-Wi devices, so windows come from the routes (σ 300 ms); wind is the default \
         (15 cm rms), so stays differ from the routes' by a few cm. Committed / allocated: schedules an owner reserved \
         that the visitor then armed.",
        args.seeds,
        args.loss_percent
    ));
    section.notes.push(format!(
        "What the allocation costs: an owner holds each new proposal until 10 s before its switch-on \
         (`decision_lead_s`), so a schedule commits then instead of on its first round trip (one more round trip: \
         the retry at the decision). One decision, the exact weighted interval scheduling over the proposals on a \
         spot, takes {} (release build, this machine).",
        costs.join(", ")
    ));
    for v in violations.iter().take(5) {
        section.notes.push(format!("violation: {v}"));
    }
    Ok(section)
}
