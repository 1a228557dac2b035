//! PNG plots of a run: one pass in detail and the error distribution of every pass.
//!
//! Text is drawn with DejaVu Sans embedded from the `dejavu` crate (plotters' `ab_glyph`
//! backend), so plotting needs no system fonts or fontconfig. Times on the x axes are seconds
//! from the true entry of the pass (negative before it).

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::{CommonTime, FixKind, UavId};

use crate::evaluation::{Method, PassEvaluation, fixes, record_time};

/// Why a plot was not written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("drawing {path}: {message}")]
    Draw { path: PathBuf, message: String },
    #[error("the embedded font was rejected: {0}")]
    Font(String),
}

type Result<T> = std::result::Result<T, PlotError>;

const SIZE: (u32, u32) = (1000, 560);
const FONT: &str = "sans-serif";

/// Colour of each method in every plot.
fn colour(method: Method) -> RGBColor {
    match method {
        Method::Paper => RGBColor(214, 39, 40),
        Method::Fusion => RGBColor(31, 119, 180),
        Method::Rtk => RGBColor(44, 160, 44),
        Method::Gnss => RGBColor(148, 103, 189),
    }
}

const DEVICE_COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn register_font() -> Result<()> {
    static ONCE: Once = Once::new();
    let mut outcome = Ok(());
    ONCE.call_once(|| {
        outcome = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| PlotError::Font("DejaVu Sans".into()));
    });
    outcome
}

/// Draws one chart into `path`: `draw` gets the root area; any plotters error is reported
/// with the file name.
fn chart(
    path: &Path,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> std::result::Result<(), String>,
) -> Result<()> {
    register_font()?;
    let failed = |message: String| PlotError::Draw { path: path.to_owned(), message };
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| failed(e.to_string()))?;
    draw(&root).map_err(failed)?;
    root.present().map_err(|e| failed(e.to_string()))
}

/// A chart on a bitmap with the coordinates `X` and `Y` describe.
type Chart<'a, 'b, X, Y> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<<X as AsRangedCoord>::CoordDescType, <Y as AsRangedCoord>::CoordDescType>,
>;

/// The axes every chart here shares: a caption, labelled axes and a light mesh, in the house
/// fonts and margins.
fn axes<'a, 'b, X, Y>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    caption: &str,
    (x, x_desc): (X, &str),
    (y, y_desc): (Y, &str),
) -> std::result::Result<Chart<'a, 'b, X, Y>, String>
where
    X: AsRangedCoord,
    Y: AsRangedCoord,
    X::CoordDescType: ValueFormatter<X::Value>,
    Y::CoordDescType: ValueFormatter<Y::Value>,
{
    let mut chart = ChartBuilder::on(root)
        .caption(caption, (FONT, 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FONT, 14))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// Smallest and largest of `values`, widened by 5 % (and never empty).
fn span(values: impl IntoIterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad)..(hi + pad)
}

/// A series with its legend entry, in the chart's colour.
macro_rules! legend_series {
    ($chart:expr, $series:expr, $label:expr, $colour:expr) => {{
        let colour = $colour;
        $chart
            .draw_series($series)
            .map_err(|e| e.to_string())?
            .label($label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3)));
    }};
}

fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> std::result::Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(|e| e.to_string())
}

/// The detail plots of one pass into `dir`: distance, RSSI, phase and entry convergence.
pub fn pass_plots(records: &[LogRecord], pass: &PassEvaluation, dir: &Path) -> Result<()> {
    let entry = pass.truth.entry_time;
    let secs = |t: CommonTime| t.secs_since(entry);
    // The window the estimators work in: from 10 s before the start to 2 s after the exit.
    let from = secs(pass.start) - 10.0;
    let to = secs(pass.truth.exit_time) + 2.0;
    let in_window = |t: f64| (from..=to).contains(&t);
    let title = format!(
        "{} through {}/{}, lead {:.2} s",
        pass.truth.uav.as_str(),
        pass.truth.spot.owner.as_str(),
        pass.truth.spot.spot.as_str(),
        pass.lead_s
    );
    distance_plot(records, pass, &dir.join("distance.png"), &title, from..to)?;
    let link = DeviceLink { uav: &pass.truth.uav, peer: &pass.truth.spot.owner, origin: entry };
    let x_label = "time from true entry, s";
    device_plot(records, &link, &dir.join("rssi.png"), &title, (from..to, x_label), Quantity::Rssi)?;
    device_plot(records, &link, &dir.join("phase.png"), &title, (from..to, x_label), Quantity::Phase)?;

    chart(&dir.join("entry-convergence.png"), |root| {
        let tracks: Vec<(Method, Vec<(f64, f64)>)> = pass
            .methods
            .iter()
            .map(|m| {
                let points = m
                    .track
                    .iter()
                    .map(|p| (secs(p.time), p.entry_time.nanos_since(entry) as f64 / 1e6))
                    .filter(|(t, _)| in_window(*t) && *t <= 0.0)
                    .collect();
                (m.method, points)
            })
            .collect();
        let limit = 2000.0;
        let mut chart = axes(
            root,
            &format!("Predicted entry − true entry — {title}"),
            (from..0.0, "time from true entry, s"),
            (-limit..limit, "entry error, ms (clipped at ±2 s)"),
        )?;
        for (method, points) in tracks {
            let clipped = points.into_iter().map(|(t, e)| (t, e.clamp(-limit, limit)));
            legend_series!(
                chart,
                LineSeries::new(clipped, colour(method).stroke_width(2)),
                method.name(),
                colour(method)
            );
        }
        let start = secs(pass.start);
        chart
            .draw_series(LineSeries::new([(start, -limit), (start, limit)], BLACK.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label("estimator start")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        legend(&mut chart)
    })
}

/// The estimated body-centre distance of every Wi-Wi method against the RTK distance (the
/// paper's Fig. 12 reference).
fn distance_plot(
    records: &[LogRecord],
    pass: &PassEvaluation,
    path: &Path,
    title: &str,
    window: std::ops::Range<f64>,
) -> Result<()> {
    let entry = pass.truth.entry_time;
    let secs = |t: CommonTime| t.secs_since(entry);
    let (visitor, owner) = (&pass.truth.uav, &pass.truth.spot.owner);
    let owner_fixes: Vec<_> = fixes(records, owner, FixKind::Rtk).collect();
    // Pair each visitor fix with the owner's latest: both run at 10 Hz.
    let rtk: Vec<(f64, f64)> = fixes(records, visitor, FixKind::Rtk)
        .filter_map(|v| {
            let o = owner_fixes.iter().take_while(|o| o.time <= v.time).last()?;
            Some((secs(v.time), v.geodetic().distance_m(&o.geodetic())))
        })
        .filter(|(t, _)| window.contains(t))
        .collect();
    let estimates: Vec<(Method, Vec<(f64, f64)>)> = [Method::Paper, Method::Fusion]
        .into_iter()
        .filter_map(|method| {
            let run = pass.method(method)?;
            let points = run
                .track
                .iter()
                .map(|p| (secs(p.time), p.distance_m))
                .filter(|(t, _)| window.contains(t))
                .collect();
            Some((method, points))
        })
        .collect();
    let y = span(rtk.iter().map(|(_, d)| *d));
    chart(path, |root| {
        let mut chart = axes(
            root,
            &format!("Distance visitor–owner — {title}"),
            (window.clone(), "time from true entry, s"),
            (y, "body-centre distance, m"),
        )?;
        legend_series!(chart, LineSeries::new(rtk, BLACK.stroke_width(3)), "RTK-GNSS (reference)", BLACK);
        for (method, points) in estimates {
            legend_series!(
                chart,
                LineSeries::new(points, colour(method).stroke_width(2)),
                method.name(),
                colour(method)
            );
        }
        legend(&mut chart)
    })
}

#[derive(Clone, Copy)]
enum Quantity {
    Rssi,
    Phase,
}

/// The Wi-Wi link a device plot shows: `uav`'s slaves to `peer`'s master, with times in
/// seconds from `origin`.
struct DeviceLink<'a> {
    uav: &'a UavId,
    peer: &'a UavId,
    origin: CommonTime,
}

/// The RSSI and phase plots of a run without a spot pass (the anechoic turntable, paper
/// Fig. 10–11): every device of the first Wi-Wi link over the whole run.
pub fn calibration_plots(records: &[LogRecord], dir: &Path, title: &str) -> Result<()> {
    let Some(first) = records.iter().find_map(|r| match r {
        LogRecord::Wiwi(w) => Some(w),
        _ => None,
    }) else {
        return Ok(());
    };
    let link = DeviceLink { uav: &first.uav, peer: &first.peer, origin: first.time };
    let end = records.iter().filter_map(record_time).max().map_or(0.0, |t| t.secs_since(first.time));
    let x = (0.0..end.max(1.0), "time from the first report, s");
    device_plot(records, &link, &dir.join("rssi.png"), title, x.clone(), Quantity::Rssi)?;
    device_plot(records, &link, &dir.join("phase.png"), title, x, Quantity::Phase)
}

/// RSSI (dBm) or phase (rad) of each device of `link`, over the x-axis span and label `x`.
fn device_plot(
    records: &[LogRecord],
    link: &DeviceLink,
    path: &Path,
    title: &str,
    x: (std::ops::Range<f64>, &str),
    quantity: Quantity,
) -> Result<()> {
    let (window, x_label) = x;
    let mut devices: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for record in records {
        let LogRecord::Wiwi(w) = record else { continue };
        if &w.uav != link.uav || &w.peer != link.peer {
            continue;
        }
        let t = w.time.secs_since(link.origin);
        if !window.contains(&t) {
            continue;
        }
        let value = match quantity {
            Quantity::Rssi => w.rssi_dbm,
            Quantity::Phase => w.phase_rad,
        };
        match devices.iter_mut().find(|(d, _)| d == w.device.as_str()) {
            Some((_, points)) => points.push((t, value)),
            None => devices.push((w.device.as_str().to_owned(), vec![(t, value)])),
        }
    }
    // In name order, so that a device keeps its colour and legend place from plot to plot.
    devices.sort_by(|a, b| a.0.cmp(&b.0));
    let (name, unit, y) = match quantity {
        Quantity::Rssi => {
            ("RSSI", "RSSI, dBm", span(devices.iter().flat_map(|(_, p)| p.iter().map(|(_, v)| *v))))
        }
        Quantity::Phase => ("Phase", "reported phase, rad", -3.3..3.3),
    };
    chart(path, |root| {
        let mut chart = axes(
            root,
            &format!("{name} per device (gaps are lost reports) — {title}"),
            (window.clone(), x_label),
            (y, unit),
        )?;
        for (i, (device, points)) in devices.into_iter().enumerate() {
            let c = DEVICE_COLOURS[i % DEVICE_COLOURS.len()];
            // Phase wraps: points, not lines, or every wrap would draw a vertical stroke.
            let dots = points.into_iter().map(move |p| Circle::new(p, 2, c.filled()));
            legend_series!(chart, dots, device, c);
        }
        legend(&mut chart)
    })
}

/// The empirical CDF of |entry error| of every method over `passes`, log-scaled in ms.
pub fn error_cdf(passes: &[&PassEvaluation], path: &Path) -> Result<()> {
    let curves: Vec<(Method, Vec<f64>)> = Method::ALL
        .into_iter()
        .map(|method| {
            let mut errors: Vec<f64> = passes
                .iter()
                .filter_map(|p| p.method(method)?.score)
                .map(|s| s.entry_error_ms.abs().max(1.0))
                .collect();
            errors.sort_by(f64::total_cmp);
            (method, errors)
        })
        .collect();
    let max = curves.iter().flat_map(|(_, e)| e.last().copied()).fold(10.0, f64::max) * 1.2;
    chart(path, |root| {
        let mut chart = axes(
            root,
            &format!("|entry error| at the estimator start, {} passes", passes.len()),
            ((1.0..max).log_scale(), "|entry error|, ms (log)"),
            (0.0..1.0, "share of passes"),
        )?;
        for (method, errors) in curves {
            let n = errors.len() as f64;
            let steps: Vec<(f64, f64)> = errors
                .iter()
                .enumerate()
                .flat_map(|(i, &e)| [(e, i as f64 / n), (e, (i + 1) as f64 / n)])
                .collect();
            legend_series!(
                chart,
                LineSeries::new(steps, colour(method).stroke_width(2)),
                method.name(),
                colour(method)
            );
        }
        legend(&mut chart)
    })
}
