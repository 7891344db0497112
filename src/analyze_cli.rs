//! `gmlg analyze DIR... --out REPORT_DIR`: read pile, silo and merged sweep outputs, fit, and
//! write every curve as CSV, a PNG per figure of the paper and `analysis.json`.

use crate::usage;
use anyhow::Result;
use clap::Args;
use gmlg::analyze::*;
use gmlg::pile::GrainRecord;
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Args)]
#[command(
    after_help = "Inputs: any mix of `gmlg pile` output dirs (grains.csv + run.json), `gmlg silo` output dirs \
(slope.csv + angle.json) and merged sweeps (DIR/merged or DIR holding index.json). Pile runs are grouped by (L, p_mu). \
Writes into REPORT_DIR: figN_*.csv (every curve), figN_*.png (Fig. 4 angle vs p_mu, 6 mass vs grains, 7 spectra, \
8 lifetime collapse with raw curves, 9 droplet collapse, 10 stretched exponential, 11 friction dependence, \
12 dissipated energy) and analysis.json (every fitted number with its uncertainty, fit range and method). A figure \
without data is skipped with a note."
)]
pub(crate) struct AnalyzeArgs {
    /// Pile, silo or merged sweep directories.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Report directory (created; existing files in it are overwritten).
    #[arg(long)]
    out: PathBuf,
    /// Log bins per decade.
    #[arg(long, default_value_t = 10.0)]
    bins_per_decade: f64,
    /// Bins with fewer samples are left out of the collapse fits.
    #[arg(long, default_value_t = 10)]
    min_count: u64,
    /// Bootstrap refits for the collapse uncertainties.
    #[arg(long, default_value_t = 100)]
    boot: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// p_mu of the lifetime/droplet/dissipation figures (the nearest present is used; paper: 0.5).
    #[arg(long, default_value_t = 0.5)]
    pmu: f64,
    /// p_mu of the mass series and spectra (nearest present; paper: 0.34).
    #[arg(long, default_value_t = 0.34)]
    pmu_mass: f64,
    /// Power-law fit range of the lifetime T, as LO:HI (default: from the density maximum to the 90 % quantile).
    #[arg(long, value_name = "LO:HI")]
    t_range: Option<String>,
    /// Power-law fit range of the droplet mass M, as LO:HI.
    #[arg(long, value_name = "LO:HI")]
    m_range: Option<String>,
    /// Power-law fit range of the dissipated energy, as LO:HI.
    #[arg(long, value_name = "LO:HI")]
    e_range: Option<String>,
    /// γ held fixed in the second stretched-exponential fit (paper: 0.34).
    #[arg(long, default_value_t = 0.34)]
    gamma: f64,
    /// Which lifetime T the lifetime figure and fits use: `injection` (column `lifetime`,
    /// updates from injection, MODEL.md §8) or `contact` (column `lifetime_contact`, from the
    /// first disturbance of the pile: the grain's free fall left out; needs grains.csv files
    /// written with that column).
    #[arg(long, value_enum, default_value_t = LifetimeFrom::Injection)]
    lifetime_from: LifetimeFrom,
}

/// The origin of the lifetime T (`--lifetime-from`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum LifetimeFrom {
    Injection,
    Contact,
}

/// One pile run.
struct PileRun {
    size: usize,
    p_mu: f64,
    mass: Vec<f64>,
    lifetime: Vec<f64>,
    outflow: Vec<f64>,
    dissipated: Vec<f64>,
}

/// The angles of one silo run.
struct SiloRun {
    width: usize,
    p_mu: f64,
    repose: f64,
    marginal: f64,
}

#[derive(Default)]
struct Inputs {
    /// Read the lifetime from the `lifetime_contact` column instead of `lifetime`.
    contact: bool,
    piles: Vec<PileRun>,
    silos: Vec<SiloRun>,
    sources: Vec<Value>,
    notes: Vec<String>,
}

fn read(p: &Path) -> Result<String, String> {
    std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))
}

fn read_json(p: &Path) -> Result<Value, String> {
    serde_json::from_str(&read(p)?).map_err(|e| format!("{}: {e}", p.display()))
}

/// grains.csv (with `lead` leading columns, e.g. task,run,seed): the runs, split by the first
/// leading column when there is one. The lifetime is column `lifetime`, or `lifetime_contact`
/// when `contact` is set (an error for files written before that column).
fn parse_grains(p: &Path, lead: &[&str], contact: bool) -> Result<Vec<[Vec<f64>; 4]>, String> {
    let text = read(p)?;
    let mut lines = text.lines();
    let with_lead = |h: &str| {
        if lead.is_empty() {
            h.to_string()
        } else {
            format!("{},{}", lead.join(","), h)
        }
    };
    let (want, old) = (
        with_lead(GrainRecord::CSV_HEADER),
        with_lead(GrainRecord::CSV_HEADER_V1),
    );
    let head = lines.next().map(str::trim_end);
    if head != Some(want.as_str()) && head != Some(old.as_str()) {
        return Err(format!("{}:1: expected the header {want}", p.display()));
    }
    let head = head.unwrap_or_default();
    let ncol = head.split(',').count();
    let o = lead.len();
    let life_col = if contact {
        head.split(',')
            .position(|h| h == "lifetime_contact")
            .ok_or_else(|| {
                format!(
                    "{}:1: no lifetime_contact column (written before it existed), needed by --lifetime-from contact",
                    p.display()
                )
            })?
    } else {
        o + 2
    };
    let mut runs: Vec<[Vec<f64>; 4]> = vec![];
    let mut last_key: Option<String> = None;
    for (i, l) in lines.enumerate() {
        let l = l.trim_end();
        if l.is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').collect();
        if f.len() != ncol {
            return Err(format!(
                "{}:{}: {} fields, expected {ncol}",
                p.display(),
                i + 2,
                f.len()
            ));
        }
        let num = |k: usize| -> Result<f64, String> {
            f[k].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    format!(
                        "{}:{}: field {} '{}' is not a number",
                        p.display(),
                        i + 2,
                        k + 1,
                        f[k]
                    )
                })
        };
        let key = if lead.is_empty() {
            String::new()
        } else {
            f[0].to_string()
        };
        if last_key.as_ref() != Some(&key) {
            runs.push(Default::default());
            last_key = Some(key);
        }
        let r = runs.last_mut().expect("run");
        r[0].push(num(o + 1)?);
        r[1].push(num(life_col)?);
        r[2].push(num(o + 3)?);
        r[3].push(num(o + 4)?);
    }
    Ok(runs)
}

fn pile_run(size: usize, p_mu: f64, c: [Vec<f64>; 4]) -> PileRun {
    let [mass, lifetime, outflow, dissipated] = c;
    PileRun {
        size,
        p_mu,
        mass,
        lifetime,
        outflow,
        dissipated,
    }
}

fn load(dir: &Path, inp: &mut Inputs) -> Result<(), String> {
    if !dir.is_dir() {
        return Err(format!("{}: not a directory", dir.display()));
    }
    let has = |f: &str| dir.join(f).is_file();
    if has("grains.csv") && has("run.json") {
        let rj = read_json(&dir.join("run.json"))?;
        let size = rj["size"]
            .as_u64()
            .ok_or_else(|| format!("{}: no size", dir.join("run.json").display()))?;
        let p_mu = rj["params"]["p_mu"]
            .as_f64()
            .ok_or_else(|| format!("{}: no params.p_mu", dir.join("run.json").display()))?;
        for r in parse_grains(&dir.join("grains.csv"), &[], inp.contact)? {
            inp.piles.push(pile_run(size as usize, p_mu, r));
        }
        inp.sources.push(
            json!({"dir": dir.display().to_string(), "kind": "pile", "size": size, "p_mu": p_mu}),
        );
    } else if has("slope.csv") && has("angle.json") {
        let a = read_json(&dir.join("angle.json"))?;
        let p_mu = a["params"]["p_mu"]
            .as_f64()
            .ok_or_else(|| format!("{}: no params.p_mu", dir.join("angle.json").display()))?;
        let width = a["width"].as_u64().unwrap_or(0) as usize;
        let g = &a["angles"];
        match (
            g["angle_of_repose"].as_f64(),
            g["angle_of_marginal_stability"].as_f64(),
        ) {
            (Some(repose), Some(marginal)) => inp.silos.push(SiloRun {
                width,
                p_mu,
                repose,
                marginal,
            }),
            _ => inp.notes.push(format!(
                "{}: no angles (too few slope samples); left out",
                dir.display()
            )),
        }
        inp.sources.push(
            json!({"dir": dir.display().to_string(), "kind": "silo", "width": width, "p_mu": p_mu}),
        );
    } else if has("index.json") || dir.join("merged/index.json").is_file() {
        let m = if has("index.json") {
            dir.to_path_buf()
        } else {
            dir.join("merged")
        };
        let idx = read_json(&m.join("index.json"))?;
        let groups = idx["groups"].as_array().ok_or_else(|| {
            format!(
                "{}: no groups (not a merged sweep index)",
                m.join("index.json").display()
            )
        })?;
        for g in groups {
            let name = g["name"].as_str().unwrap_or_default();
            let p_mu = g["p_mu"].as_f64().ok_or_else(|| {
                format!(
                    "{}: group {name} has no p_mu",
                    m.join("index.json").display()
                )
            })?;
            match g["kind"].as_str() {
                Some("pile") => {
                    let size = g["size"].as_u64().unwrap_or(0) as usize;
                    for r in parse_grains(
                        &m.join(name).join("grains.csv"),
                        &["task", "run", "seed"],
                        inp.contact,
                    )? {
                        inp.piles.push(pile_run(size, p_mu, r));
                    }
                }
                Some("silo") => {
                    let width = g["width"].as_u64().unwrap_or(0) as usize;
                    let p = m.join(name).join("angles.csv");
                    let text = read(&p)?;
                    for (i, l) in text.lines().enumerate().skip(1) {
                        let f: Vec<&str> = l.split(',').collect();
                        if f.len() < 8 {
                            return Err(format!(
                                "{}:{}: {} fields, expected 8",
                                p.display(),
                                i + 1,
                                f.len()
                            ));
                        }
                        match (f[3].parse::<f64>(), f[5].parse::<f64>()) {
                            (Ok(repose), Ok(marginal)) => inp.silos.push(SiloRun {
                                width,
                                p_mu,
                                repose,
                                marginal,
                            }),
                            _ => inp.notes.push(format!(
                                "{}:{}: no angles; left out",
                                p.display(),
                                i + 1
                            )),
                        }
                    }
                }
                other => {
                    return Err(format!(
                        "{}: group {name} of unknown kind {other:?}",
                        m.join("index.json").display()
                    ));
                }
            }
        }
        inp.sources.push(json!({"dir": dir.display().to_string(), "kind": "merged sweep", "groups": groups.len()}));
    } else {
        return Err(format!(
            "{}: neither a pile output (grains.csv + run.json), a silo output (slope.csv + angle.json) nor a merged sweep (index.json)",
            dir.display()
        ));
    }
    Ok(())
}

fn parse_range(s: &Option<String>, flag: &str) -> Option<(f64, f64)> {
    let s = s.as_ref()?;
    let (a, b) = s
        .split_once(':')
        .unwrap_or_else(|| usage(format!("{flag} {s}: expected LO:HI")));
    match (a.parse::<f64>(), b.parse::<f64>()) {
        (Ok(a), Ok(b)) if a > 0.0 && b > a => Some((a, b)),
        _ => usage(format!("{flag} {s}: expected LO:HI with 0 < LO < HI")),
    }
}

// ---------------------------------------------------------------- plotting

const PALETTE: [RGBColor; 8] = [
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
        let bytes: &'static [u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
        for st in [FontStyle::Normal, FontStyle::Bold] {
            let _ = plotters::style::register_font("sans-serif", st, bytes);
        }
    });
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Line,
    Points,
    Dashed,
}

struct Series {
    name: String,
    pts: Vec<(f64, f64)>,
    kind: Kind,
    /// Vertical error bars (x, y_lo, y_hi).
    bars: Vec<(f64, f64, f64)>,
}

fn series(name: impl Into<String>, pts: Vec<(f64, f64)>, kind: Kind) -> Series {
    Series {
        name: name.into(),
        pts,
        kind,
        bars: vec![],
    }
}

struct Panel {
    title: String,
    xlabel: String,
    ylabel: String,
    logx: bool,
    logy: bool,
    series: Vec<Series>,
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
        return if v.abs() >= 1e4 || (v != 0.0 && v.abs() < 1e-2) {
            format!("{v:.1e}")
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

fn draw_panel(area: &DrawingArea<BitMapBackend, Shift>, p: &Panel) -> Result<(), String> {
    let tx = |v: f64| if p.logx { v.log10() } else { v };
    let ty = |v: f64| if p.logy { v.log10() } else { v };
    let ok = |x: f64, y: f64| {
        (!p.logx || x > 0.0) && (!p.logy || y > 0.0) && x.is_finite() && y.is_finite()
    };
    let tr: Vec<Vec<(f64, f64)>> = p
        .series
        .iter()
        .map(|s| {
            s.pts
                .iter()
                .filter(|q| ok(q.0, q.1))
                .map(|&(x, y)| (tx(x), ty(y)))
                .collect()
        })
        .collect();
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
    for (i, s) in p.series.iter().enumerate() {
        let col = PALETTE[i % PALETTE.len()].to_rgba();
        let pts = tr[i].clone();
        let anno = match s.kind {
            Kind::Line => ch
                .draw_series(LineSeries::new(pts, col.stroke_width(2)))
                .map_err(e)?,
            Kind::Dashed => ch
                .draw_series(DashedLineSeries::new(pts, 8, 5, col.stroke_width(2)))
                .map_err(e)?,
            Kind::Points => ch
                .draw_series(pts.into_iter().map(|q| Circle::new(q, 3, col.filled())))
                .map_err(e)?,
        };
        let kind = s.kind;
        anno.label(s.name.clone()).legend(
            move |(x, y)| -> DynElement<'static, BitMapBackend, (i32, i32)> {
                if kind == Kind::Points {
                    Circle::new((x + 10, y), 4, col.filled()).into_dyn()
                } else {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)).into_dyn()
                }
            },
        );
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

fn plot(path: &Path, panels: &[Panel], rows: usize, cols: usize) -> Result<(), String> {
    font();
    let size = (640 * cols as u32, 480 * rows as u32);
    {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let areas = root.split_evenly((rows, cols));
        for (a, p) in areas.iter().zip(panels) {
            draw_panel(a, p)?;
        }
        root.present()
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

// ---------------------------------------------------------------- analysis

struct Group<'a> {
    size: usize,
    p_mu: f64,
    runs: Vec<&'a PileRun>,
}

fn groups(piles: &[PileRun]) -> Vec<Group<'_>> {
    let mut m: BTreeMap<(usize, String), Group> = BTreeMap::new();
    for r in piles {
        m.entry((r.size, format!("{:020.10}", r.p_mu)))
            .or_insert_with(|| Group {
                size: r.size,
                p_mu: r.p_mu,
                runs: vec![],
            })
            .runs
            .push(r);
    }
    m.into_values().collect()
}

/// The p_mu nearest `target` among those with at least `min_sizes` sizes.
fn pick_pmu(gs: &[Group], target: f64, min_sizes: usize) -> Option<f64> {
    let mut by: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    for g in gs {
        by.entry(format!("{:020.10}", g.p_mu))
            .or_insert((g.p_mu, 0))
            .1 += 1;
    }
    by.values()
        .filter(|v| v.1 >= min_sizes)
        .map(|v| v.0)
        .min_by(|a, b| (a - target).abs().total_cmp(&(b - target).abs()))
}

fn at_pmu<'a, 'b>(gs: &'b [Group<'a>], p: f64) -> Vec<&'b Group<'a>> {
    gs.iter().filter(|g| (g.p_mu - p).abs() < 1e-12).collect()
}

fn column(g: &Group, c: usize) -> Vec<Vec<f64>> {
    g.runs
        .iter()
        .map(|r| match c {
            0 => r.mass.clone(),
            1 => r.lifetime.clone(),
            2 => r.outflow.clone(),
            _ => r.dissipated.clone(),
        })
        .collect()
}

struct Report {
    out: PathBuf,
    figures: serde_json::Map<String, Value>,
    notes: Vec<String>,
}

impl Report {
    fn csv(&self, name: &str, text: &str) -> Result<(), String> {
        let p = self.out.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))
    }
    fn skip(&mut self, fig: &str, why: String) {
        let line = format!("{fig} skipped: {why}");
        eprintln!("note: {line}");
        self.notes.push(line.clone());
        self.figures.insert(fig.into(), json!({"skipped": why}));
    }
    fn done(&mut self, fig: &str, csv: &[&str], png: &str) {
        self.figures
            .insert(fig.into(), json!({"csv": csv, "png": png}));
    }
}

fn density_rows(buf: &mut String, prefix: &str, d: &Density) {
    for i in 0..d.x.len() {
        let _ = writeln!(
            buf,
            "{prefix},{},{},{},{},{}",
            d.x[i], d.lo[i], d.hi[i], d.density[i], d.count[i]
        );
    }
}

fn pts(d: &Density) -> Vec<(f64, f64)> {
    d.x.iter().copied().zip(d.density.iter().copied()).collect()
}

fn power_law_json(samples: &[f64], range: Option<(f64, f64)>, b: Binning) -> Value {
    let d = log_density(samples, b);
    let r = range.map(|r| (r, "given on the command line")).or_else(|| {
        default_power_law_range(samples, &d).map(|r| (r, "upper edge of the highest bin of the density to the 90% quantile of the positive samples"))
    });
    match r {
        None => {
            json!({"skipped": "fit range shorter than a factor of 4 (give one with --t-range/--m-range/--e-range)", "n": d.n, "zeros": d.zeros})
        }
        Some(((lo, hi), how)) => match fit_power_law(samples, lo, hi, b) {
            Some(f) => {
                json!({"fit": f, "range_rule": how, "n_positive": d.n, "zeros_skipped": d.zeros, "negative_skipped": d.negative})
            }
            None => {
                json!({"skipped": format!("fewer than 10 samples in [{lo}, {hi}] or no solution"), "range": [lo, hi]})
            }
        },
    }
}

pub(crate) fn run(a: AnalyzeArgs) -> Result<()> {
    if a.bins_per_decade.is_nan() || a.bins_per_decade <= 0.0 {
        usage(format!(
            "--bins-per-decade {}: must be positive",
            a.bins_per_decade
        ));
    }
    let ranges = (
        parse_range(&a.t_range, "--t-range"),
        parse_range(&a.m_range, "--m-range"),
        parse_range(&a.e_range, "--e-range"),
    );
    let mut inp = Inputs {
        contact: a.lifetime_from == LifetimeFrom::Contact,
        ..Default::default()
    };
    for d in &a.dirs {
        if let Err(e) = load(d, &mut inp) {
            usage(e);
        }
    }
    if let Err(e) = std::fs::create_dir_all(&a.out) {
        usage(format!("{}: {e}", a.out.display()));
    }
    let b = Binning {
        bins_per_decade: a.bins_per_decade,
        discrete: true,
    };
    let mut rep = Report {
        out: a.out.clone(),
        figures: Default::default(),
        notes: std::mem::take(&mut inp.notes),
    };
    let gs = groups(&inp.piles);
    let mut j = serde_json::Map::new();
    j.insert("gmlg_version".into(), gmlg::VERSION.into());
    j.insert("inputs".into(), inp.sources.clone().into());
    j.insert(
        "lifetime_from".into(),
        if inp.contact {
            "contact: column lifetime_contact, updates from the first disturbance of the pile"
        } else {
            "injection: column lifetime, updates from injection (MODEL.md §8)"
        }
        .into(),
    );
    j.insert(
        "groups".into(),
        gs.iter()
            .map(|g| json!({"size": g.size, "p_mu": g.p_mu, "runs": g.runs.len(), "grains": g.runs.iter().map(|r| r.mass.len()).sum::<usize>()}))
            .collect::<Vec<_>>()
            .into(),
    );
    j.insert(
        "binning".into(),
        json!({"bins_per_decade": a.bins_per_decade, "integer_bins": true, "density": "count / (positive samples · number of integers in the bin); zeros skipped and counted", "centre": "geometric mean of the smallest and largest integer in the bin"}),
    );
    let err = |e: String| anyhow::anyhow!(e);

    // Fig. 4: angle vs p_mu.
    if inp.silos.is_empty() {
        rep.skip("fig4_angle", "no silo outputs among the inputs".into());
    } else {
        // (width, p_mu key) → (p_mu, angles of repose, angles of marginal stability).
        type Angles = (f64, Vec<f64>, Vec<f64>);
        let mut agg: BTreeMap<(usize, String), Angles> = BTreeMap::new();
        for s in &inp.silos {
            let e = agg
                .entry((s.width, format!("{:020.10}", s.p_mu)))
                .or_insert((s.p_mu, vec![], vec![]));
            e.1.push(s.repose);
            e.2.push(s.marginal);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let se = |v: &[f64]| {
            if v.len() < 2 {
                return f64::NAN;
            }
            let m = mean(v);
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64 / v.len() as f64)
                .sqrt()
        };
        let mut csv = String::from(
            "width,p_mu,runs,angle_of_repose,repose_stderr,angle_of_marginal_stability,marginal_stderr\n",
        );
        let mut rows = vec![];
        let mut by_w: BTreeMap<usize, Series> = BTreeMap::new();
        for ((w, _), (p, r, m)) in &agg {
            let (mr, mm) = (mean(r), mean(m));
            let _ = writeln!(csv, "{w},{p},{},{mr},{},{mm},{}", r.len(), se(r), se(m));
            rows.push(json!({"width": w, "p_mu": p, "runs": r.len(), "angle_of_repose": mr, "repose_stderr_over_runs": se(r), "angle_of_marginal_stability": mm, "marginal_stderr_over_runs": se(m)}));
            let s = by_w.entry(*w).or_insert_with(|| {
                series(
                    format!("W = {w} (bar: up to marginal stability)"),
                    vec![],
                    Kind::Points,
                )
            });
            s.pts.push((*p, mr));
            s.bars.push((*p, mr, mm));
        }
        rep.csv("fig4_angle.csv", &csv).map_err(err)?;
        plot(
            &a.out.join("fig4_angle.png"),
            &[Panel {
                title: "Fig. 4: angle of repose vs friction (silo)".into(),
                xlabel: "p_mu".into(),
                ylabel: "angle (degrees)".into(),
                logx: false,
                logy: false,
                series: by_w.into_values().collect(),
            }],
            1,
            1,
        )
        .map_err(err)?;
        j.insert("angles".into(), json!({"rows": rows, "method": gmlg::silo::ANGLE_METHOD, "error_bar": "from the angle of repose to the angle of marginal stability, as in the paper"}));
        rep.done("fig4_angle", &["fig4_angle.csv"], "fig4_angle.png");
    }

    // Fig. 6 and 7: mass series and spectra.
    let mut spectra_json = vec![];
    match pick_pmu(&gs, a.pmu_mass, 1) {
        None => {
            rep.skip("fig6_mass", "no pile runs among the inputs".into());
            rep.skip("fig7_spectra", "no pile runs among the inputs".into());
        }
        Some(pm) => {
            let g = at_pmu(&gs, pm);
            let two: Vec<&&Group> = if g.len() >= 2 {
                vec![&g[0], &g[g.len() - 1]]
            } else {
                vec![&g[0]]
            };
            if g.len() < 2 {
                rep.notes.push(format!(
                    "fig6_mass: only one size at p_mu = {pm}; one panel"
                ));
            }
            let mut csv = String::from("L,p_mu,grain,mass\n");
            let mut panels = vec![];
            for gr in &two {
                let m = &gr.runs[0].mass;
                for (i, v) in m.iter().enumerate() {
                    let _ = writeln!(csv, "{},{},{},{v}", gr.size, gr.p_mu, i);
                }
                panels.push(Panel {
                    title: format!("Fig. 6: pile mass, L = {}, p_mu = {}", gr.size, gr.p_mu),
                    xlabel: "grains dropped (after warm-up)".into(),
                    ylabel: "mass (particles)".into(),
                    logx: false,
                    logy: false,
                    series: vec![series(
                        format!("L = {} (run 1 of {})", gr.size, gr.runs.len()),
                        m.iter().enumerate().map(|(i, &v)| (i as f64, v)).collect(),
                        Kind::Line,
                    )],
                });
            }
            rep.csv("fig6_mass.csv", &csv).map_err(err)?;
            let n = panels.len();
            plot(&a.out.join("fig6_mass.png"), &panels, n, 1).map_err(err)?;
            rep.done("fig6_mass", &["fig6_mass.csv"], "fig6_mass.png");

            let mut csv = String::from("L,p_mu,runs,length,frequency,power\n");
            let mut ss = vec![];
            for gr in &g {
                let cols = column(gr, 0);
                let refs: Vec<&[f64]> = cols.iter().map(|v| v.as_slice()).collect();
                let Some(s) = power_spectrum(&refs, true) else {
                    rep.notes.push(format!(
                        "fig7_spectra: L = {} has fewer than 4 grains",
                        gr.size
                    ));
                    continue;
                };
                for (f, p) in s.freq.iter().zip(&s.power) {
                    let _ = writeln!(
                        csv,
                        "{},{},{},{},{f},{p}",
                        gr.size, gr.p_mu, s.n_series, s.length
                    );
                }
                let peak = spectral_peak(&s, 2);
                spectra_json.push(json!({"size": gr.size, "p_mu": gr.p_mu, "runs": s.n_series, "length": s.length, "peak": peak}));
                ss.push(series(
                    format!("L = {} ({} runs)", gr.size, s.n_series),
                    s.freq
                        .iter()
                        .copied()
                        .zip(s.power.iter().copied())
                        .collect(),
                    Kind::Line,
                ));
            }
            if ss.is_empty() {
                rep.skip("fig7_spectra", "no series long enough".into());
            } else {
                rep.csv("fig7_spectra.csv", &csv).map_err(err)?;
                plot(
                    &a.out.join("fig7_spectra.png"),
                    &[Panel {
                        title: format!("Fig. 7: power spectrum of the pile mass, p_mu = {pm}"),
                        xlabel: "frequency (1/grain)".into(),
                        ylabel: "power".into(),
                        logx: true,
                        logy: true,
                        series: ss,
                    }],
                    1,
                    1,
                )
                .map_err(err)?;
                rep.done("fig7_spectra", &["fig7_spectra.csv"], "fig7_spectra.png");
            }
        }
    }
    j.insert(
        "spectra".into(),
        json!({"p_mu": pick_pmu(&gs, a.pmu_mass, 1), "per_size": spectra_json, "method": "rustfft of each run's mass series (one value per grain), mean removed, Hann window, |X_k|^2 / sum w^2, averaged over the runs of a size truncated to the shortest; peak = largest power above the 2 lowest bins, prominence = peak / median power"}),
    );

    // Fig. 8, 9, 12: lifetime, droplets, dissipation at p_mu ≈ a.pmu.
    let pc = pick_pmu(&gs, a.pmu, 2).or_else(|| pick_pmu(&gs, a.pmu, 1));
    let copt = CollapseOptions {
        binning: b,
        min_count: a.min_count,
        n_boot: a.boot,
        seed: a.seed,
        ..Default::default()
    };
    for (col, key, fig, sym, range) in [
        (1usize, "lifetime", "fig8_lifetime", "T", ranges.0),
        (2, "droplets", "fig9_droplets", "M", ranges.1),
    ] {
        let Some(p) = pc else {
            rep.skip(fig, "no pile runs among the inputs".into());
            continue;
        };
        let g = at_pmu(&gs, p);
        let mut dens = String::from("L,p_mu,x,lo,hi,density,count\n");
        let mut raw = vec![];
        let mut pl = vec![];
        for gr in &g {
            let s = column(gr, col).concat();
            let d = log_density(&s, b);
            density_rows(&mut dens, &format!("{},{}", gr.size, gr.p_mu), &d);
            raw.push(series(format!("L = {}", gr.size), pts(&d), Kind::Line));
            let mut v = power_law_json(&s, range, b);
            v["size"] = gr.size.into();
            pl.push(v);
        }
        let mut entry = json!({"p_mu": p, "power_law": pl});
        rep.csv(&format!("{fig}_density.csv"), &dens).map_err(err)?;
        let groups_s: Vec<SizeSamples> = g
            .iter()
            .map(|gr| SizeSamples {
                size: gr.size as f64,
                runs: column(gr, col),
            })
            .collect();
        let fit = if g.len() >= 2 {
            fit_collapse(&groups_s, &copt)
        } else {
            None
        };
        match fit {
            None => {
                let why = if g.len() < 2 {
                    format!(
                        "one size only at p_mu = {p}: no collapse; raw densities in {fig}_density.csv"
                    )
                } else {
                    "collapse fit failed (too few overlapping bins)".into()
                };
                entry["collapse"] = json!({"skipped": why.clone()});
                plot(
                    &a.out.join(format!("{fig}.png")),
                    &[Panel {
                        title: format!(
                            "{sym} density, p_mu = {p} (no collapse: {})",
                            if g.len() < 2 {
                                "one size"
                            } else {
                                "fit failed"
                            }
                        ),
                        xlabel: sym.into(),
                        ylabel: format!("p({sym})"),
                        logx: true,
                        logy: true,
                        series: raw,
                    }],
                    1,
                    1,
                )
                .map_err(err)?;
                rep.notes.push(format!("{fig}: {why}"));
                rep.done(fig, &[&format!("{fig}_density.csv")], &format!("{fig}.png"));
            }
            Some(f) => {
                let mut csv = String::from("L,p_mu,x_scaled,p_scaled,alpha,lambda\n");
                let mut coll = vec![];
                for gr in &g {
                    let d = log_density(&column(gr, col).concat(), b);
                    let l = gr.size as f64;
                    let q: Vec<(f64, f64)> = pts(&d)
                        .into_iter()
                        .map(|(x, y)| (x / l.powf(f.lambda), y * l.powf(f.alpha)))
                        .collect();
                    for (x, y) in &q {
                        let _ = writeln!(
                            csv,
                            "{},{},{x},{y},{},{}",
                            gr.size, gr.p_mu, f.alpha, f.lambda
                        );
                    }
                    coll.push(series(format!("L = {}", gr.size), q, Kind::Line));
                }
                rep.csv(&format!("{fig}_collapse.csv"), &csv).map_err(err)?;
                let (an, ln) = if col == 1 {
                    ("alpha", "lambda")
                } else {
                    ("beta", "mu")
                };
                // Raw curves: the smallest and the largest size, as in the paper's inset.
                let raw2: Vec<Series> = if raw.len() > 2 {
                    let last = raw.len() - 1;
                    raw.into_iter()
                        .enumerate()
                        .filter(|(i, _)| *i == 0 || *i == last)
                        .map(|x| x.1)
                        .collect()
                } else {
                    raw
                };
                plot(
                    &a.out.join(format!("{fig}.png")),
                    &[
                        Panel {
                            title: format!("raw {sym} densities, p_mu = {p}"),
                            xlabel: sym.into(),
                            ylabel: format!("p({sym}, L)"),
                            logx: true,
                            logy: true,
                            series: raw2,
                        },
                        Panel {
                            title: format!(
                                "Fig. {}: collapse, {an} = {:.2} ± {:.2}, {ln} = {:.2} ± {:.2}",
                                if col == 1 { 8 } else { 9 },
                                f.alpha,
                                f.alpha_err,
                                f.lambda,
                                f.lambda_err
                            ),
                            xlabel: format!("{sym} / L^{ln}"),
                            ylabel: format!("p({sym}, L) · L^{an}"),
                            logx: true,
                            logy: true,
                            series: coll,
                        },
                    ],
                    1,
                    2,
                )
                .map_err(err)?;
                entry["collapse"] = json!({an: f.alpha, format!("{an}_err"): f.alpha_err, ln: f.lambda, format!("{ln}_err"): f.lambda_err, "fit": f, "exponent_from_collapse": f.alpha / f.lambda});
                rep.done(
                    fig,
                    &[
                        &format!("{fig}_density.csv"),
                        &format!("{fig}_collapse.csv"),
                    ],
                    &format!("{fig}.png"),
                );
            }
        }
        j.insert(key.into(), entry);
    }

    // Fig. 10: stretched exponential of the droplets at the smallest L.
    match pc {
        None => rep.skip("fig10_stretched", "no pile runs among the inputs".into()),
        Some(p) => {
            let g = at_pmu(&gs, p);
            let gr = g[0];
            let s = column(gr, 2).concat();
            let d = log_density(&s, b);
            match fit_stretched_exp(&d, 1.0, f64::INFINITY, a.gamma) {
                None => {
                    rep.skip(
                        "fig10_stretched",
                        format!("fewer than 5 droplet bins at L = {}", gr.size),
                    );
                    j.insert(
                        "stretched_exponential".into(),
                        json!({"skipped": "fewer than 5 droplet bins", "size": gr.size}),
                    );
                }
                Some(f) => {
                    let mut csv =
                        String::from("L,p_mu,M,density,count,fit_gamma_free,fit_gamma_fixed\n");
                    let free = |m: f64| (f.ln_amplitude - f.c * m.powf(f.gamma)).exp();
                    let fixed =
                        |m: f64| (f.ln_amplitude_fixed - f.c_fixed * m.powf(f.gamma_fixed)).exp();
                    for i in 0..d.x.len() {
                        let _ = writeln!(
                            csv,
                            "{},{},{},{},{},{},{}",
                            gr.size,
                            p,
                            d.x[i],
                            d.density[i],
                            d.count[i],
                            free(d.x[i]),
                            fixed(d.x[i])
                        );
                    }
                    rep.csv("fig10_stretched.csv", &csv).map_err(err)?;
                    let xs: Vec<f64> = d.x.clone();
                    plot(
                        &a.out.join("fig10_stretched.png"),
                        &[Panel {
                            title: format!(
                                "Fig. 10: droplets L = {}, p_mu = {p}: exp(-c M^gamma)",
                                gr.size
                            ),
                            xlabel: "M".into(),
                            ylabel: "p(M)".into(),
                            logx: true,
                            logy: true,
                            series: vec![
                                series("data", pts(&d), Kind::Points),
                                series(
                                    format!(
                                        "gamma = {:.3} ± {:.3}, c = {:.2} ± {:.2}",
                                        f.gamma, f.gamma_err, f.c, f.c_err
                                    ),
                                    xs.iter().map(|&m| (m, free(m))).collect(),
                                    Kind::Line,
                                ),
                                series(
                                    format!(
                                        "gamma = {} fixed, c = {:.2} ± {:.2}",
                                        f.gamma_fixed, f.c_fixed, f.c_fixed_err
                                    ),
                                    xs.iter().map(|&m| (m, fixed(m))).collect(),
                                    Kind::Dashed,
                                ),
                            ],
                        }],
                        1,
                        1,
                    )
                    .map_err(err)?;
                    j.insert(
                        "stretched_exponential".into(),
                        json!({"size": gr.size, "p_mu": p, "fit": f}),
                    );
                    rep.done(
                        "fig10_stretched",
                        &["fig10_stretched.csv"],
                        "fig10_stretched.png",
                    );
                }
            }
        }
    }

    // Fig. 11: friction dependence of the droplets at the largest L with ≥ 2 p_mu.
    let mut sizes: BTreeMap<usize, Vec<&Group>> = BTreeMap::new();
    for g in &gs {
        sizes.entry(g.size).or_default().push(g);
    }
    match sizes.iter().rev().find(|(_, v)| v.len() >= 2) {
        None => rep.skip(
            "fig11_friction",
            "no size with runs at two or more p_mu".into(),
        ),
        Some((l, v)) => {
            let mut csv = String::from("L,p_mu,M,lo,hi,density,count\n");
            let mut ss = vec![];
            let mut fr = vec![];
            for gr in v {
                let s = column(gr, 2).concat();
                let d = log_density(&s, b);
                density_rows(&mut csv, &format!("{l},{}", gr.p_mu), &d);
                ss.push(series(format!("p_mu = {}", gr.p_mu), pts(&d), Kind::Line));
                let mut pl = power_law_json(&s, ranges.1, b);
                pl["p_mu"] = gr.p_mu.into();
                fr.push(pl);
            }
            rep.csv("fig11_friction.csv", &csv).map_err(err)?;
            plot(
                &a.out.join("fig11_friction.png"),
                &[Panel {
                    title: format!("Fig. 11: droplet density vs friction, L = {l}"),
                    xlabel: "M".into(),
                    ylabel: "p(M)".into(),
                    logx: true,
                    logy: true,
                    series: ss,
                }],
                1,
                1,
            )
            .map_err(err)?;
            j.insert("friction".into(), json!({"size": l, "power_law": fr}));
            rep.done(
                "fig11_friction",
                &["fig11_friction.csv"],
                "fig11_friction.png",
            );
        }
    }

    // Fig. 12: dissipated energy.
    match pc {
        None => rep.skip("fig12_dissipated", "no pile runs among the inputs".into()),
        Some(p) => {
            let g = at_pmu(&gs, p);
            let mut csv = String::from("L,p_mu,E,lo,hi,density,count\n");
            let mut ss = vec![];
            let mut fits = vec![];
            for gr in &g {
                let s = column(gr, 3).concat();
                let d = log_density(&s, b);
                density_rows(&mut csv, &format!("{},{}", gr.size, gr.p_mu), &d);
                ss.push(series(format!("L = {}", gr.size), pts(&d), Kind::Line));
                let pos: Vec<f64> = s.iter().copied().filter(|&x| x > 0.0).collect();
                let mut v = power_law_json(&pos, ranges.2, b);
                v["size"] = gr.size.into();
                v["zeros_and_negative_skipped"] = (s.len() - pos.len()).into();
                fits.push(v);
            }
            rep.csv("fig12_dissipated.csv", &csv).map_err(err)?;
            plot(
                &a.out.join("fig12_dissipated.png"),
                &[Panel {
                    title: format!("Fig. 12: dissipated energy per avalanche, p_mu = {p}"),
                    xlabel: "E (potential energy units)".into(),
                    ylabel: "p(E)".into(),
                    logx: true,
                    logy: true,
                    series: ss,
                }],
                1,
                1,
            )
            .map_err(err)?;
            j.insert(
                "dissipated".into(),
                json!({"p_mu": p, "power_law": fits, "note": "positive values only"}),
            );
            rep.done(
                "fig12_dissipated",
                &["fig12_dissipated.csv"],
                "fig12_dissipated.png",
            );
        }
    }

    j.insert("figures".into(), Value::Object(rep.figures.clone()));
    j.insert("notes".into(), rep.notes.clone().into());
    let path = a.out.join("analysis.json");
    std::fs::write(&path, serde_json::to_string_pretty(&Value::Object(j))?)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let made = rep
        .figures
        .values()
        .filter(|v| v.get("png").is_some())
        .count();
    println!(
        "gmlg analyze: {} pile runs in {} groups, {} silo runs; {} figures -> {}",
        inp.piles.len(),
        gs.len(),
        inp.silos.len(),
        made,
        a.out.display()
    );
    Ok(())
}
