//! The layout the viewer opens with: on the left the pass in 3D, wide, and under it the whole
//! swarm beside the events and states; on the right the plots, stacked. Built from the same
//! [`paths`] the mapping logs to.

use rerun::blueprint::components::{PanelState, PlayState};
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial3DView, StateTimelineView,
    Tabs, TextLogView, TimePanel, TimeSeriesView, Vertical,
};

use crate::paths;

/// The default blueprint of every ultraspot recording.
pub fn swarm() -> Blueprint {
    Blueprint::new(
        Horizontal::new([
            Vertical::new([
                pass_3d(),
                Horizontal::new([swarm_3d(), states_and_events()]).with_column_shares([1.0, 1.0]).into(),
            ])
            .with_row_shares([3.0, 2.0])
            .into(),
            plots(),
        ])
        .with_column_shares([3.0, 2.0]),
    )
    // The operator's screen goes to the swarm: the side panels open on demand.
    .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
    .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
    // Following: a live swarm is shown as it is now, a recording at its end (cut it with
    // `--until` to end on the moment that matters); the operator scrubs back from there.
    .with_time_panel(
        TimePanel::new()
            .with_timeline(paths::COMMON_TIME)
            .with_play_state(PlayState::Following)
            .with_state(PanelState::Collapsed),
    )
    .with_auto_views(false)
}

/// Where the visitor meets the beam. A 3D view fits its camera to what it shows, so this one
/// leaves out what spans the whole flight (trails, routes, GNSS fixes): it frames the UAVs,
/// their last seconds of trail, the beams, spots and links, where a 1.2 m UAV and a 1.8 m spot
/// are large enough to read. Wide, because the viewer's fit leaves little margin sideways.
fn pass_3d() -> ContainerLike {
    Spatial3DView::new("Pass")
        .with_origin(paths::WORLD)
        .with_contents(
            [paths::UAVS, paths::RECENT_TRAILS, paths::BEAMS, paths::SPOTS, paths::LINKS].map(paths::subtree),
        )
        .into()
}

/// The whole flight: everything but the recent trails, which would only draw over the full ones.
fn swarm_3d() -> ContainerLike {
    Spatial3DView::new("Swarm")
        .with_origin(paths::WORLD)
        .with_contents([paths::subtree(paths::WORLD), paths::without_subtree(paths::RECENT_TRAILS)])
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
