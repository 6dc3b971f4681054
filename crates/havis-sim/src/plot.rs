//! PNG figures: the transmissibility sweep (paper Figure 10) and controller voltage traces
//! (Figures 11/12).
//!
//! # Design
//! `plotters` with its bitmap backend and its `ab_glyph` text renderer. The font (DejaVu
//! Sans, Bitstream Vera licence, `assets/DejaVuSans-LICENSE.txt`) is compiled into the
//! binary and registered once as `sans-serif`, so no system font lookup happens at run time
//! and a fresh machine renders the same pixels. Colours encode the mode, the line style the
//! plant (solid nominal, dashed drifted). Non-finite or non-positive |T| values (an unstable
//! or missing run) break the curve instead of being drawn on a log axis.

use core::fmt;
use std::path::Path;
use std::sync::Once;

use plotters::coord::combinators::WithKeyPoints;
use plotters::element::ComposedElement;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::mcap_log::{LogData, TOPIC_CONTROLLER};
use crate::output::SweepResult;

/// The paper's headline: the hybrid keeps |T| below 0.63 over the whole range.
pub const PAPER_BOUND: f64 = 0.63;

/// Figure size in pixels (readable when scaled to a page width).
pub const SIZE_PX: (u32, u32) = (1200, 800);

pub(crate) const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

pub(crate) fn register_font() {
    REGISTER.call_once(|| {
        // The bytes are a valid TrueType file (checked by the plot tests); a failure here
        // would surface as a text-drawing error from plotters, not as a panic.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

/// A failed figure: the file and plotters' message.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotError {
    /// The PNG being drawn.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "cannot draw {}: {}", self.path, self.message)
    }
}

impl std::error::Error for PlotError {}

pub(crate) fn err<E: fmt::Debug>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError { path: path.display().to_string(), message: plain(&format!("{e:?}")) }
}

/// plotters' errors show their cause only as `Debug` text (the bitmap backend's `Display`
/// is its `Debug`, with no `source()`), nested four deep: for an I/O error in it the OS's
/// message alone (`No space left on device (os error 28)`), else the text as it is.
fn plain(debug: &str) -> String {
    // An io::Error's Debug: `Custom { kind: .., error: "TEXT" }` or
    // `Os { code: N, kind: .., message: "TEXT" }`.
    let quoted = |key: &str| {
        let at = debug.find(key)? + key.len();
        let end = debug[at..].find('"')?;
        Some(debug[at..at + end].to_owned())
    };
    if let Some(t) = quoted("error: \"") {
        return t;
    }
    if let (Some(t), Some(code)) = (quoted("message: \""), debug.find("code: ")) {
        let n: String = debug[code + 6..].chars().take_while(char::is_ascii_digit).collect();
        return format!("{t} (os error {n})");
    }
    debug.to_owned()
}

/// The mode palette, by place in `Mode::ALL`: the "tab10" colours, grey for the passive
/// isolator, red for the default hybrid; a new mode takes the next one (a test holds the
/// palette at least as long as `Mode::ALL`).
const PALETTE: [RGBColor; 10] = [
    RGBColor(60, 60, 60),
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(214, 39, 40),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(127, 127, 127),
];

/// What a name that is no mode is drawn in (tab10's pink, in no place of [`PALETTE`]).
const NOT_A_MODE: RGBColor = RGBColor(227, 119, 194);

/// One colour per controller mode, by its place in `Mode::ALL` ([`PALETTE`]);
/// [`NOT_A_MODE`] for a name that is no mode.
fn mode_colour(mode: &str) -> RGBColor {
    use havis_core::controller::Mode;
    Mode::ALL.iter().position(|m| m.as_str() == mode).and_then(|i| PALETTE.get(i).copied()).unwrap_or(NOT_A_MODE)
}

/// Legend sample width, px: plotters puts the label text ~20 px after the sample's origin.
const LEGEND_PX: i32 = 18;

/// A legend sample: two strokes, joined (solid) or with a gap (dashed), so that both kinds
/// have one type.
type Sample<DB> = ComposedElement<(i32, i32), DB, PathElement<(i32, i32)>, PathElement<(i32, i32)>>;

fn legend_sample<DB: DrawingBackend>(x: i32, y: i32, style: ShapeStyle, dashed: bool) -> Sample<DB> {
    let (end1, start2) = if dashed { (6, 11) } else { (LEGEND_PX / 2, LEGEND_PX / 2) };
    EmptyElement::at((x, y))
        + PathElement::new(vec![(0, 0), (end1, 0)], style)
        + PathElement::new(vec![(start2, 0), (LEGEND_PX, 0)], style)
}

fn solid_legend<DB: DrawingBackend>(x: i32, y: i32, style: ShapeStyle) -> Sample<DB> {
    legend_sample(x, y, style, false)
}

fn dash_legend<DB: DrawingBackend>(x: i32, y: i32, style: ShapeStyle) -> Sample<DB> {
    legend_sample(x, y, style, true)
}

/// Width of the legend strip beside a chart, px: the longest label ("hybrid-paper
/// (drifted)", 22 characters at 20 pt, about 11 px each) after a sample and its gap.
const LEGEND_STRIP_PX: u32 = 300;

/// One legend row: its label, line style, and whether the line is dashed.
type LegendEntry = (String, ShapeStyle, bool);

/// Draw a legend in `area`, a strip beside the chart, so that it never covers data: one row
/// per entry from `top_px` down, a sample in the entry's style and its label.
fn side_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    path: &Path,
    entries: &[LegendEntry],
    font_pt: u32,
    top_px: i32,
) -> Result<(), PlotError> {
    let e = err(path);
    let row = font_pt as i32 * 3 / 2;
    for (k, (label, style, dashed)) in entries.iter().enumerate() {
        let y = top_px + k as i32 * row;
        area.draw(&legend_sample(8, y + row / 2, *style, *dashed)).map_err(&e)?;
        area.draw(&Text::new(label.clone(), (8 + LEGEND_PX + 10, y + row / 4), (FONT, font_pt).into_font()))
            .map_err(&e)?;
    }
    Ok(())
}

/// Split `(x, y)` points into runs of drawable points (finite, and > 0 for log axes).
fn segments(x: &[f64], y: &[f64], log_y: bool) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new()];
    for (&a, &b) in x.iter().zip(y) {
        if a.is_finite() && b.is_finite() && (!log_y || b > 0.0) {
            if let Some(s) = out.last_mut() {
                s.push((a, b));
            }
        } else if out.last().is_some_and(|s| !s.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

/// Labelled ticks of a log axis: 1, 2, 5 times each power of ten within `[lo, hi]`.
fn one_two_five(lo: f64, hi: f64) -> Vec<f64> {
    decades(lo, hi, &[1.0, 2.0, 5.0])
}

/// Grid lines of a log axis: 1..9 times each power of ten within `[lo, hi]`.
fn light_points(lo: f64, hi: f64) -> Vec<f64> {
    decades(lo, hi, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
}

fn decades(lo: f64, hi: f64, mantissas: &[f64]) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo && hi.is_finite()) {
        return Vec::new();
    }
    let (e0, e1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    (e0..=e1)
        .flat_map(|e| mantissas.iter().map(move |m| m * 10f64.powi(e)))
        // Round away the float noise of m * 10^e (0.30000000000000004) before labelling.
        .map(|v| format!("{v:.12e}").parse::<f64>().unwrap_or(v))
        .filter(|v| *v >= lo * (1.0 - 1e-9) && *v <= hi * (1.0 + 1e-9))
        .collect()
}

/// Smallest and largest positive finite value, if any.
fn finite_span(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.filter(|v| v.is_finite() && *v > 0.0).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((a, b)) => Some((a.min(v), b.max(v))),
    })
}

/// Decade-aligned log range covering `values` (positive finite ones) and `must` points.
fn log_range(values: impl Iterator<Item = f64>, must: &[f64]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for v in values.chain(must.iter().copied()).filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(lo.is_finite() && hi > 0.0) {
        return (0.01, 10.0);
    }
    (10f64.powf(lo.log10().floor()), 10f64.powf(hi.log10().ceil()))
}

/// The look of a log-log chart: caption and its size, axis descriptions and their size, tick
/// label size (pt), margin and x label area (px), and whether the 2-3-4... light grid is drawn.
struct LogLog<'a> {
    caption: &'a str,
    caption_pt: u32,
    axes: (&'a str, &'a str),
    desc_pt: u32,
    label_pt: u32,
    margin_px: u32,
    x_area_px: u32,
    light_grid: bool,
}

impl<'a> LogLog<'a> {
    /// The |T| against frequency figures (sweep, robustness): large text, light grid.
    fn transmissibility(caption: &'a str, caption_pt: u32) -> Self {
        Self {
            caption,
            caption_pt,
            axes: ("Frequency (Hz)", "Transmissibility |X1/X0|"),
            desc_pt: 24,
            label_pt: 20,
            margin_px: 24,
            x_area_px: 70,
            light_grid: true,
        }
    }
}

/// A log-log chart's coordinates: 1-2-5 key points on both axes.
type LogLogCoord = Cartesian2d<WithKeyPoints<LogCoord<f64>>, WithKeyPoints<LogCoord<f64>>>;

/// Build a log-log chart over `x` and `y` on `area` and draw its mesh: the one chart setup
/// of every frequency plot (1-2-5 labels written as plain numbers, a light grey light grid).
fn log_log_chart<'a, DB: DrawingBackend + 'a>(
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    path: &Path,
    look: &LogLog<'_>,
    (x_lo, x_hi): (f64, f64),
    (y_lo, y_hi): (f64, f64),
) -> Result<ChartContext<'a, DB, LogLogCoord>, PlotError> {
    let e = err(path);
    let axis = |lo: f64, hi: f64| {
        let a = (lo..hi).log_scale().with_key_points(one_two_five(lo, hi));
        if look.light_grid {
            a.with_light_points(light_points(lo, hi))
        } else {
            a
        }
    };
    let mut chart = ChartBuilder::on(area)
        .caption(look.caption, (FONT, look.caption_pt))
        .margin(look.margin_px)
        .x_label_area_size(look.x_area_px)
        .y_label_area_size(100)
        .build_cartesian_2d(axis(x_lo, x_hi), axis(y_lo, y_hi))
        .map_err(&e)?;
    chart
        .configure_mesh()
        .x_desc(look.axes.0)
        .y_desc(look.axes.1)
        .axis_desc_style((FONT, look.desc_pt))
        .label_style((FONT, look.label_pt))
        .x_label_formatter(&|v| format!("{v}"))
        .y_label_formatter(&|v| format!("{v}"))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(&e)?;
    Ok(chart)
}

/// Draw `sweep.png`: |T| against frequency on log axes, one curve per (mode, plant), the
/// 0.63 line, axis labels and a legend.
pub fn sweep_png(path: &Path, result: &SweepResult, title: &str) -> Result<(), PlotError> {
    register_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (SIZE_PX.0 + LEGEND_STRIP_PX, SIZE_PX.1)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (plot, strip) = root.split_horizontally(SIZE_PX.0);
    // Frequency axis: the swept range with a little air (a decade-aligned one wastes half the
    // width on 50-100 Hz); |T| axis: whole decades, always showing 1 and the 0.63 line.
    let (f_lo, f_hi) = finite_span(result.freq_hz.iter().copied()).map_or((0.4, 60.0), |(a, b)| (a * 0.8, b * 1.25));
    let (t_lo, t_hi) =
        log_range(result.curves.iter().flat_map(|c| c.transmissibility.iter().copied()), &[PAPER_BOUND, 1.0]);
    let look = LogLog::transmissibility(title, 30);
    let mut chart = log_log_chart(&plot, path, &look, (f_lo, f_hi), (t_lo, t_hi))?;

    let bound = ShapeStyle::from(&RGBColor(120, 120, 120)).stroke_width(2);
    chart.draw_series(DashedLineSeries::new([(f_lo, PAPER_BOUND), (f_hi, PAPER_BOUND)], 4, 8, bound)).map_err(&e)?;
    let mut legend: Vec<LegendEntry> = vec![(format!("|T| = {PAPER_BOUND} (paper)"), bound, true)];

    for c in &result.curves {
        let style = ShapeStyle::from(&mode_colour(&c.mode)).stroke_width(3);
        let dashed = c.plant != "nominal";
        for seg in segments(&result.freq_hz, &c.transmissibility, true) {
            if dashed {
                chart.draw_series(DashedLineSeries::new(seg, 10, 6, style)).map_err(&e)?;
            } else {
                chart.draw_series(LineSeries::new(seg, style)).map_err(&e)?;
            }
        }
        legend.push((format!("{} ({})", c.mode, c.plant), style, dashed));
    }
    side_legend(&strip, path, &legend, 20, 80)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// Controller outputs against time, as in the paper's Figures 11/12.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VoltageTrace {
    /// Time, s.
    pub t_s: Vec<f64>,
    /// Linear controller output V_L, V.
    pub v_l: Vec<f64>,
    /// Network output V_N, V.
    pub v_n: Vec<f64>,
    /// Applied command V, V.
    pub v: Vec<f64>,
}

impl VoltageTrace {
    /// The `/controller` topic of a log, times from the log time.
    pub fn from_log(log: &LogData) -> Self {
        let t = log.log_time_ns.get(TOPIC_CONTROLLER).map_or(&[][..], Vec::as_slice);
        Self {
            t_s: t.iter().map(|&ns| ns as f64 * 1e-9).collect(),
            v_l: log.column(TOPIC_CONTROLLER, "v_l").to_vec(),
            v_n: log.column(TOPIC_CONTROLLER, "v_n").to_vec(),
            v: log.column(TOPIC_CONTROLLER, "v").to_vec(),
        }
    }
}

/// Buckets a [`VoltageEnvelope`] holds at most ([`ENVELOPE_BUCKETS`] / 2 to this many once
/// merging started): at least 1.7 per pixel column of the plot, whatever the run's length.
pub const ENVELOPE_BUCKETS: usize = 4096;

/// Extremes of one series within a bucket: the least and the greatest finite value and the
/// sample index of each (the earlier one on a tie); `None` when the bucket held none.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Extremes {
    lo: (f64, u64),
    hi: (f64, u64),
}

impl Extremes {
    fn of(x: f64, k: u64) -> Option<Self> {
        x.is_finite().then_some(Self { lo: (x, k), hi: (x, k) })
    }

    fn merge(a: Option<Self>, b: Option<Self>) -> Option<Self> {
        match (a, b) {
            (Some(a), Some(b)) => Some(Self {
                lo: if b.lo.0 < a.lo.0 { b.lo } else { a.lo },
                hi: if b.hi.0 > a.hi.0 { b.hi } else { a.hi },
            }),
            (a, b) => a.or(b),
        }
    }
}

/// Consecutive samples folded into one bucket: first and last time, each series' extremes.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Bucket {
    t_first: f64,
    t_last: f64,
    n: u64,
    ext: [Option<Extremes>; 3],
}

impl Bucket {
    fn merge(a: &Self, b: &Self) -> Self {
        Self {
            t_first: a.t_first,
            t_last: b.t_last,
            n: a.n + b.n,
            ext: [0, 1, 2].map(|i| Extremes::merge(a.ext[i], b.ext[i])),
        }
    }
}

/// V_L, V_N and V of a run of any length in bounded memory, for [`trace_png`]: consecutive
/// samples fold into at most [`ENVELOPE_BUCKETS`] buckets of equal width (a power of two of
/// samples: when the buckets are full, neighbours merge and the width doubles), each keeping
/// per series its least and greatest value in the order they occurred. Drawn as a line
/// through those, a bucket narrower than a pixel column paints what the line through every
/// sample paints: the band between the extremes. Up to twice [`ENVELOPE_BUCKETS`] samples
/// (4.1 s at 2 kHz) the buckets hold one or two samples and the series are the samples
/// themselves, exactly.
#[derive(Clone, Debug, PartialEq)]
pub struct VoltageEnvelope {
    cap: usize,
    width: u64,
    buckets: Vec<Bucket>,
    current: Option<Bucket>,
    index: u64,
}

impl Default for VoltageEnvelope {
    fn default() -> Self {
        Self::new(ENVELOPE_BUCKETS)
    }
}

impl VoltageEnvelope {
    /// Empty, holding at most `buckets` buckets (rounded up to an even number >= 2).
    pub fn new(buckets: usize) -> Self {
        let cap = buckets.max(2).next_multiple_of(2);
        Self { cap, width: 1, buckets: Vec::with_capacity(cap), current: None, index: 0 }
    }

    /// Take the sample at `t_s` s: `[v_l, v_n, v]`, V.
    pub fn push(&mut self, t_s: f64, v: [f64; 3]) {
        let k = self.index;
        self.index += 1;
        let one = Bucket { t_first: t_s, t_last: t_s, n: 1, ext: [0, 1, 2].map(|i| Extremes::of(v[i], k)) };
        let b = match &self.current {
            Some(c) => Bucket::merge(c, &one),
            None => one,
        };
        if b.n < self.width {
            self.current = Some(b);
            return;
        }
        if self.buckets.len() == self.cap {
            // Full: neighbours merge, and the bucket just completed is the first half of the
            // next one of the doubled width.
            self.buckets = self.buckets.chunks(2).map(|p| Bucket::merge(&p[0], &p[1])).collect();
            self.buckets.reserve(self.cap - self.buckets.len());
            self.width *= 2;
            self.current = Some(b);
            return;
        }
        self.current = None;
        self.buckets.push(b);
    }

    /// Samples taken.
    pub fn samples(&self) -> u64 {
        self.index
    }

    /// Whether [`VoltageEnvelope::to_trace`] is every sample as it was (buckets of one or two).
    pub fn is_exact(&self) -> bool {
        self.width <= 2
    }

    /// The series to draw: one point per single-sample bucket, two per wider one (at its
    /// first and last sample's time, each series' earlier extreme first); NaN where a bucket
    /// held no finite value of a series (a gap in its line).
    pub fn to_trace(&self) -> VoltageTrace {
        let mut out = VoltageTrace::default();
        for b in self.buckets.iter().chain(&self.current) {
            let rows: &[usize] = if b.n == 1 { &[0] } else { &[0, 1] };
            for &r in rows {
                out.t_s.push(if r == 0 { b.t_first } else { b.t_last });
                for (col, e) in [&mut out.v_l, &mut out.v_n, &mut out.v].into_iter().zip(b.ext) {
                    col.push(e.map_or(f64::NAN, |e| {
                        let (first, second) = if e.hi.1 < e.lo.1 { (e.hi, e.lo) } else { (e.lo, e.hi) };
                        if r == 0 {
                            first.0
                        } else {
                            second.0
                        }
                    }));
                }
            }
        }
        out
    }
}

/// Draw V_L, V_N and V against time; `switch_s` marks the start of the hybrid (paper: 1 s).
pub fn trace_png(path: &Path, trace: &VoltageTrace, title: &str, switch_s: Option<f64>) -> Result<(), PlotError> {
    draw_trace(path, trace, title, switch_s, false)
}

/// [`trace_png`] of a [`VoltageEnvelope`]: the same figure, pixel for pixel, while it holds
/// every sample. Once it folds samples, each series is a solid band: its lines are drawn
/// 1 px wide (a 2 px line is a polygon whose joins, at the envelope's near-vertical
/// reversals, shoot out as spikes), and from the widest band to the narrowest (V, V_N, V_L),
/// so that none hides another.
pub fn envelope_png(path: &Path, env: &VoltageEnvelope, title: &str, switch_s: Option<f64>) -> Result<(), PlotError> {
    draw_trace(path, &env.to_trace(), title, switch_s, !env.is_exact())
}

fn draw_trace(
    path: &Path,
    trace: &VoltageTrace,
    title: &str,
    switch_s: Option<f64>,
    folded: bool,
) -> Result<(), PlotError> {
    register_font();
    let e = err(path);
    let root = BitMapBackend::new(path, SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let finite = |v: &&f64| v.is_finite();
    let t_lo = trace.t_s.iter().filter(finite).copied().fold(f64::INFINITY, f64::min);
    let t_hi = trace.t_s.iter().filter(finite).copied().fold(f64::NEG_INFINITY, f64::max);
    let (t_lo, t_hi) = if t_lo < t_hi { (t_lo, t_hi) } else { (0.0, 1.0) };
    let v_max = [&trace.v_l, &trace.v_n, &trace.v]
        .iter()
        .flat_map(|s| s.iter())
        .filter(finite)
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let v_max = if v_max > 0.0 { v_max } else { 1.0 };
    // 10 % air below, 60 % above: room for the legend over the traces, not on them.
    let (v_lo, v_hi) = (-1.1 * v_max, 1.6 * v_max);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 30))
        .margin(24)
        .x_label_area_size(70)
        .y_label_area_size(100)
        .build_cartesian_2d(t_lo..t_hi, v_lo..v_hi)
        .map_err(&e)?;
    chart
        .configure_mesh()
        .x_desc("Time (s)")
        .y_desc("Controller output (V)")
        .axis_desc_style((FONT, 24))
        .label_style((FONT, 20))
        .light_line_style(RGBColor(246, 246, 246))
        .draw()
        .map_err(&e)?;
    let mut series: [(&str, &Vec<f64>, RGBColor); 3] = [
        ("V (applied)", &trace.v, RGBColor(60, 60, 60)),
        ("V_L (linear)", &trace.v_l, RGBColor(31, 119, 180)),
        ("V_N (network)", &trace.v_n, RGBColor(214, 39, 40)),
    ];
    if folded {
        series.swap(1, 2);
    }
    for (name, y, colour) in series {
        let style = ShapeStyle::from(&colour).stroke_width(if folded { 1 } else { 2 });
        let legend = ShapeStyle::from(&colour).stroke_width(2);
        let mut labelled = false;
        for seg in segments(&trace.t_s, y, false) {
            let anno = chart.draw_series(LineSeries::new(seg, style)).map_err(&e)?;
            if !labelled {
                labelled = true;
                anno.label(name).legend(move |(x, y)| solid_legend(x, y, legend));
            }
        }
    }
    if let Some(ts) = switch_s.filter(|t| (t_lo..=t_hi).contains(t)) {
        let style = ShapeStyle::from(&BLACK).stroke_width(1);
        chart
            .draw_series(DashedLineSeries::new([(ts, v_lo), (ts, v_hi)], 6, 6, style))
            .map_err(&e)?
            .label(format!("hybrid on ({ts} s)"))
            .legend(move |(x, y)| dash_legend(x, y, style));
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 20))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// The broadband evaluation: |H1| against frequency for every curve (top) and the payload's
/// 1/3-octave rms velocity against the VC criteria, with the floor and the sensors' own
/// noise floor (bottom): the picture an engineer sends to a client.
pub fn evaluate_png(path: &Path, ev: &crate::evaluate::Evaluation) -> Result<(), PlotError> {
    register_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (SIZE_PX.0 + LEGEND_STRIP_PX, SIZE_PX.1 * 3 / 2)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (figures, strip) = root.split_horizontally(SIZE_PX.0);
    let (top, bottom) = figures.split_vertically(SIZE_PX.1 * 3 / 4);
    let (strip_top, strip_bottom) = strip.split_vertically(SIZE_PX.1 * 3 / 4);
    let (f_lo, f_hi) = (0.8, 100.0);
    let in_band = |f: f64| (1.0..=80.0).contains(&f);
    let (h_lo, h_hi) = log_range(
        ev.curves.iter().flat_map(|c| c.freq_hz.iter().zip(&c.h1_abs).filter(|(f, _)| in_band(**f)).map(|(_, h)| *h)),
        &[1.0],
    );
    let caption = format!("havis evaluate: H1 |X1''/X0''| under {} base motion", ev.excitation);
    let look = LogLog {
        caption: &caption,
        caption_pt: 28,
        axes: ("Frequency (Hz)", "|H1| (where coherence >= 0.9)"),
        desc_pt: 22,
        label_pt: 18,
        margin_px: 20,
        x_area_px: 60,
        light_grid: false,
    };
    let mut chart = log_log_chart(&top, path, &look, (f_lo, f_hi), (h_lo, h_hi))?;
    let mut legend: Vec<LegendEntry> = Vec::new();
    for c in &ev.curves {
        let mode = c.mode.as_str().to_string();
        let style = ShapeStyle::from(&mode_colour(&mode)).stroke_width(2);
        let dashed = c.plant.as_str() != "nominal";
        // Points with a coherence below 0.9 are not a transmissibility: gaps there.
        let h: Vec<f64> = c
            .h1_abs
            .iter()
            .zip(&c.coherence)
            .zip(&c.freq_hz)
            .map(|((h, g), f)| if *g >= 0.9 && in_band(*f) { *h } else { f64::NAN })
            .collect();
        for seg in segments(&c.freq_hz, &h, true) {
            if dashed {
                chart.draw_series(DashedLineSeries::new(seg, 8, 5, style)).map_err(&e)?;
            } else {
                chart.draw_series(LineSeries::new(seg, style)).map_err(&e)?;
            }
        }
        legend.push((format!("{} ({})", mode, c.plant.as_str()), style, dashed));
    }
    side_legend(&strip_top, path, &legend, 18, 70)?;

    // Bottom: 1/3-octave velocities (um/s) against the VC lines.
    let to_um = |v: f64| v * 1e6;
    let vals = ev
        .curves
        .iter()
        .flat_map(|c| c.payload_band_velocity_mps.iter().chain(&c.floor_band_velocity_mps).copied())
        .chain(ev.sensor_floor_band_velocity_mps.iter().copied())
        .map(to_um);
    let (v_lo, v_hi) = log_range(vals, &[50.0, 0.78]);
    let look = LogLog {
        caption: "1/3-octave rms velocity of the payload against the VC criteria (dashed: drifted)",
        caption_pt: 26,
        axes: ("1/3-octave band centre (Hz)", "rms velocity (um/s)"),
        desc_pt: 22,
        label_pt: 18,
        margin_px: 20,
        x_area_px: 60,
        light_grid: false,
    };
    let mut chart = log_log_chart(&bottom, path, &look, (f_lo, f_hi), (v_lo, v_hi))?;
    let grey = ShapeStyle::from(&RGBColor(150, 150, 150)).stroke_width(1);
    for (name, v) in crate::config::VC_CLASSES {
        let y = to_um(v);
        if y >= v_lo && y <= v_hi {
            chart.draw_series(DashedLineSeries::new([(1.0, y), (80.0, y)], 4, 6, grey)).map_err(&e)?;
            chart.draw_series([Text::new(name.to_string(), (82.0, y), (FONT, 16).into_font())]).map_err(&e)?;
        }
    }
    let band = &ev.band_hz;
    let mut legend: Vec<LegendEntry> = Vec::new();
    if let Some(c) = ev.curves.first() {
        let floor = ShapeStyle::from(&BLACK).stroke_width(3);
        chart
            .draw_series(LineSeries::new(
                band.iter().zip(&c.floor_band_velocity_mps).map(|(f, v)| (*f, to_um(*v))),
                floor,
            ))
            .map_err(&e)?;
        legend.push(("floor (base)".into(), floor, false));
    }
    let sensor = ShapeStyle::from(&RGBColor(120, 120, 120)).stroke_width(2);
    chart
        .draw_series(DashedLineSeries::new(
            band.iter().zip(&ev.sensor_floor_band_velocity_mps).map(|(f, v)| (*f, to_um(*v))),
            3,
            4,
            sensor,
        ))
        .map_err(&e)?;
    legend.push(("sensor noise floor".into(), sensor, true));
    let mut labelled = Vec::new();
    for c in &ev.curves {
        let mode = c.mode.as_str().to_string();
        let style = ShapeStyle::from(&mode_colour(&mode)).stroke_width(2);
        let pts: Vec<(f64, f64)> =
            band.iter().zip(&c.payload_band_velocity_mps).map(|(f, v)| (*f, to_um(*v))).collect();
        if c.plant.as_str() != "nominal" {
            chart.draw_series(DashedLineSeries::new(pts, 8, 5, style)).map_err(&e)?;
        } else {
            chart.draw_series(LineSeries::new(pts, style)).map_err(&e)?;
        }
        // One legend entry per mode (the line style says the plant).
        if !labelled.contains(&c.mode) {
            labelled.push(c.mode);
            legend.push((format!("payload: {mode}"), style, false));
        }
    }
    side_legend(&strip_bottom, path, &legend, 16, 60)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// The Monte Carlo (`robustness.png`): per mode the 5-95 % band of |T| over the counted
/// plants (shaded), the median (dashed) and the nominal plant's curve on top (solid), with
/// the spec line over its band; log-log.
pub fn robustness_png(path: &Path, r: &crate::robustness::RobustnessReport, title: &str) -> Result<(), PlotError> {
    register_font();
    let e = err(path);
    let root = BitMapBackend::new(path, SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (f_lo, f_hi) = finite_span(r.freq_hz.iter().copied()).map_or((0.4, 60.0), |(a, b)| (a * 0.8, b * 1.25));
    let values = r
        .modes
        .iter()
        .flat_map(|m| m.p5.iter().chain(&m.p95).flatten().copied().chain(m.nominal_transmissibility.iter().copied()));
    let (t_lo, t_hi) = log_range(values, &[r.spec_max_t, 1.0]);
    let look = LogLog::transmissibility(title, 28);
    let mut chart = log_log_chart(&root, path, &look, (f_lo, f_hi), (t_lo, t_hi))?;
    // Bands first, so that every line is drawn over every band.
    for m in &r.modes {
        let (Some(p5), Some(p95)) = (&m.p5, &m.p95) else { continue };
        let colour = mode_colour(&m.mode);
        let fill = colour.mix(0.18).filled();
        let mut outline: Vec<(f64, f64)> = r.freq_hz.iter().copied().zip(p95.iter().copied()).collect();
        outline.extend(r.freq_hz.iter().copied().zip(p5.iter().copied()).rev());
        outline.retain(|&(f, t)| f.is_finite() && t.is_finite() && t > 0.0);
        chart
            .draw_series(std::iter::once(Polygon::new(outline, fill)))
            .map_err(&e)?
            .label(format!("{}: 5-95 % of {} plants", m.mode, m.counted))
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + LEGEND_PX, y + 6)], fill));
    }
    let spec = ShapeStyle::from(&RGBColor(120, 120, 120)).stroke_width(2);
    let [b_lo, b_hi] = r.spec_band_hz;
    chart
        .draw_series(DashedLineSeries::new(
            [(b_lo.max(f_lo), r.spec_max_t), (b_hi.min(f_hi), r.spec_max_t)],
            4,
            8,
            spec,
        ))
        .map_err(&e)?
        .label(format!("spec |T| <= {}", r.spec_max_t))
        .legend(move |(x, y)| dash_legend(x, y, spec));
    for m in &r.modes {
        let colour = mode_colour(&m.mode);
        if let Some(p50) = &m.p50 {
            let style = ShapeStyle::from(&colour).stroke_width(2);
            let mut labelled = false;
            for seg in segments(&r.freq_hz, p50, true) {
                let anno = chart.draw_series(DashedLineSeries::new(seg, 8, 5, style)).map_err(&e)?;
                if !labelled {
                    labelled = true;
                    anno.label(format!("{}: median", m.mode)).legend(move |(x, y)| dash_legend(x, y, style));
                }
            }
        }
        let style = ShapeStyle::from(&colour).stroke_width(3);
        let mut labelled = false;
        for seg in segments(&r.freq_hz, &m.nominal_transmissibility, true) {
            let anno = chart.draw_series(LineSeries::new(seg, style)).map_err(&e)?;
            if !labelled {
                labelled = true;
                anno.label(format!("{}: nominal plant", m.mode)).legend(move |(x, y)| solid_legend(x, y, style));
            }
        }
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 18))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerLeft)
        .draw()
        .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// The floor family (`family.png`): per (floor, plant) case, each mode's worst counted band
/// ratio to the oracle (top) and to its fixed law (bottom), on a log axis with the
/// criteria's lines (1, 1.1, 2); cases outside the coil's authority hollow. Cases are in the
/// report's order (floor by floor, class by class), the classes named under the axis.
pub fn family_png(path: &Path, r: &crate::family::FamilyReport) -> Result<(), PlotError> {
    use havis_core::controller::Mode;
    register_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (SIZE_PX.0 + LEGEND_STRIP_PX, SIZE_PX.1 * 3 / 2)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (figures, strip) = root.split_horizontally(SIZE_PX.0);
    let (top, bottom) = figures.split_vertically(SIZE_PX.1 * 3 / 4);
    // Case number of each (floor, plant), in the report's order.
    let mut keys: Vec<(usize, usize)> = r.cases.iter().map(|c| (c.floor, c.plant)).collect();
    keys.dedup();
    let x_of = |c: &crate::family::FamilyCase| keys.iter().position(|k| *k == (c.floor, c.plant)).unwrap_or(0) as f64;
    // Noise-limited bands are left out inside the limits (as in the report); outside them
    // every band is drawn (hollow), so a saturated case is seen.
    let worst = |v: &[f64], c: &crate::family::FamilyCase| {
        v.iter()
            .enumerate()
            .filter(|(b, x)| {
                !(c.inside_limits && c.noise_limited.get(*b).copied().unwrap_or(false)) && x.is_finite() && **x > 0.0
            })
            .map(|(_, x)| *x)
            .fold(f64::NAN, f64::max)
    };
    let modes: Vec<Mode> = {
        let mut m: Vec<Mode> = r.cases.iter().map(|c| c.mode).collect();
        m.sort();
        m.dedup();
        m
    };
    type Pick = fn(&crate::family::FamilyCase) -> &Vec<f64>;
    let panels: [(&DrawingArea<_, _>, &str, Pick); 2] = [
        (&top, "worst band ratio to the oracle (hybrid-fixed designed on the simulated plant)", |c| &c.oracle_ratio),
        (&bottom, "worst band ratio to the fixed law (hybrid-fixed on the design model)", |c| &c.fixed_ratio),
    ];
    for (k, (area, what, pick)) in panels.into_iter().enumerate() {
        let values: Vec<f64> = r.cases.iter().map(|c| worst(pick(c), c)).collect();
        let (lo, hi) = log_range(values.iter().copied(), &[0.8, 2.5]);
        let n = keys.len().max(1) as f64;
        let caption = if k == 0 {
            format!("havis family: {} floors x {} plants, design \"{}\"", r.floors.len(), r.plants.len(), r.design)
        } else {
            String::new()
        };
        let mut chart = ChartBuilder::on(area)
            .caption(caption, (FONT, 26))
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(-0.5..n - 0.5, (lo..hi).log_scale())
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc(format!("case (floor, plant): {}", class_spans(r, &keys)))
            .y_desc(what)
            .axis_desc_style((FONT, 16))
            .label_style((FONT, 16))
            .x_labels(0)
            .draw()
            .map_err(&e)?;
        for (level, grey) in [(1.0, 150u8), (1.1, 120), (2.0, 90)] {
            let style = ShapeStyle::from(&RGBColor(grey, grey, grey)).stroke_width(1);
            chart.draw_series(DashedLineSeries::new([(-0.5, level), (n - 0.5, level)], 6, 6, style)).map_err(&e)?;
        }
        for &m in &modes {
            let colour = mode_colour(m.as_str());
            let pts = r.cases.iter().filter(|c| c.mode == m).filter_map(|c| {
                let y = worst(pick(c), c);
                (y.is_finite() && y > 0.0).then(|| (x_of(c), y, c.inside_limits))
            });
            chart
                .draw_series(pts.map(|(x, y, inside)| {
                    let style = if inside { colour.filled() } else { colour.stroke_width(2) };
                    Circle::new((x, y), 5, style)
                }))
                .map_err(&e)?;
        }
    }
    let mut legend: Vec<LegendEntry> = modes
        .iter()
        .map(|m| (m.as_str().to_string(), ShapeStyle::from(&mode_colour(m.as_str())).stroke_width(8), false))
        .collect();
    legend.push(("hollow: outside the coil's".into(), ShapeStyle::from(&WHITE), false));
    legend.push(("authority".into(), ShapeStyle::from(&WHITE), false));
    legend.push(("lines: 1, 1.1, 2".into(), ShapeStyle::from(&RGBColor(120, 120, 120)), true));
    side_legend(&strip, path, &legend, 18, 60)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// "slope 0-3, tones 4-7, ...": the case numbers of each floor class.
fn class_spans(r: &crate::family::FamilyReport, keys: &[(usize, usize)]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut start = 0;
    for (i, k) in keys.iter().enumerate() {
        let class = r.floors[k.0].class.as_str();
        let next = keys.get(i + 1).map(|n| r.floors[n.0].class.as_str());
        if next != Some(class) {
            out.push(format!("{class} {start}-{i}"));
            start = i + 1;
        }
    }
    out.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::SweepCurve;

    fn out(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("havis-sim-plot-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    #[test]
    fn every_mode_has_its_own_colour() {
        // A mode beyond the palette would be drawn as a name that is no mode.
        use havis_core::controller::Mode;
        assert!(Mode::ALL.len() <= PALETTE.len(), "PALETTE needs a colour for every mode of Mode::ALL");
        let colours: Vec<RGBColor> = Mode::ALL.iter().map(|m| mode_colour(m.as_str())).collect();
        for (i, c) in colours.iter().enumerate() {
            assert_ne!(*c, NOT_A_MODE, "{}", Mode::ALL[i]);
            assert!(!colours[..i].contains(c), "{}: colour shared with an earlier mode", Mode::ALL[i]);
        }
        // The colours of the figures before the palette was indexed by place.
        assert_eq!(mode_colour("hybrid"), RGBColor(214, 39, 40));
        assert_eq!(mode_colour("hybrid-fixed"), RGBColor(188, 189, 34));
        assert_eq!(mode_colour("oracle"), NOT_A_MODE);
    }

    /// |T| of a 1-DOF isolator with natural frequency fn and damping ratio z.
    fn one_dof(f: f64, fnat: f64, z: f64) -> f64 {
        let r = f / fnat;
        ((1.0 + (2.0 * z * r).powi(2)) / ((1.0 - r * r).powi(2) + (2.0 * z * r).powi(2))).sqrt()
    }

    pub(crate) fn demo_result() -> SweepResult {
        let freq_hz: Vec<f64> = (1..=100).map(|i| 0.5 * i as f64).collect();
        let curve = |mode: &str, plant: &str, g: &dyn Fn(f64) -> f64| SweepCurve {
            mode: mode.into(),
            plant: plant.into(),
            transmissibility: freq_hz.iter().map(|&f| g(f)).collect(),
            stable: true,
            ..Default::default()
        };
        SweepResult {
            curves: vec![
                curve("uncontrolled", "nominal", &|f| one_dof(f, 5.59, 0.128)),
                curve("uncontrolled", "drifted", &|f| one_dof(f, 4.61, 0.087)),
                curve("linear", "nominal", &|f| 0.8 * one_dof(f, 3.0, 0.5)),
                curve("hybrid", "nominal", &|f| if f == 20.0 { f64::NAN } else { 0.5 * one_dof(f, 2.0, 0.7) }),
            ],
            freq_hz,
            oracle: Vec::new(),
            oracle_notes: Vec::new(),
        }
    }

    #[test]
    fn a_full_disk_is_said_once_with_the_os_error() {
        // /dev/full accepts the open and refuses every write with ENOSPC: the figure's
        // error is the path and the OS's message, not plotters' nested Debug text.
        // Through a `.png` link (the encoder is chosen by the extension).
        if !Path::new("/dev/full").exists() {
            return;
        }
        let link = out("full.png");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink("/dev/full", &link).unwrap();
        let e = sweep_png(&link, &demo_result(), "t").unwrap_err();
        std::fs::remove_file(&link).unwrap();
        let m = e.to_string();
        assert!(m.starts_with(&format!("cannot draw {}: ", link.display())), "{m}");
        assert!(m.contains("No space left on device (os error 28)"), "{m}");
        assert!(!m.contains("BackendError") && !m.contains("Custom {"), "{m}");
        assert_eq!(m.matches("No space left").count(), 1, "{m}");
    }

    #[test]
    fn plotters_debug_text_becomes_the_os_message() {
        let custom = r#"BackendError(DrawingError(ImageError(IoError(Custom { kind: Other, error: "No space left on device (os error 28)" }))))"#;
        assert_eq!(plain(custom), "No space left on device (os error 28)");
        let os = r#"BackendError(DrawingError(IOError(Os { code: 13, kind: PermissionDenied, message: "Permission denied" })))"#;
        assert_eq!(plain(os), "Permission denied (os error 13)");
        assert_eq!(plain("LayoutError"), "LayoutError");
    }

    fn png_ok(path: &Path) {
        let bytes = std::fs::read(path).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "PNG signature");
        // A white canvas alone compresses to a few kB; curves, text and legend add more.
        assert!(bytes.len() > 20_000, "{} bytes: nothing drawn?", bytes.len());
    }

    #[test]
    fn sweep_png_is_written() {
        let p = out("sweep.png");
        sweep_png(&p, &demo_result(), "Transmissibility (synthetic 1-DOF curves)").unwrap();
        png_ok(&p);
    }

    #[test]
    fn trace_png_is_written() {
        let t_s: Vec<f64> = (0..4000).map(|i| i as f64 / 2000.0).collect();
        let w = 2.0 * std::f64::consts::PI * 10.0;
        let share = |t: f64| if t < 1.0 { 0.0 } else { 1.0 - (-(t - 1.0) / 0.15).exp() };
        let v_n: Vec<f64> = t_s.iter().map(|&t| 3.0 * share(t) * (w * t).sin()).collect();
        let v_l: Vec<f64> = t_s.iter().map(|&t| 3.0 * (1.0 - share(t)) * (w * t).sin()).collect();
        let v = v_l.iter().zip(&v_n).map(|(a, b)| a + b).collect();
        let p = out("trace.png");
        trace_png(&p, &VoltageTrace { t_s, v_l, v_n, v }, "Controller outputs at 10 Hz (synthetic)", Some(1.0))
            .unwrap();
        png_ok(&p);
    }

    #[test]
    fn segments_break_at_gaps() {
        let s = segments(&[1.0, 2.0, 3.0, 4.0, 5.0], &[1.0, f64::NAN, 2.0, -1.0, 3.0], true);
        assert_eq!(s, vec![vec![(1.0, 1.0)], vec![(3.0, 2.0)], vec![(5.0, 3.0)]]);
        assert_eq!(segments(&[1.0, 2.0], &[-1.0, 2.0], false).len(), 1);
    }

    #[test]
    fn log_ticks_are_round_numbers() {
        assert_eq!(one_two_five(0.4, 62.5), vec![0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0]);
        assert_eq!(one_two_five(0.01, 10.0), vec![0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0]);
        assert_eq!(light_points(0.1, 1.0)[2], 0.3);
        assert!(one_two_five(0.0, 1.0).is_empty());
    }

    #[test]
    fn log_range_is_decade_aligned_and_holds_the_bound() {
        assert_eq!(log_range([0.5, 50.0].into_iter(), &[]), (0.1, 100.0));
        assert_eq!(log_range([0.2, 4.05].into_iter(), &[PAPER_BOUND]), (0.1, 10.0));
        assert_eq!(log_range([f64::NAN].into_iter(), &[]), (0.01, 10.0));
    }

    #[test]
    fn envelope_is_exact_for_short_runs_and_bounded_with_the_extremes_for_long_ones() {
        let sample = |k: u64| {
            let t = k as f64 / 2000.0;
            let x = (2.0 * std::f64::consts::PI * 10.0 * t).sin();
            (t, [x, -2.0 * x, if k == 4321 { f64::NAN } else { 0.5 * x + 0.1 }])
        };
        // Up to twice the bucket count: every sample, as it was.
        let mut e = VoltageEnvelope::new(64);
        for k in 0..128 {
            let (t, v) = sample(k);
            e.push(t, v);
        }
        let tr = e.to_trace();
        assert!(e.is_exact());
        assert_eq!(tr.t_s.len(), 128);
        for k in 0..128 {
            let (t, v) = sample(k as u64);
            assert_eq!((tr.t_s[k], tr.v_l[k], tr.v_n[k], tr.v[k]), (t, v[0], v[1], v[2]));
        }
        // Long: at most two points per bucket, in time order, and each bucket's band holds
        // the samples it folded (checked against the extremes computed from all samples).
        let n = 100_003u64;
        let mut e = VoltageEnvelope::new(64);
        for k in 0..n {
            let (t, v) = sample(k);
            e.push(t, v);
        }
        let tr = e.to_trace();
        assert!(tr.t_s.len() <= 2 * 64 + 2 && tr.t_s.len() >= 64, "{}", tr.t_s.len());
        assert!(tr.t_s.windows(2).all(|w| w[0] <= w[1]) && tr.t_s[0] == 0.0);
        assert_eq!(*tr.t_s.last().unwrap(), (n - 1) as f64 / 2000.0);
        let max = |c: &[f64]| c.iter().copied().filter(|x| x.is_finite()).fold(f64::MIN, f64::max);
        let all: Vec<[f64; 3]> = (0..n).map(|k| sample(k).1).collect();
        for (i, c) in [&tr.v_l, &tr.v_n, &tr.v].into_iter().enumerate() {
            let col: Vec<f64> = all.iter().map(|v| v[i]).collect();
            assert_eq!(max(c), max(&col), "series {i}");
            assert!(c.iter().all(|x| x.is_finite()), "a single NaN inside a wide bucket is no gap");
        }
        assert_eq!(e.samples(), n);
        assert!(!e.is_exact());
        let p = out("envelope.png");
        envelope_png(&p, &e, "Envelope (synthetic)", Some(1.0)).unwrap();
        png_ok(&p);
    }
}
