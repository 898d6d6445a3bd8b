//! The figures of runs, reports and benchmarks as PNG, drawn with `plotters` on an RGB bitmap:
//! a heat map, grouped bars with confidence intervals, and panels of curves (a run's learning
//! curves are such panels, read from its `metrics.csv`). Text uses DejaVu Sans, bundled in
//! `launch/run/assets/` and drawn through `ab_glyph`, so no system font is looked up. Scene frames
//! (the simulator's indexed canvases) are tiled here too.

use anyhow::{anyhow, bail, Context, Result};
use bodyguard_actor::render::Canvas;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontStyle;
use std::path::Path;

/// The family name the bundled font is registered under.
const FONT: &str = "dejavu-sans";
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Categorical colours (matplotlib's tab10, in order): methods, series.
const TAB10: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
const INK: RGBColor = RGBColor(30, 30, 30);
const GRID: RGBColor = RGBColor(225, 225, 225);

/// Colour of category `k` (methods, series); wraps after ten.
pub fn category(k: usize) -> RGBColor {
    TAB10[k % TAB10.len()]
}

/// The sequential ramp of the heat map: `t = 0` light, `t = 1` dark red.
pub fn ramp(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    RGBColor((255.0 - 75.0 * t) as u8, (245.0 - 215.0 * t) as u8, (235.0 - 205.0 * t) as u8)
}

fn font(size: u32) -> TextStyle<'static> {
    static REGISTER: std::sync::Once = std::sync::Once::new();
    REGISTER.call_once(|| {
        // The bytes are a font file compiled into the binary; a failure here is a build defect.
        if plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_err() {
            panic!("the bundled font launch/run/assets/DejaVuSans.ttf is not a valid font");
        }
    });
    (FONT, size as f64).into_font().color(&INK)
}

fn drawing<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing the figure: {e}")
}

/// Draw with `f` on a white `w x h` RGB canvas and write it to `out` as a PNG.
fn render(
    out: &Path,
    (w, h): (u32, u32),
    f: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()>,
) -> Result<()> {
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        f(&root)?;
        root.present().map_err(drawing)?;
    }
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(&buf)?;
    Ok(())
}

/// Scene frames (`bodyguard_actor::render` canvases, all one size) tiled row by row into one
/// PNG with the renderer's palette, 4 px apart.
pub fn tile_frames(out: &Path, rows: &[Vec<Canvas>]) -> Result<()> {
    let cols = rows.iter().map(|r| r.len()).max().unwrap_or(0);
    let first = rows.iter().flatten().next().context("no frames to tile")?;
    let (fw, fh, gap) = (first.w, first.h, 4);
    let mut c = Canvas::new(cols * (fw + gap) - gap, rows.len() * (fh + gap) - gap);
    for (r, row) in rows.iter().enumerate() {
        for (k, f) in row.iter().enumerate() {
            let (x0, y0) = (k * (fw + gap), r * (fh + gap));
            for y in 0..fh.min(f.h) {
                let src = &f.px[y * f.w..y * f.w + fw.min(f.w)];
                let at = (y0 + y) * c.w + x0;
                c.px[at..at + src.len()].copy_from_slice(src);
            }
        }
    }
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), c.w as u32, c.h as u32);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(bodyguard_actor::render::palette());
    enc.write_header()?.write_image_data(&c.px)?;
    Ok(())
}

/// Where a heat map's cells lie: the left and top margins, a cell's size, the canvas size.
struct HeatLayout {
    left: i32,
    top: i32,
    cell: (i32, i32),
    size: (u32, u32),
}

impl HeatLayout {
    fn new(rows: &[String], cols: usize) -> Self {
        // DejaVu Sans at 18 px averages under 11 px a character.
        let left = rows.iter().map(|r| r.chars().count() as i32 * 11).max().unwrap_or(0) + 30;
        let (top, cell) = (90, (150, 60));
        let w = left + cell.0 * cols as i32 + 30;
        let h = top + cell.1 * rows.len() as i32 + 50;
        Self { left, top, cell, size: (w as u32, h as u32) }
    }

    /// The pixel rectangle of cell (`i`, `j`).
    fn cell(&self, i: usize, j: usize) -> [(i32, i32); 2] {
        let (x, y) = (self.left + self.cell.0 * j as i32, self.top + self.cell.1 * i as i32);
        [(x + 1, y + 1), (x + self.cell.0 - 1, y + self.cell.1 - 1)]
    }
}

/// A heat map of `values[row][col]` with each cell's number written in it; lower is lighter.
pub fn heatmap(
    out: &Path,
    title: &str,
    rows: &[String],
    cols: &[String],
    values: &[Vec<f64>],
) -> Result<()> {
    let l = HeatLayout::new(rows, cols.len());
    let finite = values.iter().flatten().filter(|v| v.is_finite());
    let (lo, hi) =
        finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    fn centred(s: TextStyle<'_>) -> TextStyle<'_> {
        s.pos(Pos::new(HPos::Center, VPos::Center))
    }
    render(out, l.size, |root| {
        root.draw_text(title, &font(20), (20, 14)).map_err(drawing)?;
        root.draw_text("evaluated on", &font(16), (l.left, l.top - 56)).map_err(drawing)?;
        for (j, name) in cols.iter().enumerate() {
            let x = l.left + l.cell.0 * j as i32 + l.cell.0 / 2;
            root.draw(&Text::new(name.as_str(), (x, l.top - 18), centred(font(16))))
                .map_err(drawing)?;
        }
        for (i, name) in rows.iter().enumerate() {
            let y = l.top + l.cell.1 * i as i32 + l.cell.1 / 2;
            let style = font(16).pos(Pos::new(HPos::Left, VPos::Center));
            root.draw(&Text::new(name.as_str(), (12, y), style)).map_err(drawing)?;
            for (j, &v) in values[i].iter().enumerate().take(cols.len()) {
                let t = if hi > lo { ((v - lo) / (hi - lo)).clamp(0.0, 1.0) } else { 0.0 };
                let rect = l.cell(i, j);
                root.draw(&Rectangle::new(rect, ramp(t).filled())).map_err(drawing)?;
                let ink = if t > 0.6 { WHITE } else { INK };
                let centre = ((rect[0].0 + rect[1].0) / 2, (rect[0].1 + rect[1].1) / 2);
                let label = if v.is_finite() { format!("{v:.4}") } else { "-".into() };
                root.draw(&Text::new(label, centre, centred(font(22).color(&ink))))
                    .map_err(drawing)?;
            }
        }
        let foot = "rows: trained on; darker = higher residual threat (worse)";
        root.draw_text(foot, &font(15), (12, l.size.1 as i32 - 32)).map_err(drawing)?;
        Ok(())
    })
}

/// Env-step counts as axis labels: 0, 500K, 1.5M.
pub fn fmt_steps(v: f64) -> String {
    match v.abs() {
        a if a >= 1e6 => format!("{:.1}M", v / 1e6),
        a if a >= 1e3 => format!("{:.0}K", v / 1e3),
        _ => format!("{v:.0}"),
    }
}

/// The y range of a set of values: from 0 (or below, when values are negative) to 10% above
/// the largest, never empty.
fn y_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((0.0f64, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    let hi = if hi.is_finite() { hi.max(0.0) } else { 1.0 };
    let span = (hi - lo).max(1e-3);
    (if lo < 0.0 { lo - 0.1 * span } else { 0.0 }, hi + 0.1 * span)
}

/// Grouped bars: for each group (scenario) one bar per method, with a 95% CI whisker.
/// `values[method][group] = (mean, half-width)`; NaN means are not drawn, infinite CIs have no
/// whisker.
pub fn grouped_bars(
    out: &Path,
    title: &str,
    y_label: &str,
    groups: &[String],
    methods: &[String],
    values: &[Vec<(f64, f64)>],
) -> Result<()> {
    let tops = values.iter().flatten().map(|&(m, ci)| if ci.is_finite() { m + ci } else { m });
    let (_, ymax) = y_range(tops);
    let n = groups.len().max(1) as f64;
    let bw = 0.8 / methods.len().max(1) as f64;
    render(out, (1000, 540), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, font(20))
            .margin(12)
            .margin_right(20)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..n, 0.0..ymax)
            .map_err(drawing)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc(y_label)
            .max_light_lines(1)
            .light_line_style(GRID)
            .label_style(font(15))
            .axis_desc_style(font(16))
            .draw()
            .map_err(drawing)?;
        for (m, (name, row)) in methods.iter().zip(values).enumerate() {
            if !row.iter().any(|(mean, _)| mean.is_finite()) {
                continue; // nothing measured: no legend entry for it either
            }
            let colour = category(m);
            let bars = row.iter().enumerate().filter(|(_, (mean, _))| mean.is_finite()).map(
                |(g, &(mean, _))| {
                    let x = g as f64 + 0.1 + bw * m as f64;
                    Rectangle::new([(x + 0.01, mean), (x + bw - 0.01, 0.0)], colour.filled())
                },
            );
            chart.draw_series(bars).map_err(drawing)?.label(name.as_str()).legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 16, y + 6)], colour.filled())
            });
            // A whisker: the CI as a vertical line with caps a quarter of the bar wide.
            let cap = bw / 4.0;
            let whiskers = row
                .iter()
                .enumerate()
                .filter(|(_, (mean, ci))| mean.is_finite() && ci.is_finite())
                .flat_map(|(g, &(mean, ci))| {
                    let x = g as f64 + 0.1 + bw * (m as f64 + 0.5);
                    let (lo, hi) = ((mean - ci).max(0.0), mean + ci);
                    [
                        vec![(x, lo), (x, hi)],
                        vec![(x - cap, lo), (x + cap, lo)],
                        vec![(x - cap, hi), (x + cap, hi)],
                    ]
                })
                .map(|points| PathElement::new(points, INK.stroke_width(2)));
            chart.draw_series(whiskers).map_err(drawing)?;
        }
        for (g, name) in groups.iter().enumerate() {
            let (x, y) = chart.backend_coord(&(g as f64 + 0.5, 0.0));
            let style = font(15).pos(Pos::new(HPos::Center, VPos::Top));
            root.draw(&Text::new(name.as_str(), (x, y + 10), style)).map_err(drawing)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(GRID)
            .label_font(font(15))
            .draw()
            .map_err(drawing)?;
        Ok(())
    })
}

/// One curve of a panel.
pub struct Curve {
    /// Legend label.
    pub label: String,
    /// Legend index (colour).
    pub colour: usize,
    /// x values.
    pub x: Vec<f64>,
    /// y values.
    pub y: Vec<f64>,
}

/// One panel: curves and horizontal reference lines (label, colour, y).
pub struct Panel {
    /// Title above the panel.
    pub title: String,
    /// The y axis's title.
    pub y_label: String,
    /// The curves.
    pub curves: Vec<Curve>,
    /// Dashed reference levels.
    pub levels: Vec<(String, usize, f64)>,
}

/// Every (colour, label) of `ps`'s curves and levels, first label of each colour, in order.
fn legend(ps: &[Panel]) -> Vec<(usize, String)> {
    let mut legend: Vec<(usize, String)> = Vec::new();
    let entries = ps.iter().flat_map(|p| {
        let curves = p.curves.iter().map(|c| (c.colour, &c.label));
        curves.chain(p.levels.iter().map(|(l, c, _)| (*c, l)))
    });
    for (colour, label) in entries {
        if !legend.iter().any(|(c, _)| *c == colour) {
            legend.push((colour, label.clone()));
        }
    }
    legend
}

/// Panels in a grid of `cols` columns under a title, one shared legend (labels by colour)
/// below. The x axis counts env steps when `x_label` says so (labels 500K, 1.5M).
pub fn panels(out: &Path, title: &str, x_label: &str, ps: &[Panel], cols: usize) -> Result<()> {
    let cols = cols.max(1);
    let rows = ps.len().div_ceil(cols).max(1);
    let legend = legend(ps);
    let (cell_w, cell_h) = (520u32, 330u32);
    let legend_h = 16 + 24 * legend.len().div_ceil(3) as u32;
    let (w, h) = (cell_w * cols as u32, 44 + cell_h * rows as u32 + legend_h);
    let steps = x_label.to_lowercase().contains("env steps");
    render(out, (w, h), |root| {
        root.draw_text(title, &font(20), (20, 12)).map_err(drawing)?;
        let (upper, foot) = root.split_vertically(44 + cell_h * rows as u32);
        let grid = upper.margin(44, 0, 0, 0);
        for (p, area) in ps.iter().zip(grid.split_evenly((rows, cols))) {
            draw_panel(&area, p, x_label, steps)?;
        }
        for (k, (colour, label)) in legend.iter().enumerate() {
            let x = 20 + (w as i32 / 3) * (k % 3) as i32;
            let y = 8 + 24 * (k / 3) as i32;
            let c = category(*colour);
            foot.draw(&Rectangle::new([(x, y), (x + 18, y + 12)], c.filled())).map_err(drawing)?;
            foot.draw_text(label, &font(15), (x + 26, y - 2)).map_err(drawing)?;
        }
        Ok(())
    })
}

fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    p: &Panel,
    x_label: &str,
    steps: bool,
) -> Result<()> {
    let xs = p.curves.iter().flat_map(|c| c.x.iter().copied()).filter(|v| v.is_finite());
    let xmax = xs.fold(0.0f64, f64::max).max(1.0);
    let ys = p.curves.iter().flat_map(|c| c.y.iter().copied());
    let (ymin, ymax) = y_range(ys.chain(p.levels.iter().map(|l| l.2)));
    let mut chart = ChartBuilder::on(area)
        .caption(p.title.as_str(), font(17))
        .margin(10)
        .margin_right(24)
        .x_label_area_size(44)
        .y_label_area_size(76)
        .build_cartesian_2d(0.0..xmax, ymin..ymax)
        .map_err(drawing)?;
    let fmt = |v: &f64| fmt_steps(*v);
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(6)
        .y_labels(6)
        .x_desc(x_label)
        .y_desc(p.y_label.as_str())
        .max_light_lines(1)
        .light_line_style(GRID)
        .label_style(font(14))
        .axis_desc_style(font(15));
    if steps {
        mesh.x_label_formatter(&fmt);
    }
    mesh.draw().map_err(drawing)?;
    for (_, colour, y) in &p.levels {
        let style = category(*colour).stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new([(0.0, *y), (xmax, *y)], 8, 6, style))
            .map_err(drawing)?;
    }
    for c in &p.curves {
        let points = c.x.iter().copied().zip(c.y.iter().copied());
        let finite: Vec<(f64, f64)> =
            points.filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
        chart
            .draw_series(LineSeries::new(
                thin(&finite, MAX_POINTS),
                category(c.colour).stroke_width(2),
            ))
            .map_err(drawing)?;
    }
    Ok(())
}

/// Points a curve is drawn with: about two per pixel of a panel's width. A 60-minute run's
/// metrics have ~1800 rows; drawn as they are, their 2 px segments are shorter than a pixel
/// and the line breaks up into dots.
const MAX_POINTS: usize = 400;

/// `points` averaged in consecutive groups (x and y alike) down to at most `max` points.
fn thin(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max {
        return points.to_vec();
    }
    let group = points.len().div_ceil(max);
    points
        .chunks(group)
        .map(|c| {
            let n = c.len() as f64;
            let (sx, sy) = c.iter().fold((0.0, 0.0), |(a, b), &(x, y)| (a + x, b + y));
            (sx / n, sy / n)
        })
        .collect()
}

/// One named column of a metrics file.
pub type Series = (String, Vec<f64>);

/// Columns of a metrics file: the x values (env steps) and each `rt_*` series with its name
/// (scenarios with no finished episode, all zeros, left out).
pub fn read_metrics(path: &Path) -> Result<(Vec<f64>, Vec<Series>)> {
    let (x, series) = read_columns(path, |h| h.strip_prefix("rt_").map(String::from))?;
    Ok((x, series.into_iter().filter(|(_, y)| y.iter().any(|&v| v > 0.0)).collect()))
}

/// The x values (env steps) and every column `pick` names (its series name), in file order.
/// Rows with a different number of cells than the header (a torn last line) are skipped.
pub fn read_columns(
    path: &Path,
    pick: impl Fn(&str) -> Option<String>,
) -> Result<(Vec<f64>, Vec<Series>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().context("empty metrics file")?.split(',').collect();
    let xi = header.iter().position(|&h| h == "env_steps").context("no env_steps column")?;
    let series: Vec<(usize, String)> =
        header.iter().enumerate().filter_map(|(i, h)| pick(h).map(|n| (i, n))).collect();
    let mut x = Vec::new();
    let mut ys: Vec<Vec<f64>> = vec![Vec::new(); series.len()];
    for l in lines {
        let cells: Vec<&str> = l.split(',').collect();
        if cells.len() != header.len() {
            continue;
        }
        x.push(cells[xi].parse().unwrap_or(0.0));
        for (k, (i, _)) in series.iter().enumerate() {
            ys[k].push(cells[*i].parse().unwrap_or(0.0));
        }
    }
    Ok((x, series.into_iter().zip(ys).map(|((_, n), y)| (n, y)).collect()))
}

/// Draw a run's training curves from `metrics` into a PNG at `out`: recent RT, ring
/// occupancy and cover per scenario, and the learner's critic loss, mean Q and policy
/// entropies, one panel each (two columns, three rows). Scenarios keep one colour across
/// panels; the learner's quantities have colours of their own.
pub fn learning_curve(metrics: &Path, out: &Path, title: &str) -> Result<()> {
    let (x, rt) = read_metrics(metrics)?;
    if x.len() < 2 || rt.is_empty() {
        bail!("not enough data in {} for a learning curve", metrics.display());
    }
    let trained: Vec<String> = rt.iter().map(|(n, _)| n.clone()).collect();
    let curves = |series: Vec<Series>, colour: &dyn Fn(&str) -> usize| -> Vec<Curve> {
        series
            .into_iter()
            .map(|(label, y)| Curve { colour: colour(&label), label, x: x.clone(), y })
            .collect()
    };
    let scenario = |n: &str| trained.iter().position(|t| t == n).unwrap_or(0);
    let per_scenario = |prefix: &str| -> Result<Vec<Curve>> {
        let p = format!("{prefix}_");
        let (_, s) = read_columns(metrics, |h| {
            h.strip_prefix(p.as_str()).filter(|n| trained.iter().any(|t| t == n)).map(String::from)
        })?;
        Ok(curves(s, &scenario))
    };
    const LEARNER: [&str; 4] = ["critic_loss", "q_mean", "entropy_move", "entropy_msg"];
    let learner = |cols: &[&str]| -> Result<Vec<Curve>> {
        let (_, s) = read_columns(metrics, |h| cols.contains(&h).then(|| h.replace('_', " ")))?;
        let colour =
            |n: &str| 4 + LEARNER.iter().position(|c| c.replace('_', " ") == n).unwrap_or(0);
        Ok(curves(s, &colour))
    };
    let panel = |title: &str, y_label: &str, curves: Vec<Curve>| Panel {
        title: title.into(),
        y_label: y_label.into(),
        curves,
        levels: Vec::new(),
    };
    let ps = [
        panel("Recent residual threat", "avg RT", curves(rt.clone(), &scenario)),
        panel("Ring occupancy", "share of guard-steps", per_scenario("ring")?),
        panel("Cover (1 - RT/TT)", "cover", per_scenario("cover")?),
        panel("Critic loss", "loss", learner(&["critic_loss"])?),
        panel("Mean Q", "Q", learner(&["q_mean"])?),
        panel("Policy entropy", "nats", learner(&["entropy_move", "entropy_msg"])?),
    ];
    panels(out, title, "env steps", &ps, 2)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Width, height and RGB pixels of a PNG.
    fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
        let d = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut r = d.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    fn has(px: &[u8], c: RGBColor) -> bool {
        px.chunks_exact(3).any(|p| p == [c.0, c.1, c.2])
    }

    #[test]
    fn heatmap_darkens_the_worst_cell_and_writes_text() {
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        let out = dir.join("h.png");
        let names: Vec<String> = vec!["A".into(), "B".into()];
        heatmap(&out, "Title", &names, &names, &[vec![0.01, 0.5], vec![0.2, 0.02]]).unwrap();
        let (w, h, px) = decode(&out);
        let l = HeatLayout::new(&names, 2);
        assert_eq!((w, h), l.size);
        let at = |(x, y): (i32, i32)| {
            let i = (y as usize * w as usize + x as usize) * 3;
            [px[i], px[i + 1], px[i + 2]]
        };
        let corner = |i, j| {
            let [(x, y), _] = l.cell(i, j);
            (x + 3, y + 3)
        };
        // The 0.5 cell (row 0, col 1) is the ramp's darkest, the 0.01 cell its lightest.
        let (dark, light) = (ramp(1.0), ramp(0.0));
        assert_eq!(at(corner(0, 1)), [dark.0, dark.1, dark.2]);
        assert_eq!(at(corner(0, 0)), [light.0, light.1, light.2]);
        // The title is drawn: dark, antialiased pixels in its band.
        let band = &px[(14 * w as usize * 3)..(34 * w as usize * 3)];
        assert!(band.chunks_exact(3).any(|p| p[0] < 100 && p[1] < 100 && p[2] < 100));
    }

    #[test]
    fn bars_and_panels_draw_every_series() {
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        let g: Vec<String> = vec!["S1".into(), "S2".into()];
        let m: Vec<String> = vec!["M1".into(), "M2".into(), "M3".into()];
        let v = vec![vec![(0.1, 0.01), (0.2, f64::INFINITY)]; 3];
        grouped_bars(&dir.join("b.png"), "T", "avg RT", &g, &m, &v).unwrap();
        let (w, h, px) = decode(&dir.join("b.png"));
        assert_eq!((w, h), (1000, 540));
        assert!((0..3).all(|k| has(&px, category(k))), "every method's colour is drawn");
        let p = Panel {
            title: "P".into(),
            y_label: "Q".into(),
            curves: vec![Curve {
                label: "C".into(),
                colour: 0,
                x: vec![0.0, 1e5, 2e5],
                y: vec![-3.0, -2.0, -1.0],
            }],
            levels: vec![("QLB".into(), 1, 0.05)],
        };
        panels(&dir.join("p.png"), "T", "env steps", &[p], 2).unwrap();
        let (_, _, px) = decode(&dir.join("p.png"));
        assert!(has(&px, category(0)) && has(&px, category(1)), "negative curve and level");
    }

    #[test]
    fn long_curves_are_thinned_by_averaging_short_ones_kept() {
        let pts: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, (i % 2) as f64)).collect();
        assert_eq!(thin(&pts, 10), pts);
        assert_eq!(thin(&pts, 5), vec![(0.5, 0.5), (2.5, 0.5), (4.5, 0.5), (6.5, 0.5), (8.5, 0.5)]);
        assert_eq!(thin(&pts, 4).len(), 4, "groups of 3: 3 + 3 + 3 + 1");
    }

    #[test]
    fn ranges_and_step_labels() {
        assert_eq!(y_range([0.1, 0.2].into_iter()), (0.0, 0.2 + 0.1 * 0.2));
        let (lo, hi) = y_range([-2.0, -1.0].into_iter());
        assert!(lo < -2.0 && hi > 0.0 - 1e-12, "negative values fit: {lo}..{hi}");
        assert_eq!(y_range(std::iter::empty()), (0.0, 1.1));
        assert_eq!(fmt_steps(0.0), "0");
        assert_eq!(fmt_steps(500_000.0), "500K");
        assert_eq!(fmt_steps(1_500_000.0), "1.5M");
    }

    #[test]
    fn columns_are_picked_by_name_and_torn_rows_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        let m = dir.join("metrics.csv");
        std::fs::write(
            &m,
            "wall_s,env_steps,q_mean,rt_street,rt_shopping-mall,ring_street\n\
             1,100,-1.5,0.2,0,0.5\n2,200,-2.5,0.1,0,0.7\n3,300,-3\n",
        )
        .unwrap();
        let (x, s) = read_columns(&m, |h| (h == "q_mean").then(|| h.to_string())).unwrap();
        assert_eq!(x, vec![100.0, 200.0]);
        assert_eq!(s, vec![("q_mean".to_string(), vec![-1.5, -2.5])]);
        // Scenarios without episodes (all zero) are not curves.
        let (_, rt) = read_metrics(&m).unwrap();
        assert_eq!(rt, vec![("street".to_string(), vec![0.2, 0.1])]);
        let png = dir.join("curve.png");
        learning_curve(&m, &png, "Test").unwrap();
        let (_, _, px) = decode(&png);
        assert!(has(&px, category(0)), "the street curve");
        assert!(has(&px, category(5)), "the mean-Q curve");
    }
}
