//! The layout the viewer opens with: the 3D swarm on the left, the plots stacked on the right,
//! states and events under the 3D view. Built from the same [`paths`] the mapping logs to.

use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial3DView, StateTimelineView,
    Tabs, TextLogView, TimePanel, TimeSeriesView, Vertical,
};

use crate::paths;

/// The default blueprint of every ultraspot recording.
pub fn swarm() -> Blueprint {
    Blueprint::new(
        Horizontal::new([
            Vertical::new([swarm_3d(), states_and_events()]).with_row_shares([3.0, 1.0]).into(),
            plots(),
        ])
        .with_column_shares([3.0, 2.0]),
    )
    // The operator's screen goes to the swarm: the side panels open on demand.
    .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
    .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
    .with_time_panel(TimePanel::new().with_timeline(paths::COMMON_TIME).with_state(PanelState::Collapsed))
    .with_auto_views(false)
}

/// The whole swarm, and beside it the spots alone: a 100 m flight makes a 1.8 m spot a few
/// pixels in the overview, and the close-up's camera fits the beams only.
fn swarm_3d() -> ContainerLike {
    Horizontal::new([
        Spatial3DView::new("Swarm").with_origin(paths::WORLD).into(),
        Spatial3DView::new("Spots")
            .with_origin(paths::WORLD)
            .with_contents([paths::subtree(paths::SPOTS), paths::subtree(paths::BEAMS)])
            .into(),
    ])
    .with_column_shares([2.0, 1.0])
    .into()
}

fn states_and_events() -> ContainerLike {
    Tabs::new([
        TextLogView::new("Events").with_origin(paths::EVENTS).into(),
        StateTimelineView::new("States").with_origin(paths::STATES).into(),
    ])
    .into()
}

fn plots() -> ContainerLike {
    Vertical::new([
        series("RSSI (dBm)", paths::RSSI),
        series("Phase (rad)", paths::PHASE),
        series("Distance to peer (m)", paths::DISTANCE),
        series("Time to spot entry / exit (s)", paths::TIMING),
    ])
    .into()
}

fn series(name: &str, origin: &str) -> ContainerLike {
    TimeSeriesView::new(name).with_origin(origin).into()
}
