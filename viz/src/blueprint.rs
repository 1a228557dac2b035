//! The layout the viewer opens with: on the left the pass in 3D, wide, and under it the whole
//! swarm beside the events and states; on the right the plots, stacked. Built from the same
//! [`paths`] the mapping logs to.

use rerun::blueprint::components::{Corner2D, PanelState, PlayState, TimeRange};
use rerun::blueprint::{
    Blueprint, BlueprintActivation, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial3DView,
    StateTimelineView, Tabs, TextLogView, TimePanel, TimeSeriesView, Vertical,
};
use rerun::external::re_log_types::BlueprintActivationCommand;
use rerun::external::re_sdk_types::blueprint::archetypes::{PlotLegend, TimeAxis};
use rerun::external::re_sdk_types::datatypes::{self, TimeInt, TimeRangeBoundary};
use rerun::log::{Chunk, LogMsg};
use rerun::{RecordingStream, RecordingStreamBuilder, RecordingStreamResult, StoreKind};

use crate::paths;

/// Sends [`swarm`] to `recording`, every time-series view showing the same time range,
/// [`PLOT_PAST_NS`] before the time cursor to [`PLOT_AHEAD_NS`] after it (live, the pass under
/// way; in a recording, wherever the operator scrubs to), its legend in the top-left corner.
///
/// The Rust blueprint builder of Rerun 0.36 sets no view property of a time-series view, so the
/// layout is built into a scratch stream, read back, and sent with those properties added to
/// its views: what the Python SDK's `TimeSeriesView(axis_x=…, plot_legend=…)` writes.
pub fn send(recording: &RecordingStream) -> RecordingStreamResult<()> {
    let app_id = recording.store_info().map(|info| info.application_id().clone());
    let app_id = app_id.unwrap_or_else(|| crate::recorder::APP_ID.into());
    let (scratch, storage) = RecordingStreamBuilder::new(app_id.clone()).memory()?;
    swarm().send(&scratch, BlueprintActivation { make_active: true, make_default: true })?;
    let mut layout: Vec<LogMsg> = storage
        .take()
        .into_iter()
        .filter(|m| {
            m.store_id().kind() == StoreKind::Blueprint && !matches!(m, LogMsg::BlueprintActivationCommand(_))
        })
        .collect();
    let Some(blueprint_id) = layout.first().map(|m| m.store_id().clone()) else { return Ok(()) };
    let time_series: Vec<String> = layout
        .iter()
        .filter_map(|m| match m {
            LogMsg::ArrowMsg(_, arrow) => Chunk::from_arrow_msg(arrow).ok(),
            _ => None,
        })
        .filter(|chunk| view_class(chunk).as_deref() == Some("TimeSeries"))
        .map(|chunk| chunk.entity_path().to_string())
        .collect();
    let (properties, property_storage) = RecordingStreamBuilder::new(app_id)
        .recording_id(blueprint_id.recording_id().clone())
        .blueprint()
        .memory()?;
    // Where the viewer looks for blueprint data, as the SDK's own layout does.
    properties.set_time_sequence("blueprint", 0);
    let range = TimeRange(datatypes::TimeRange {
        start: TimeRangeBoundary::CursorRelative(TimeInt(-PLOT_PAST_NS)),
        end: TimeRangeBoundary::CursorRelative(TimeInt(PLOT_AHEAD_NS)),
    });
    for view in &time_series {
        // Not linked (a link overrides the range, and linked plots fit one another's data).
        properties.log(format!("{view}/TimeAxis"), &TimeAxis::new().with_view_range(range))?;
        properties.log(format!("{view}/PlotLegend"), &PlotLegend::new().with_corner(Corner2D::LeftTop))?;
    }
    layout.extend(property_storage.take().into_iter().filter(|m| matches!(m, LogMsg::ArrowMsg(..))));
    recording.send_blueprint(
        layout,
        BlueprintActivationCommand { blueprint_id, make_active: true, make_default: true },
    );
    Ok(())
}

/// How far back from the time cursor every plot reaches, ns: a fly-by's whole approach from the
/// lock, at the paper's speeds.
pub const PLOT_PAST_NS: i64 = 45_000_000_000;
/// How far ahead of the time cursor every plot reaches, ns: the predictions and windows ahead.
pub const PLOT_AHEAD_NS: i64 = 5_000_000_000;

/// The class of the view a blueprint chunk describes, if it describes one.
fn view_class(chunk: &Chunk) -> Option<String> {
    let (component, _) = chunk.components().iter().find(|(c, _)| **c == "ViewBlueprint:class_identifier")?;
    let class = chunk.iter_slices::<String>(*component).next()?.first()?.to_string();
    Some(class)
}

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

/// The pass on one time axis (the same range in every plot, see [`send`]): when the fusion says
/// the visitor enters and leaves (±σ) against the windows proposed, committed and fired, the
/// truth and the stay inside; the same for every method behind a tab; the distances; Wi-Wi,
/// with RSSI and the wrapped phase behind tabs.
fn plots() -> ContainerLike {
    Vertical::new([
        Tabs::new([
            TimeSeriesView::new(TIMING_FUSION_VIEW)
                .with_origin(paths::TIMING)
                .with_contents(
                    [paths::TIMING_FUSION, paths::TIMING_TRUTH, paths::TIMING_WINDOW, paths::TIMING_INSIDE]
                        .map(paths::subtree),
                )
                .into(),
            series(TIMING_ALL_VIEW, paths::TIMING),
        ])
        .into(),
        series("Distance to the owner (m)", paths::DISTANCE),
        Tabs::new([
            series("Wi-Wi range to the master: from phase vs from poses (m)", paths::RANGE),
            series("RSSI (dBm)", paths::RSSI),
            series("Wi-Wi phase, wrapped (rad)", paths::PHASE),
        ])
        .into(),
    ])
    .with_row_shares([3.0, 1.3, 1.7])
    .into()
}

/// The name of the timing plot of the fusion (what flies by default), the windows and the truth.
pub const TIMING_FUSION_VIEW: &str = "Entry / exit by the fusion ±σ, windows, truth (s since the start)";
/// The name of the timing plot of every method.
pub const TIMING_ALL_VIEW: &str = "… by every method";

fn series(name: &str, origin: &str) -> ContainerLike {
    TimeSeriesView::new(name).with_origin(origin).into()
}
