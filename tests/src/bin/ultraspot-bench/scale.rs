//! (b) Swarm scale: N agent processes as Zenoh clients of one `ultraspot router`, playing a
//! [`fleet`] of lanes of three owners and seven visitors (two agents: one of each). Measured
//! over the run: CPU per agent from `/proc/<pid>/stat`, messages per second as one subscriber
//! to `swarm/**` sees them, pose latency from its stamp to that subscriber, and the windows
//! committed and fired.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use ultraspot_protocol::codec::decode_with_encoding;
use ultraspot_protocol::{CommonTime, Pose};
use ultraspot_tests::scenarios::{fleet, fleet_end_s};
use ultraspot_tests::swarm::{
    Swarm, SwarmPlan, Topology, check_windows, percentiles, test_dir, write_scenario,
};

use crate::report::{Section, met};

#[derive(clap::Args)]
pub struct ScaleArgs {
    /// Swarm sizes: 2, or multiples of 10 (lanes of 3 owners and 7 visitors).
    #[arg(long, value_delimiter = ',', default_values_t = [2, 10, 50, 100])]
    agents: Vec<usize>,
    /// Common-clock seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
}

/// Share of all cores beyond which per-process CPU no longer shows the work asked for.
const SATURATED_SHARE: f64 = 0.8;

/// Cores of this machine.
fn cores() -> f64 {
    std::thread::available_parallelism().map_or(1.0, |n| n.get() as f64)
}

/// (lanes, owners per lane, visitors per lane) of a swarm of `n` agents.
fn layout(n: usize) -> anyhow::Result<(usize, usize, usize)> {
    match n {
        2..=9 => Ok((1, 1, n - 1)),
        n if n % 10 == 0 => Ok((n / 10, 3, 7)),
        _ => anyhow::bail!("{n} agents: use 2–9 or a multiple of 10"),
    }
}

/// CPU seconds (user + system) and resident MB of a process, from /proc.
fn usage(pid: u32, ticks_per_s: f64) -> Option<(f64, f64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name, which may itself hold spaces: state is field 3.
    let rest: Vec<&str> = stat.rsplit_once(") ")?.1.split_whitespace().collect();
    let ticks: f64 = rest.get(11)?.parse::<f64>().ok()? + rest.get(12)?.parse::<f64>().ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss_kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches(" kB")
        .trim()
        .parse()
        .ok()?;
    Some((ticks / ticks_per_s, rss_kb / 1024.0))
}

fn clock_ticks_per_s() -> anyhow::Result<f64> {
    let out = std::process::Command::new("getconf").arg("CLK_TCK").output().context("running getconf")?;
    String::from_utf8_lossy(&out.stdout).trim().parse().context("getconf CLK_TCK")
}

fn unix_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64)
}

struct Point {
    agents: usize,
    layout: (usize, usize, usize),
    seconds: f64,
    cpu_mean: f64,
    cpu_max: f64,
    /// Σ CPU of the agents and the router, % of one core.
    cpu_total: f64,
    rss_mean: f64,
    router_cpu: f64,
    alive: usize,
    messages_per_s: f64,
    latency: (i64, i64, i64),
    poses: usize,
    committed: usize,
    fired: usize,
    /// Mean per agent over the whole run of what it heard, per second of host time: spot
    /// announcements, peer poses, peer plans.
    heard_per_s: [f64; 3],
    /// The first line of a failed [`check_windows`], if one failed.
    violation: Option<String>,
}

async fn measure(n: usize, speed: f64, ticks_per_s: f64) -> anyhow::Result<Point> {
    let (lanes, owners, visitors) = layout(n)?;
    let name = format!("bench-scale-{n}");
    // Not the swarm's own directory, which `Swarm::start` empties first.
    let dir = test_dir(&format!("{name}-scenario"));
    let scenario = write_scenario(&dir, &name, &fleet(&name, lanes, owners, visitors));
    let end_s = fleet_end_s(owners, visitors);
    // Every clock is this host's; the allowance is for loops lagging on a loaded machine (see
    // `ten_by_three_plan`).
    let plan = SwarmPlan::new(scenario, speed, Topology::Router).with_peer_tolerance_ns(2_000_000_000);
    let mut swarm = Swarm::start(&name, &plan).await;

    let messages = Arc::new(AtomicU64::new(0));
    let latencies: Arc<Mutex<Vec<i64>>> = Arc::default();
    let (start_ns, epoch, rate) = ((swarm.start_unix_s * 1e9) as i64, swarm.epoch, speed);
    let wall_ns = move |t: CommonTime| start_ns + (t.nanos_since(epoch) as f64 / rate) as i64;
    let (count, seen) = (messages.clone(), latencies.clone());
    let _subscriber = swarm
        .observer()
        .session()
        .declare_subscriber("swarm/**")
        .callback(move |sample| {
            count.fetch_add(1, Ordering::Relaxed);
            if sample.key_expr().as_str().ends_with("/pose") {
                let now = unix_ns();
                let payload = sample.payload().to_bytes();
                if let Ok(pose) = decode_with_encoding::<Pose>(&payload, &sample.encoding().to_string())
                    && let Ok(mut v) = seen.lock()
                {
                    v.push(now - wall_ns(pose.time));
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to swarm/**: {e}"))?;

    // Measured from scenario time 3 s, when every agent plays, to the end of the last pass.
    swarm.run_until(3.0).await;
    let pids = swarm.pids();
    let router = swarm.router_pid();
    let before: Vec<Option<(f64, f64)>> = pids.iter().map(|(_, pid)| usage(*pid, ticks_per_s)).collect();
    let router_before = router.and_then(|pid| usage(pid, ticks_per_s));
    let messages_before = messages.load(Ordering::Relaxed);
    if let Ok(mut v) = latencies.lock() {
        v.clear();
    }
    let started = Instant::now();
    swarm.run_until(end_s).await;
    let seconds = started.elapsed().as_secs_f64();
    let after: Vec<Option<(f64, f64)>> = pids.iter().map(|(_, pid)| usage(*pid, ticks_per_s)).collect();
    let router_after = router.and_then(|pid| usage(pid, ticks_per_s));
    let messages_during = messages.load(Ordering::Relaxed) - messages_before;
    let mut latency = latencies.lock().map_err(|_| anyhow::anyhow!("poisoned"))?.clone();
    drop(_subscriber);
    let logs = swarm.stop().await;
    // A violated invariant is a result of the benchmark, reported in its row, not a crash
    // that loses the other swarm sizes.
    let checked =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| check_windows(&logs.all_fired(), &logs)));
    let (fired, violation) = match checked {
        Ok(windows) => (windows.len(), None),
        Err(panic) => {
            let text = panic.downcast_ref::<String>().map_or("a window check failed", String::as_str);
            (0, Some(text.lines().next().unwrap_or_default().to_owned()))
        }
    };

    let cpu: Vec<(f64, f64)> = before
        .iter()
        .zip(&after)
        .filter_map(|(b, a)| Some(((a.as_ref()?.0 - b.as_ref()?.0) / seconds * 100.0, a.as_ref()?.1)))
        .collect();
    let alive = cpu.len();
    let mean = |f: fn(&(f64, f64)) -> f64| cpu.iter().map(f).sum::<f64>() / alive.max(1) as f64;
    let committed: BTreeSet<(String, String)> = logs
        .records
        .keys()
        .flat_map(|uav| {
            logs.armed(uav)
                .into_iter()
                .filter(|a| a.window.visitor.as_str() == uav)
                .map(|a| (uav.clone(), a.window.spot.owner.to_string()))
                .collect::<Vec<_>>()
        })
        .collect();
    // What each agent heard by its stop, over its whole run (both from its summary).
    let heard: Vec<[f64; 3]> = logs
        .records
        .keys()
        .filter_map(|uav| {
            let summary = logs.summary(uav)?;
            let (h, run_s) = (summary.heard, summary.run_ms as f64 / 1e3);
            (run_s > 0.0).then(|| [h.spots, h.peer_poses, h.peer_plans].map(|x| x as f64 / run_s))
        })
        .collect();
    let heard_per_s = [0, 1, 2].map(|i| heard.iter().map(|h| h[i]).sum::<f64>() / heard.len().max(1) as f64);
    let router_cpu = match (router_before, router_after) {
        (Some(b), Some(a)) => (a.0 - b.0) / seconds * 100.0,
        _ => f64::NAN,
    };
    Ok(Point {
        agents: n,
        cpu_total: cpu.iter().map(|c| c.0).sum::<f64>() + router_cpu.max(0.0),
        heard_per_s,
        layout: (lanes, owners, visitors),
        seconds,
        cpu_mean: mean(|c| c.0),
        cpu_max: cpu.iter().map(|c| c.0).fold(0.0, f64::max),
        rss_mean: mean(|c| c.1),
        router_cpu,
        alive,
        messages_per_s: messages_during as f64 / seconds,
        poses: latency.len(),
        latency: percentiles(&mut latency),
        committed: committed.len(),
        fired,
        violation,
    })
}

pub async fn run(args: &ScaleArgs) -> anyhow::Result<Section> {
    let ticks_per_s = clock_ticks_per_s()?;
    let mut section = Section::new(
        "scale",
        "(b) Swarm scale: agent processes through one router",
        &[
            "agents",
            "lanes × (owners + visitors)",
            "run s",
            "CPU per agent, mean / max % of a core",
            "RSS per agent MB",
            "router CPU %",
            "Σ CPU % (100 = a core)",
            "messages/s",
            "heard per agent /s: spots + poses + plans",
            "pose latency p50 / p99 / max ms",
            "windows committed / fired / passes",
        ],
    );
    let mut points = Vec::new();
    for &n in &args.agents {
        println!("scale: {n} agents…");
        let p = measure(n, args.speed, ticks_per_s).await?;
        let (lanes, owners, visitors) = p.layout;
        let ms = |ns: i64| format!("{:.1}", ns as f64 / 1e6);
        section.rows.push(vec![
            format!(
                "{}{}",
                p.agents,
                if p.alive < p.agents { format!(" ({} alive)", p.alive) } else { String::new() }
            ),
            format!("{lanes} × ({owners} + {visitors})"),
            format!("{:.0}", p.seconds),
            format!("{:.1} / {:.1}", p.cpu_mean, p.cpu_max),
            format!("{:.0}", p.rss_mean),
            format!("{:.1}", p.router_cpu),
            format!("{:.0}", p.cpu_total),
            format!("{:.0}", p.messages_per_s),
            format!("{:.1} + {:.1} + {:.1}", p.heard_per_s[0], p.heard_per_s[1], p.heard_per_s[2]),
            format!("{} / {} / {} ({} poses)", ms(p.latency.0), ms(p.latency.1), ms(p.latency.2), p.poses),
            match &p.violation {
                None => format!("{} / {} / {}", p.committed, p.fired, lanes * owners * visitors),
                Some(v) => format!(
                    "{} / – / {}; **window check failed**: {v}",
                    p.committed,
                    lanes * owners * visitors
                ),
            },
        ]);
        points.push(p);
    }
    if let (Some(small), Some(large)) = (points.iter().find(|p| p.agents >= 10), points.last()) {
        let ratio = large.cpu_mean / small.cpu_mean.max(f64::MIN_POSITIVE);
        // A saturated machine caps every process's share, which would look flat.
        let saturated = large.cpu_total >= SATURATED_SHARE * cores() * 100.0;
        // "Flat" read as: the largest swarm's CPU per agent within 1.5× of the 10-agent one's.
        section.verdicts.push(format!(
            "flat CPU per agent up to {}: {} ({:.1} % at {} agents vs {:.1} % at {}: {ratio:.2}×; flat read as ≤ 1.5×{})",
            large.agents,
            if saturated {
                "**not measurable**".to_owned()
            } else {
                met(ratio <= 1.5 && large.alive == large.agents).to_owned()
            },
            large.cpu_mean,
            large.agents,
            small.cpu_mean,
            small.agents,
            if saturated {
                format!("; the machine was saturated: Σ CPU {:.0} % of {:.0} %", large.cpu_total, cores() * 100.0)
            } else {
                String::new()
            }
        ));
    }
    section.notes.push(format!(
        "Release `ultraspot agent` processes, each a Zenoh client of one `ultraspot router` on \
         127.0.0.1, playing one simulated world at {}× (poses at 10 Hz per UAV, the low end of \
         SPEC §4; visitors carry no Wi-Wi devices and negotiate from their routes; lanes are \
         40 m apart so no visitor crosses another lane's spots). Every agent hears every \
         liveliness token, but poses and plans only from the peers it follows \
         (`link::PeerFeed`): the owners whose spots its route crosses and the visitors with a \
         schedule at its own spots; and spots only from the 20 m ground cells within 20 m of \
         its route (`link::SpotFeed`, `protocol::area`). Heard per agent is counted by each agent itself \
         (the `summary` record closing its flight log), over its whole run. \
         Measured from scenario second 3 to the end of the last pass: CPU = Δ(utime + stime) \
         / wall time per process (100 % = one core; the machine has two); messages/s = samples \
         under `swarm/**` that one observer session (a peer of the router) received (the \
         verbatim `@area` copies of spot announcements are not under it); pose \
         latency = the observer's receive time minus the pose's stamp on the common clock \
         mapped to host time (this includes the source releasing the pose at its stamp). Each \
         agent simulates its own UAV and its links only (`ultraspot_sim::measurements`). \
         Σ CPU is the agents' and the router's together; above 80 % of the cores the machine \
         is saturated and the CPU per agent is a share, not a cost.",
        args.speed
    ));
    Ok(section)
}
