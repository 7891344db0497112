//! The figures' drawing: panels of series (lines, points, dashed lines, error bars) on
//! linear or logarithmic axes, with the bundled DejaVu Sans for labels (no system fonts
//! needed), written as PNG.

use crate::error::GmlgError;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(0, 0, 0),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];

static FONT: std::sync::Once = std::sync::Once::new();

fn font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
        for st in [FontStyle::Normal, FontStyle::Bold] {
            let _ = plotters::style::register_font("sans-serif", st, bytes);
        }
    });
}

/// How a series is drawn. Lines break where a point is missing (not finite, or not
/// positive on a log axis): an empty bin is a gap, never bridged.
#[derive(Clone, Copy, PartialEq)]
pub enum Kind {
    Line,
    Points,
    Dashed,
    /// Markers joined by a thin line (densities: every bin visible, gaps left open).
    LinePoints,
}

/// One curve of a panel.
pub struct Series {
    pub name: String,
    /// The points; a non-finite one breaks the line there.
    pub pts: Vec<(f64, f64)>,
    pub kind: Kind,
    /// Vertical error bars (x, y_lo, y_hi).
    pub bars: Vec<(f64, f64, f64)>,
}

/// A series without error bars.
pub fn series(name: impl Into<String>, pts: Vec<(f64, f64)>, kind: Kind) -> Series {
    Series {
        name: name.into(),
        pts,
        kind,
        bars: vec![],
    }
}

/// One plot: title, axis labels and scales, series.
pub struct Panel {
    pub title: String,
    pub xlabel: String,
    pub ylabel: String,
    pub logx: bool,
    pub logy: bool,
    pub series: Vec<Series>,
}

/// The corner of the plot for the legend box: the one whose box (the outer 45 % of the width,
/// 30 % of the height) covers the fewest data points, upper right when several tie. A
/// rising curve (Fig. 4's angle vs p_mu) would otherwise hide its last point under it.
fn legend_corner(
    pts: impl Iterator<Item = (f64, f64)>,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> SeriesLabelPosition {
    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let mut count = [0usize; 4];
    for (x, y) in pts {
        let (fx, fy) = ((x - x0) / (x1 - x0), (y - y0) / (y1 - y0));
        for (k, &(_, right, upper)) in corners.iter().enumerate() {
            let inx = if right { fx >= 0.55 } else { fx <= 0.45 };
            let iny = if upper { fy >= 0.7 } else { fy <= 0.3 };
            count[k] += usize::from(inx && iny);
        }
    }
    let best = (0..4).min_by_key(|&k| (count[k], k)).unwrap_or(0);
    corners[best].0.clone()
}

fn tick(v: f64, log: bool) -> String {
    if !log {
        // Large values in full up to a million (ticks 200 apart on a pile of 15 000 must not
        // all read 1.5e4).
        return if v.abs() >= 1e6 || (v != 0.0 && v.abs() < 1e-2) {
            format!("{v:.2e}")
        } else if v.abs() >= 1e4 {
            format!("{}", v.round())
        } else {
            format!("{}", (v * 1000.0).round() / 1000.0)
        };
    }
    let r = v.round();
    if (v - r).abs() < 1e-6 {
        if (-2.0..=4.0).contains(&r) {
            format!("{}", 10f64.powi(r as i32))
        } else {
            format!("1e{}", r as i32)
        }
    } else {
        let x = 10f64.powf(v);
        if (1e-2..1e4).contains(&x) {
            // Two significant digits.
            let dec = (1 - x.log10().floor() as i32).max(0) as usize;
            format!("{x:.dec$}")
        } else {
            format!("{x:.1e}")
        }
    }
}

/// A panel's points in plot coordinates (log10 on log axes), without what cannot be drawn:
/// per series its runs of line points (a missing point ends a run), all its points, its error
/// bars; the padded ranges and the legend's corner.
struct Layout {
    runs: Vec<Vec<Vec<(f64, f64)>>>,
    tr: Vec<Vec<(f64, f64)>>,
    bars: Vec<Vec<(f64, f64, f64)>>,
    x: (f64, f64),
    y: (f64, f64),
    legend_at: SeriesLabelPosition,
}

fn layout(p: &Panel) -> Layout {
    let tx = |v: f64| if p.logx { v.log10() } else { v };
    let ty = |v: f64| if p.logy { v.log10() } else { v };
    let ok = |x: f64, y: f64| {
        (!p.logx || x > 0.0) && (!p.logy || y > 0.0) && x.is_finite() && y.is_finite()
    };
    // Each series as runs of drawable points: a missing point ends a run.
    let runs: Vec<Vec<Vec<(f64, f64)>>> = p
        .series
        .iter()
        .map(|s| {
            let mut out: Vec<Vec<(f64, f64)>> = vec![vec![]];
            for &(x, y) in &s.pts {
                if ok(x, y) {
                    out.last_mut().expect("one run").push((tx(x), ty(y)));
                } else if !out.last().expect("one run").is_empty() {
                    out.push(vec![]);
                }
            }
            out.retain(|r| !r.is_empty());
            out
        })
        .collect();
    let tr: Vec<Vec<(f64, f64)>> = runs.iter().map(|r| r.concat()).collect();
    let bars: Vec<Vec<(f64, f64, f64)>> = p
        .series
        .iter()
        .map(|s| {
            s.bars
                .iter()
                .filter(|b| ok(b.0, b.1) && ok(b.0, b.2))
                .map(|&(x, a, b)| (tx(x), ty(a), ty(b)))
                .collect()
        })
        .collect();
    // Every drawn point (markers, line vertices, bar ends): the ranges and the legend corner.
    let all: Vec<(f64, f64)> = tr
        .iter()
        .flatten()
        .copied()
        .chain(
            bars.iter()
                .flatten()
                .flat_map(|&(x, a, b)| [(x, a), (x, b)]),
        )
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in &all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = |a: f64, b: f64| {
        let d = if b - a > 1e-12 {
            0.05 * (b - a)
        } else {
            0.5f64.max(a.abs() * 0.1)
        };
        (a - d, b + d)
    };
    let ((x0, x1), (y0, y1)) = (pad(x0, x1), pad(y0, y1));
    let legend_at = legend_corner(all.iter().copied(), (x0, x1), (y0, y1));
    Layout {
        runs,
        tr,
        bars,
        x: (x0, x1),
        y: (y0, y1),
        legend_at,
    }
}

fn draw_panel(area: &DrawingArea<BitMapBackend, Shift>, p: &Panel) -> Result<(), String> {
    let Layout {
        runs,
        tr,
        bars,
        x: (x0, x1),
        y: (y0, y1),
        legend_at,
    } = layout(p);
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    let mut ch = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    let (lx, ly) = (p.logx, p.logy);
    ch.configure_mesh()
        .x_desc(if lx {
            format!("{} (log scale)", p.xlabel)
        } else {
            p.xlabel.clone()
        })
        .y_desc(if ly {
            format!("{} (log scale)", p.ylabel)
        } else {
            p.ylabel.clone()
        })
        .x_labels(7)
        .y_labels(7)
        .x_label_formatter(&|v| tick(*v, lx))
        .y_label_formatter(&|v| tick(*v, ly))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(e)?;
    // Lines are one pixel wide: plotters draws wider polylines as polygons whose mitred
    // corners spike far out of the plot at sharp turns (a mass series' drops).
    for (i, s) in p.series.iter().enumerate() {
        let col = PALETTE[i % PALETTE.len()].to_rgba();
        let style = col.stroke_width(1);
        let kind = s.kind;
        let name = s.name.clone();
        let legend = move |(x, y): (i32, i32)| -> DynElement<'static, BitMapBackend, (i32, i32)> {
            match kind {
                Kind::Points => Circle::new((x + 10, y), 4, col.filled()).into_dyn(),
                _ => PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)).into_dyn(),
            }
        };
        // The legend entry goes with the first element drawn: a line's first run, or the
        // markers of a points series.
        let mut labelled = false;
        if matches!(kind, Kind::Line | Kind::Dashed | Kind::LinePoints) {
            for run in &runs[i] {
                let anno = if kind == Kind::Dashed {
                    ch.draw_series(DashedLineSeries::new(run.clone(), 8, 5, style))
                        .map_err(e)?
                } else {
                    ch.draw_series(LineSeries::new(run.clone(), style))
                        .map_err(e)?
                };
                if !labelled {
                    anno.label(name.clone()).legend(legend);
                    labelled = true;
                }
            }
        }
        if matches!(kind, Kind::Points | Kind::LinePoints) {
            let r = if kind == Kind::Points { 3 } else { 2 };
            let anno = ch
                .draw_series(tr[i].iter().map(|&q| Circle::new(q, r, col.filled())))
                .map_err(e)?;
            if !labelled {
                anno.label(name.clone()).legend(legend);
            }
        }
        for &(x, a, b) in &bars[i] {
            ch.draw_series(std::iter::once(PathElement::new(
                vec![(x, a), (x, b)],
                col.stroke_width(1),
            )))
            .map_err(e)?;
        }
    }
    if p.series.iter().any(|s| !s.name.is_empty()) {
        ch.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(legend_at)
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// Draw `panels` on a grid of `rows` × `cols` (640 × 480 pixels each) and write the picture
/// to `path` as PNG (through the one PNG writer, atomically).
pub fn plot(path: &Path, panels: &[Panel], rows: usize, cols: usize) -> Result<(), GmlgError> {
    font();
    let (w, h) = (640 * cols as u32, 480 * rows as u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    let drawn = (|| -> Result<(), String> {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let areas = root.split_evenly((rows, cols));
        for (a, p) in areas.iter().zip(panels) {
            draw_panel(a, p)?;
        }
        root.present().map_err(|e| e.to_string())
    })();
    drawn.map_err(|e| {
        GmlgError::io(
            format!("drawing {}", path.display()),
            std::io::Error::other(e),
        )
    })?;
    let img = crate::record::render::Image {
        width: w,
        height: h,
        rgb,
    };
    crate::record::render::write_png(&img, path)
}
