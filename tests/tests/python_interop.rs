//! A spot announced in JSON by a Python program (the `eclipse-zenoh` package) is ranked by a
//! running agent: it shows up in the agent's published plan.
//!
//! Needs Python with `eclipse-zenoh` 1.10.2: `bash .ci/test` installs it into a virtual
//! environment and points `ULTRASPOT_PYTHON` at it. Without it the test fails, saying so.

use std::process::Command;
use std::time::Duration;

use ultraspot_protocol::{Plan, SpotId};
use ultraspot_tests::*;

fn python() -> String {
    let python = std::env::var("ULTRASPOT_PYTHON").unwrap_or_else(|_| "python3".into());
    let has_zenoh =
        Command::new(&python).args(["-c", "import zenoh"]).output().is_ok_and(|o| o.status.success());
    assert!(
        has_zenoh,
        "{python} cannot import zenoh: install it with `pip install eclipse-zenoh==1.10.2` and set \
         ULTRASPOT_PYTHON to that interpreter (`bash .ci/test` does both)"
    );
    python
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spot_published_from_python_is_ranked_by_the_agent() {
    let python = python();
    let logs = std::env::temp_dir().join(format!("ultraspot-python-{}", std::process::id()));
    let port = free_port();
    let _ = ultraspot_binary();
    let visitor = AgentProcess::start(
        "visitor",
        &workspace().join("configs/hover-flyby/visitor.toml"),
        &[
            "--listen".into(),
            endpoint(port),
            "--connect".into(),
            endpoint(free_port()),
            "--sim-start".into(),
            format!("{}", sim_start_in(Duration::from_secs(2))),
        ],
        &logs,
    );
    let observer = Observer::connect(&[port]).await;
    let mut plans = observer.watch::<Plan>("swarm/b/plan").await;

    // The scenario's common clock starts at 2025-01-01T00:00:00Z; the spot is valid for its
    // first 200 s and sits on the visitor's track at east = 0.
    let epoch_ns: i64 = 1_735_689_600_000_000_000;
    let script = workspace().join("tests/python/publish_spot.py");
    let published = tokio::task::spawn_blocking(move || {
        Command::new(python)
            .arg(script)
            .arg(endpoint(port))
            .arg(epoch_ns.to_string())
            .arg((epoch_ns + 200_000_000_000).to_string())
            .output()
    })
    .await
    .expect("the publisher ran")
    .expect("python starts");
    assert!(
        published.status.success(),
        "publish_spot.py failed: {}",
        String::from_utf8_lossy(&published.stderr)
    );

    let py1 = SpotId::new("py1").expect("valid id");
    let ranked = tokio::time::timeout(Duration::from_secs(20), async {
        while let Some((_, plan)) = plans.recv().await {
            if let Some(entry) = plan.entries.iter().find(|e| e.spot.spot == py1) {
                return Some(entry.clone());
            }
        }
        None
    })
    .await;
    let log = visitor.output();
    let status = visitor.stop(Duration::from_secs(5));
    observer.close().await;
    let entry =
        ranked.ok().flatten().unwrap_or_else(|| panic!("the plan never held a/py1\nvisitor log:\n{log}"));
    // The route leaves east = −50 m at 5 s and ramps at 0.5 m/s² to 1 m/s: 2 s and 1 m. The
    // remaining 48.1 m to east = −0.9 m take 48.1 s: entry at 55.1 s, exit 1.8 s later.
    let entry_s = entry.entry_time.secs_since(ultraspot_protocol::CommonTime(epoch_ns));
    let exit_s = entry.exit_time.secs_since(ultraspot_protocol::CommonTime(epoch_ns));
    assert!(
        (entry_s - 55.1).abs() < 0.01 && (exit_s - 56.9).abs() < 0.01,
        "entry {entry_s} s, exit {exit_s} s"
    );
    assert!(status.success(), "clean exit: {status:?}");
}
