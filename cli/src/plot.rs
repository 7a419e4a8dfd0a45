//! Plots as PNG files (plotters' bitmap backend with a vendored DejaVu Sans font, so no
//! system font libraries are needed): line charts with optional bands, and stacked bars.
//! Other commands add their own chart kinds here so all plots share one look.

use std::path::Path;
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

static FONT: Once = Once::new();

/// Registers the vendored font under the family name `sans-serif` (once per process).
pub fn ensure_font() {
    FONT.call_once(|| {
        // The font is compiled in; registration can only fail on a malformed font file.
        let font: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        if plotters::style::register_font("sans-serif", FontStyle::Normal, font).is_err() {
            panic!("the vendored DejaVuSans.ttf is not a valid font");
        }
    });
}

/// The color of series `i` (a color-blind-friendly palette, Okabe-Ito).
pub fn palette(i: usize) -> RGBColor {
    const COLORS: [RGBColor; 8] = [
        RGBColor(0, 114, 178),
        RGBColor(230, 159, 0),
        RGBColor(0, 158, 115),
        RGBColor(213, 94, 0),
        RGBColor(86, 180, 233),
        RGBColor(204, 121, 167),
        RGBColor(240, 228, 66),
        RGBColor(0, 0, 0),
    ];
    COLORS[i % COLORS.len()]
}

/// One line of a line chart, with an optional band (`lo`, `hi` per point) drawn behind it.
pub struct Series {
    /// Legend label.
    pub name: String,
    /// `(x, y)` points in x order.
    pub points: Vec<(f64, f64)>,
    /// Band around the line: `(x, lo, hi)`.
    pub band: Option<Vec<(f64, f64, f64)>>,
}

/// A line chart.
pub struct LineChart<'a> {
    /// Title above the plot.
    pub title: &'a str,
    /// X axis label.
    pub x_label: &'a str,
    /// Y axis label.
    pub y_label: &'a str,
    /// Log-scale x axis (for sweeps over powers of two).
    pub log_x: bool,
}

/// Draws `series` as a line chart into a PNG at `path` (written atomically).
pub fn line_chart(path: &Path, chart: &LineChart, series: &[Series]) -> Result<()> {
    ensure_font();
    let (w, h) = (900u32, 540u32);
    let tmp = png_temp_path(path)?;
    {
        let root = BitMapBackend::new(&tmp, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let pts = series
            .iter()
            .flat_map(|s| s.points.iter().map(|&(x, y)| (x, y, y)).chain(s.band.iter().flatten().copied()));
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (x, lo, hi) in pts.filter(|p| p.0.is_finite() && p.1.is_finite() && p.2.is_finite()) {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(lo), y1.max(hi));
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = ((y1 - y0) * 0.05).max(1e-9);
        let (y0, y1) = (y0 - pad, y1 + pad);
        let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
        let mut builder = ChartBuilder::on(&root);
        builder.caption(chart.title, ("sans-serif", 22)).margin(12).x_label_area_size(42).y_label_area_size(64);
        let legend = legend_corner(series, (x0, x1, y0, y1), chart.log_x);
        if chart.log_x {
            // A sweep has few x values: label exactly those (log scale's own decade ticks
            // crowd together and name values that were never measured).
            let mut ticks: Vec<f64> = series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).collect();
            ticks.sort_by(f64::total_cmp);
            ticks.dedup();
            let x = (x0.max(1e-9)..x1).log_scale().with_key_points(ticks);
            let mut c = builder.build_cartesian_2d(x, y0..y1).map_err(plot_err)?;
            draw_chart(&mut c, chart, series, legend)?;
        } else {
            let mut c = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(plot_err)?;
            draw_chart(&mut c, chart, series, legend)?;
        }
        root.present().map_err(plot_err)?;
    }
    finish_png(&tmp, path)
}

/// The corner of the plot with the fewest data points near it, where the legend hides
/// the least (curves that rise to the right keep the lower right free, and so on).
fn legend_corner(series: &[Series], (x0, x1, y0, y1): (f64, f64, f64, f64), log_x: bool) -> SeriesLabelPosition {
    let fx = |x: f64| {
        if log_x {
            (x.max(1e-9).ln() - x0.max(1e-9).ln()) / (x1.ln() - x0.max(1e-9).ln())
        } else {
            (x - x0) / (x1 - x0)
        }
    };
    let mut counts = [0usize; 4];
    for &(x, y) in series.iter().flat_map(|s| &s.points) {
        let (u, v) = (fx(x), (y - y0) / (y1 - y0));
        let right = u > 0.55;
        let left = u < 0.45;
        let (top, bottom) = (v > 0.65, v < 0.35);
        for (i, hit) in [left && top, right && top, left && bottom, right && bottom].into_iter().enumerate() {
            counts[i] += usize::from(hit);
        }
    }
    // Ties go to the lower right, the usual place (`min_by_key` keeps the first minimum).
    match (0..4).rev().min_by_key(|&i| counts[i]) {
        Some(0) => SeriesLabelPosition::UpperLeft,
        Some(1) => SeriesLabelPosition::UpperRight,
        Some(2) => SeriesLabelPosition::LowerLeft,
        _ => SeriesLabelPosition::LowerRight,
    }
}

/// The axes (labels and short ticks), the series and the legend, on either x scale.
fn draw_chart<'a, 'b: 'a, X, Y>(
    c: &mut ChartContext<'a, BitMapBackend<'b>, Cartesian2d<X, Y>>,
    chart: &LineChart,
    series: &[Series],
    legend: SeriesLabelPosition,
) -> Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    c.configure_mesh()
        .x_desc(chart.x_label)
        .y_desc(chart.y_label)
        .x_label_formatter(&|x| tick_label(*x))
        .y_label_formatter(&|y| tick_label(*y))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(plot_err)?;
    for (i, s) in series.iter().enumerate() {
        let color = palette(i);
        if let Some(band) = &s.band {
            let upper = band.iter().map(|&(x, _, hi)| (x, hi));
            let lower = band.iter().rev().map(|&(x, lo, _)| (x, lo));
            let poly: Vec<(f64, f64)> = upper.chain(lower).collect();
            c.draw_series(std::iter::once(Polygon::new(poly, color.mix(0.2).filled()))).map_err(plot_err)?;
        }
        c.draw_series(LineSeries::new(s.points.iter().copied(), color.stroke_width(2)))
            .map_err(plot_err)?
            .label(s.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        // Sparse series (sweeps) are measurements at a few points: mark them, so the lines
        // read as interpolation between measurements.
        if s.points.len() <= 32 {
            c.draw_series(s.points.iter().map(|&p| Circle::new(p, 4, color.filled()))).map_err(plot_err)?;
        }
    }
    draw_legend(c, legend, 14)?;
    Ok(())
}

/// An axis tick label: whole numbers without a decimal point, thousands as `k` and
/// millions as `M` (environment steps), otherwise up to four significant digits.
pub fn tick_label(v: f64) -> String {
    let trim = |s: String| if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s };
    let a = v.abs();
    if a >= 1e6 {
        format!("{}M", trim(format!("{:.2}", v / 1e6)))
    } else if a >= 1e4 {
        format!("{}k", trim(format!("{:.1}", v / 1e3)))
    } else if a == 0.0 || a >= 1e-3 {
        trim(format!("{v:.4}"))
    } else {
        format!("{v:.1e}")
    }
}

/// One bar of a stacked bar chart: its label and one value per category (percentages).
pub struct StackedBar {
    /// Label under the bar.
    pub label: String,
    /// The segments, bottom to top, in the chart's category order; `None` where the value
    /// is unknown (the segment is left out, the bar stays short).
    pub parts: Vec<Option<f64>>,
}

/// A group of bars drawn in its own panel, titled.
pub struct BarGroup {
    /// Panel title.
    pub title: String,
    /// Category names of this group's segments (legend), bottom to top.
    pub categories: Vec<String>,
    /// The bars.
    pub bars: Vec<StackedBar>,
}

/// Draws stacked bars of percentages (0–100), one panel per group side by side, into a PNG
/// at `path` (written atomically), each panel with its title and legend above its axes.
pub fn stacked_bars(path: &Path, title: &str, groups: &[BarGroup]) -> Result<()> {
    ensure_font();
    let (w, h) = ((560 * groups.len().max(1)).max(700) as u32, 640u32);
    let tmp = png_temp_path(path)?;
    {
        let root = BitMapBackend::new(&tmp, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let root = root.titled(title, ("sans-serif", 22)).map_err(plot_err)?;
        for (panel, group) in root.split_evenly((1, groups.len().max(1))).iter().zip(groups) {
            let n = group.bars.len().max(1) as i32;
            // Title and legend sit above the axes, so the axes span exactly 0–100 %.
            let (head, body) = panel.split_vertically(64);
            let (hw, _) = head.dim_in_pixel();
            head.draw(&Text::new(
                group.title.clone(),
                (hw as i32 / 2, 8),
                ("sans-serif", 18).into_font().into_text_style(&head).pos(Pos::new(HPos::Center, VPos::Top)),
            ))
            .map_err(plot_err)?;
            let slot = (hw as i32 - 80) / group.categories.len().max(1) as i32;
            for (c, name) in group.categories.iter().enumerate() {
                let x = 60 + c as i32 * slot;
                head.draw(&Rectangle::new([(x, 40), (x + 12, 52)], palette(c).filled())).map_err(plot_err)?;
                head.draw(&Text::new(name.clone(), (x + 17, 39), ("sans-serif", 13))).map_err(plot_err)?;
            }
            let mut chart = ChartBuilder::on(&body)
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(52)
                .build_cartesian_2d((0..n - 1).into_segmented(), 0f64..100f64)
                .map_err(plot_err)?;
            let labels: Vec<&str> = group.bars.iter().map(|b| b.label.as_str()).collect();
            chart
                .configure_mesh()
                .disable_x_mesh()
                .y_desc("% of episodes")
                .y_labels(6)
                .y_label_formatter(&|y| format!("{y:.0}"))
                .x_labels(labels.len())
                .x_label_formatter(&|v| match v {
                    SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
                        labels.get(*i as usize).copied().unwrap_or("").to_string()
                    }
                    SegmentValue::Last => String::new(),
                })
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(plot_err)?;
            let mut base = vec![0.0f64; group.bars.len()];
            for c in 0..group.categories.len() {
                let color = palette(c);
                let mut rects = Vec::new();
                for (i, bar) in group.bars.iter().enumerate() {
                    if let Some(v) = bar.parts.get(c).copied().flatten().filter(|v| *v > 0.0) {
                        let x = i as i32;
                        let (y0, y1) = (base[i], (base[i] + v).min(100.0));
                        let (left, right) = (SegmentValue::Exact(x), SegmentValue::Exact(x + 1));
                        let mut rect = Rectangle::new([(left, y0), (right, y1)], color.filled());
                        rect.set_margin(0, 0, 10, 10);
                        rects.push(rect);
                        base[i] = y1;
                    }
                }
                chart.draw_series(rects).map_err(plot_err)?;
            }
        }
        root.present().map_err(plot_err)?;
    }
    finish_png(&tmp, path)
}

/// Draws the legend of every labeled series in one style (translucent box, thin border).
pub fn draw_legend<'a, 'b: 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, CT>,
    position: SeriesLabelPosition,
    font_size: u32,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font(("sans-serif", font_size))
        .position(position)
        .draw()
        .map_err(plot_err)
}

/// One layer's rows of a spike raster.
pub struct RasterLayer {
    /// Legend label.
    pub name: String,
    /// Neurons (rows).
    pub size: usize,
    /// `(step, neuron)` of every spike.
    pub spikes: Vec<(u32, usize)>,
}

/// Draws a spike raster into a PNG at `path` (written atomically): time steps along x, the
/// layers' neurons stacked along y (first layer at the bottom), one color per layer.
pub fn spike_raster(path: &Path, title: &str, n_steps: u32, layers: &[RasterLayer]) -> Result<()> {
    ensure_font();
    let rows: usize = layers.iter().map(|l| l.size).sum::<usize>().max(1);
    let (w, h) = (1000u32, (240 + rows.min(2000) as u32 / 2).clamp(360, 1400));
    let tmp = png_temp_path(path)?;
    {
        let root = BitMapBackend::new(&tmp, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d(0f64..f64::from(n_steps.max(1)), 0f64..rows as f64)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("time step")
            .y_desc("neuron (layers stacked)")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .label_style(("sans-serif", 14))
            .disable_mesh()
            .draw()
            .map_err(plot_err)?;
        // A mark covers most of its step and its row, leaving a gap to the next.
        let dy = 0.8;
        let mut base = 0usize;
        for (i, layer) in layers.iter().enumerate() {
            let color = palette(i);
            let marks = layer.spikes.iter().map(|&(t, n)| {
                let y = (base + n) as f64;
                Rectangle::new([(f64::from(t), y), (f64::from(t) + 0.9, y + dy)], color.filled())
            });
            chart
                .draw_series(marks)
                .map_err(plot_err)?
                .label(format!("{} ({} neurons)", layer.name, layer.size))
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
            base += layer.size;
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 14)?;
        root.present().map_err(plot_err)?;
    }
    finish_png(&tmp, path)
}

/// One colored set of points of a scatter plot.
pub struct Scatter {
    /// Legend label.
    pub name: String,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
}

/// Draws `y` against `x` for every set into a PNG at `path` (written atomically), with the
/// identity line `y = x` dashed in gray: points on it are exact.
pub fn scatter_identity(path: &Path, title: &str, x_desc: &str, y_desc: &str, sets: &[Scatter]) -> Result<()> {
    ensure_font();
    let all = || sets.iter().flat_map(|s| s.points.iter()).flat_map(|&(x, y)| [x, y]).filter(|v| v.is_finite());
    let (lo, hi) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    let (lo, hi) = if lo < hi { (lo, hi) } else { (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0) };
    let pad = 0.04 * (hi - lo);
    let range = (lo - pad)..(hi + pad);
    let tmp = png_temp_path(path)?;
    {
        let root = BitMapBackend::new(&tmp, (760, 720)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        // A long title shrinks to fit the width (a glyph is about half the font size wide)
        // instead of being cut off at both edges.
        let title_size = (1400.0 / title.chars().count().max(1) as f64).clamp(11.0, 20.0);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", title_size))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d(range.clone(), range.clone())
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            // Ticks computed as sums land a rounding error off zero; print that as 0.
            .x_label_formatter(&|v| tick_label(if v.abs() < 1e-9 * pad { 0.0 } else { *v }))
            .y_label_formatter(&|v| tick_label(if v.abs() < 1e-9 * pad { 0.0 } else { *v }))
            .label_style(("sans-serif", 14))
            .light_line_style(WHITE)
            .draw()
            .map_err(plot_err)?;
        let (a, b) = (range.start, range.end);
        chart
            .draw_series(DashedLineSeries::new([(a, a), (b, b)], 6, 4, RGBColor(120, 120, 120).stroke_width(2)))
            .map_err(plot_err)?
            .label("identity (exact)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RGBColor(120, 120, 120)));
        for (i, set) in sets.iter().enumerate() {
            let color = palette(i);
            chart
                .draw_series(set.points.iter().map(|&(x, y)| Circle::new((x, y), 2, color.mix(0.6).filled())))
                .map_err(plot_err)?
                .label(set.name.clone())
                .legend(move |(x, y)| Circle::new((x + 8, y), 4, color.filled()));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, 14)?;
        root.present().map_err(plot_err)?;
    }
    finish_png(&tmp, path)
}

/// A temporary path next to `path` that still ends in `.png` (plotters picks the encoder from
/// the extension); the drawing goes there and [`finish_png`] renames it into place, so a
/// failed plot never leaves a half-written file.
pub fn png_temp_path(path: &Path) -> Result<std::path::PathBuf> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating directory {}", dir.display()))?;
    }
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(path.with_file_name(format!(".{stem}.{}.tmp.png", std::process::id())))
}

/// Moves a finished temporary plot into place.
pub fn finish_png(tmp: &Path, path: &Path) -> Result<()> {
    std::fs::rename(tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// Converts a plotters error (which is not `Send + Sync`) into an anyhow error.
pub fn plot_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing the plot failed: {e:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spike_raster_writes_a_png() {
        let dir = std::env::temp_dir().join(format!("s2act-raster-{}", std::process::id()));
        let path = dir.join("raster.png");
        let layers = vec![
            RasterLayer { name: "h1".into(), size: 8, spikes: (0..40).map(|t| (t, (t % 8) as usize)).collect() },
            RasterLayer { name: "h2".into(), size: 4, spikes: vec![(3, 1), (9, 2)] },
        ];
        spike_raster(&path, "raster", 40, &layers).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn stacked_bars_write_a_png() {
        let dir = std::env::temp_dir().join(format!("s2act-bars-{}", std::process::id()));
        let path = dir.join("bars.png");
        let group = |t: &str| BarGroup {
            title: t.into(),
            categories: vec!["win".into(), "loss".into()],
            bars: vec![
                StackedBar { label: "a".into(), parts: vec![Some(70.0), Some(30.0)] },
                StackedBar { label: "b".into(), parts: vec![Some(40.0), None] },
            ],
        };
        stacked_bars(&path, "outcomes", &[group("one"), group("two")]).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn line_chart_writes_a_png() {
        let dir = std::env::temp_dir().join(format!("s2act-plot-{}", std::process::id()));
        let path = dir.join("chart.png");
        let series = vec![Series {
            name: "return".into(),
            points: (0..20).map(|i| (f64::from(i), f64::from(i).sqrt())).collect(),
            band: Some((0..20).map(|i| (f64::from(i), f64::from(i).sqrt() - 0.3, f64::from(i).sqrt() + 0.3)).collect()),
        }];
        let chart = LineChart { title: "test", x_label: "steps", y_label: "return", log_x: false };
        line_chart(&path, &chart, &series).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(64.0), "64");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(-12.5), "-12.5");
        assert_eq!(tick_label(50_000.0), "50k");
        assert_eq!(tick_label(1_000_000.0), "1M");
        assert_eq!(tick_label(2_500_000.0), "2.5M");
        assert_eq!(tick_label(4e-5), "4.0e-5");
    }

    #[test]
    fn the_legend_goes_where_the_data_is_not() {
        let rising = Series {
            name: "a".into(),
            points: (0..10).map(|i| (f64::from(i), f64::from(i * i))).collect(),
            band: None,
        };
        let pos = legend_corner(&[rising], (0.0, 9.0, 0.0, 81.0), false);
        assert!(matches!(pos, SeriesLabelPosition::UpperLeft), "{pos:?}");
        let falling = Series {
            name: "b".into(),
            points: (0..10).map(|i| (f64::from(i), f64::from(9 - i))).collect(),
            band: None,
        };
        let pos = legend_corner(&[falling], (0.0, 9.0, 0.0, 9.0), false);
        assert!(matches!(pos, SeriesLabelPosition::UpperRight | SeriesLabelPosition::LowerLeft), "{pos:?}");
    }
}
