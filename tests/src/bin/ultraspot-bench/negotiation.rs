//! (d) Negotiation under loss between agent processes: the ten-visitors-three-owners swarm
//! through a router, every agent dropping the given share of the schedule requests and
//! replies it sends (`[faults] drop_negotiation`). From the visitors' logs, per pass: whether
//! it committed, how many requests the visitor sent until it did (one per round trip
//! attempted, dropped ones included), and how long it took.

use std::collections::BTreeMap;

use ultraspot_protocol::CommonTime;
use ultraspot_protocol::lifecycle::ScheduleChange;
use ultraspot_protocol::log::LogRecord;
use ultraspot_tests::scenarios::{self, TEN_VISITORS_END_S, ten_by_three_plan};
use ultraspot_tests::swarm::{
    Faults, Swarm, SwarmLogs, Topology, check_windows, percentiles, test_dir, write_scenario,
};

use crate::report::{Section, met};

#[derive(clap::Args)]
pub struct NegotiationArgs {
    /// Loss levels, % of outgoing negotiation messages dropped by every agent.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 10.0, 30.0])]
    loss_percent: Vec<f64>,
    /// Swarm runs per loss level (30 passes each).
    #[arg(long, default_value_t = 4)]
    runs: usize,
}

/// One visitor's pass of one owner's spot, as its flight log tells it.
#[derive(Default)]
struct Pass {
    proposed: Option<CommonTime>,
    committed: Option<CommonTime>,
    /// Requests sent until the commit (all of them, if it never committed).
    requests: usize,
}

/// Every pass each visitor proposed, keyed by (visitor, owner).
fn passes(logs: &SwarmLogs) -> BTreeMap<(String, String), Pass> {
    let mut passes: BTreeMap<(String, String), Pass> = BTreeMap::new();
    for (uav, records) in &logs.records {
        for record in records {
            let key = |owner: &ultraspot_protocol::UavId| (uav.clone(), owner.to_string());
            match record {
                LogRecord::Schedule(r) => {
                    if let ScheduleChange::Proposed { window } = &r.change {
                        passes.entry(key(&window.spot.owner)).or_default().proposed.get_or_insert(r.time);
                    }
                }
                LogRecord::Request(r) => {
                    let pass = passes.entry(key(&r.owner)).or_default();
                    if pass.committed.is_none() {
                        pass.requests += 1;
                    }
                }
                LogRecord::Armed(r) if r.window.visitor.as_str() == uav => {
                    passes.entry(key(&r.window.spot.owner)).or_default().committed.get_or_insert(r.time);
                }
                _ => {}
            }
        }
    }
    passes.retain(|_, p| p.proposed.is_some());
    passes
}

pub async fn run(args: &NegotiationArgs) -> anyhow::Result<Section> {
    let mut section = Section::new(
        "negotiation",
        "(d) Negotiation round trips and time to commit under loss",
        &[
            "loss",
            "passes proposed",
            "committed",
            "fired",
            "requests to commit, mean / p50 / max",
            "time to commit p50 / p99 / max, host ms",
        ],
    );
    let dir = test_dir("bench-negotiation");
    let scenario = write_scenario(&dir, "ten-by-three", &scenarios::ten_visitors_three_owners());
    for &loss in &args.loss_percent {
        let (mut proposed, mut committed, mut fired) = (0, 0, 0);
        let (mut requests, mut times_ns) = (Vec::new(), Vec::new());
        for run in 0..args.runs {
            println!("negotiation: {loss} % loss, run {}…", run + 1);
            let faults =
                Faults { drop_negotiation: loss / 100.0, seed: 1_000 * run as u64 + 1, ..Faults::default() };
            let plan =
                ten_by_three_plan(scenario.clone(), Topology::Router, 4.0).with_faults_everywhere(&faults);
            let mut swarm = Swarm::start(&format!("bench-negotiation-{loss}-{run}"), &plan).await;
            swarm.run_until(TEN_VISITORS_END_S).await;
            let logs = swarm.stop().await;
            fired += check_windows(&logs.all_fired(), &logs).len();
            for pass in passes(&logs).values() {
                proposed += 1;
                if let (Some(from), Some(to)) = (pass.proposed, pass.committed) {
                    committed += 1;
                    requests.push(pass.requests as i64);
                    times_ns.push((logs.host_s_between(from, to) * 1e9) as i64);
                }
            }
        }
        let mean = requests.iter().sum::<i64>() as f64 / requests.len().max(1) as f64;
        let (r50, _, rmax) = percentiles(&mut requests);
        let (t50, t99, tmax) = percentiles(&mut times_ns);
        let ms = |ns: i64| format!("{:.0}", ns as f64 / 1e6);
        let share = committed as f64 * 100.0 / proposed.max(1) as f64;
        section.rows.push(vec![
            format!("{loss} %"),
            proposed.to_string(),
            format!("{committed} ({share:.1} %)"),
            fired.to_string(),
            format!("{mean:.2} / {r50} / {rmax}"),
            format!("{} / {} / {}", ms(t50), ms(t99), ms(tmax)),
        ]);
        if loss == 0.0 {
            section.verdicts.push(format!(
                "commit within 3 round trips without loss: {} (at most {rmax} requests per commit, mean {mean:.2}, over {committed} commits)",
                met(rmax <= 3 && committed > 0)
            ));
        }
        if loss >= 30.0 {
            section.verdicts.push(format!(
                "≥ 95 % of schedules committed at {loss} % loss: {} ({committed} of {proposed}, {share:.1} %)",
                met(share >= 95.0 && proposed >= 100)
            ));
        }
    }
    section.notes.push(format!(
        "{} runs per loss level of the ten-visitors-three-owners swarm (`tests/src/scenarios.rs`: \
         13 release agent processes, clients of one `ultraspot router`, common clock at 4×; the \
         visitor core's retransmit timer, like every round-trip setting, is stretched with the \
         clock, so it is 100 ms of host time at any speed, as in flight). Every agent drops \
         the share of its outgoing requests and replies, so a round trip survives at 30 % with \
         probability 0.49. A pass is one visitor's first proposal to one owner; it counts as \
         committed when the visitor arms the window. Requests to commit counts every request \
         the visitor sent that owner until then (propose, commit, retransmits; dropped ones \
         too). The agents allocate by value (the default `[allocation]`): a bid is answered \
         `pending` and sent again at the owner's decision time, so 3 is the minimum (2 under \
         `policy = \"first-come\"`), and time to commit includes that deliberate wait, which \
         ends a decision lead before the window (10 s, four times that on the 4× clock, at \
         most 90 % of the horizon) or at its commit deadline. All of it is read from the agents' flight logs \
         (`schedule`, `request` and `armed` records); time to commit runs from the `proposed` \
         record to the `armed` one, in host time. `fired` is the windows both sides fired, checked by \
         `check_windows` (nothing outside its window or after an abort).",
        args.runs
    ));
    Ok(section)
}
