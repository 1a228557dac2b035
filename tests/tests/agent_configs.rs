//! The agents the scenario runner flies in process are the agents the binary runs: for every
//! UAV of every shipped scenario file, the `agent.toml` written for it reads back, through
//! the agent's own parser, into exactly the node settings the runner builds its node from.

use ultraspot_agent::config::{AgentConfig, Overrides};
use ultraspot_sim::Scenario;
use ultraspot_sim::agents::{agent_toml, node_settings};
use ultraspot_tests::workspace;

#[test]
fn every_scenario_uavs_agent_toml_reads_back_as_the_settings_the_runner_flies() {
    let dir = workspace().join("scenarios/files");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|path| path.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let mut checked = 0;
    for path in &files {
        let file = Scenario::load(path).unwrap_or_else(|e| panic!("{e}"));
        for variant in file.variants() {
            let scenario = &variant.scenario;
            for uav in scenario.uavs.iter().map(|u| &u.id) {
                let text = agent_toml(scenario, path, uav, 3, 10.0)
                    .unwrap_or_else(|| panic!("{}: {uav} has an agent.toml", path.display()));
                let origin = format!("the agent.toml of {uav} in {}", path.display());
                let config = AgentConfig::parse(&text, &origin, &Overrides::default())
                    .unwrap_or_else(|e| panic!("{e}\n{text}"));
                let flown =
                    node_settings(scenario, uav).unwrap_or_else(|| panic!("{uav} is in the scenario"));
                assert_eq!(config.node_settings(), flown, "{origin}:\n{text}");
                assert_eq!(flown.check(), Ok(()), "{origin}");
                checked += 1;
            }
        }
    }
    assert!(checked >= 20, "every UAV of the {} shipped files: {checked} agents", files.len());
}
