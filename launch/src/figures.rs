//! The experiment report's figures as PNG, drawn on the simulator's indexed canvas (no plotting
//! dependency): a heat map, grouped bars with confidence intervals, and panels of curves.

use anyhow::{Context, Result};
use bodyguard_actor::render::Canvas;
use std::path::Path;

const BG: u8 = 0;
const INK: u8 = 1;
const GRID: u8 = 2;
/// First of the categorical colours (tab10 order).
const CAT: u8 = 3;
const N_CAT: u8 = 8;
/// First of the sequential ramp (low = light, high = dark red).
const RAMP: u8 = 32;
const RAMP_LEN: u8 = 64;

/// The palette every chart PNG uses (indices 0..=10 fixed colours, then the ramp).
pub fn palette() -> Vec<u8> {
    let mut p = vec![0u8; 256 * 3];
    let fixed: [[u8; 3]; 11] = [
        [255, 255, 255],
        [30, 30, 30],
        [225, 225, 225],
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [127, 127, 127],
        [188, 189, 34],
    ];
    for (i, c) in fixed.iter().enumerate() {
        p[i * 3..i * 3 + 3].copy_from_slice(c);
    }
    for k in 0..RAMP_LEN {
        let t = k as f32 / (RAMP_LEN - 1) as f32;
        let c = [(255.0 - 75.0 * t) as u8, (245.0 - 215.0 * t) as u8, (235.0 - 205.0 * t) as u8];
        let i = (RAMP + k) as usize;
        p[i * 3..i * 3 + 3].copy_from_slice(&c);
    }
    p
}

/// Colour of category `k` (methods, series).
pub fn category(k: usize) -> u8 {
    CAT + (k as u8 % N_CAT)
}

/// Write `c` as an indexed PNG with [`palette`].
pub fn save(c: &Canvas, out: &Path) -> Result<()> {
    let f = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), c.w as u32, c.h as u32);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(palette());
    let mut w = enc.write_header()?;
    w.write_image_data(&c.px)?;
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

/// An axis label: fewer decimals for larger values, so labels fit the margin.
fn tick(v: f64) -> String {
    match v.abs() {
        a if a >= 100.0 => format!("{v:.0}"),
        a if a >= 1.0 => format!("{v:.2}"),
        _ => format!("{v:.3}"),
    }
}

fn text_w(s: &str, scale: i32) -> i32 {
    s.chars().count() as i32 * 4 * scale
}

/// A heat map of `values[row][col]` with each cell's number written in it; lower is lighter.
pub fn heatmap(
    out: &Path,
    title: &str,
    rows: &[String],
    cols: &[String],
    values: &[Vec<f64>],
) -> Result<()> {
    let (cell_w, cell_h) = (150i32, 60i32);
    let left = rows.iter().map(|r| text_w(r, 2)).max().unwrap_or(0) + 30;
    let top = 80i32;
    let w = left + cell_w * cols.len() as i32 + 30;
    let h = top + cell_h * rows.len() as i32 + 60;
    let mut c = Canvas::new(w as usize, h as usize);
    let finite = values.iter().flatten().filter(|v| v.is_finite());
    let (lo, hi) =
        finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    c.text(20, 12, title, 2, INK);
    for (j, name) in cols.iter().enumerate() {
        let x = left + cell_w * j as i32 + (cell_w - text_w(name, 2)) / 2;
        c.text(x, top - 22, name, 2, INK);
    }
    c.text(left, top - 46, "EVALUATED ON", 2, INK);
    for (i, name) in rows.iter().enumerate() {
        let y = top + cell_h * i as i32;
        c.text(12, y + cell_h / 2 - 5, name, 2, INK);
        for (j, &v) in values[i].iter().enumerate().take(cols.len()) {
            let t = if hi > lo { ((v - lo) / (hi - lo)).clamp(0.0, 1.0) } else { 0.0 };
            let col = RAMP + (t * (RAMP_LEN - 1) as f64).round() as u8;
            let x = left + cell_w * j as i32;
            c.rect(x + 1, y + 1, x + cell_w - 1, y + cell_h - 1, col);
            let label = format!("{v:.4}");
            let ink = if t > 0.6 { BG } else { INK };
            c.text(x + (cell_w - text_w(&label, 3)) / 2, y + cell_h / 2 - 7, &label, 3, ink);
        }
    }
    c.text(12, h - 30, "ROWS: TRAINED ON. DARKER = HIGHER RESIDUAL THREAT (WORSE)", 2, INK);
    save(&c, out)
}

/// Grouped bars: for each group (scenario) one bar per method, with a 95% CI whisker.
/// `values[method][group] = (mean, half-width)`.
pub fn grouped_bars(
    out: &Path,
    title: &str,
    groups: &[String],
    methods: &[String],
    values: &[Vec<(f64, f64)>],
) -> Result<()> {
    let (w, h) = (1000i32, 520i32);
    let (left, right, top, bottom) = (80i32, 200i32, 50i32, 60i32);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let mut c = Canvas::new(w as usize, h as usize);
    let ymax = values
        .iter()
        .flatten()
        .map(|&(m, ci)| if ci.is_finite() { m + ci } else { m })
        .filter(|v| v.is_finite())
        .fold(1e-3, f64::max)
        * 1.1;
    let y_of = |v: f64| top + ph - (ph as f64 * (v / ymax).clamp(0.0, 1.0)) as i32;
    for k in 0..=5 {
        let v = ymax * k as f64 / 5.0;
        let y = y_of(v);
        c.line((left as f32, y as f32), ((left + pw) as f32, y as f32), 1, GRID);
        c.text(8, y - 5, &tick(v), 2, INK);
    }
    let gw = pw / groups.len().max(1) as i32;
    let bw = (gw - 30) / methods.len().max(1) as i32;
    for (g, name) in groups.iter().enumerate() {
        let gx = left + gw * g as i32 + 15;
        for (m, row) in values.iter().enumerate() {
            let (mean, ci) = row[g];
            if !mean.is_finite() {
                continue;
            }
            let x = gx + bw * m as i32;
            c.rect(x + 2, y_of(mean), x + bw - 2, top + ph, category(m));
            if ci.is_finite() {
                let xm = (x + bw / 2) as f32;
                let (y0, y1) = (y_of(mean - ci) as f32, y_of(mean + ci) as f32);
                c.line((xm, y0), (xm, y1), 2, INK);
                c.line((xm - 5.0, y0), (xm + 5.0, y0), 2, INK);
                c.line((xm - 5.0, y1), (xm + 5.0, y1), 2, INK);
            }
        }
        c.text(gx + (gw - 30 - text_w(name, 2)) / 2, top + ph + 12, name, 2, INK);
    }
    c.line((left as f32, top as f32), (left as f32, (top + ph) as f32), 2, INK);
    c.line((left as f32, (top + ph) as f32), ((left + pw) as f32, (top + ph) as f32), 2, INK);
    c.text(left, 16, title, 2, INK);
    for (m, name) in methods.iter().enumerate() {
        let y = top + 10 + 22 * m as i32;
        c.rect(left + pw + 14, y, left + pw + 30, y + 10, category(m));
        c.text(left + pw + 36, y, name, 2, INK);
    }
    c.text(left + pw + 14, top + 22 * methods.len() as i32 + 20, "BARS: MEAN", 2, INK);
    c.text(left + pw + 14, top + 22 * methods.len() as i32 + 40, "WHISKERS: 95% CI", 2, INK);
    save(&c, out)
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
    /// The curves.
    pub curves: Vec<Curve>,
    /// Dashed reference levels.
    pub levels: Vec<(String, usize, f64)>,
}

fn fmt_x(v: f64) -> String {
    if v >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if v >= 1e3 {
        format!("{:.0}K", v / 1e3)
    } else {
        format!("{v:.0}")
    }
}

/// Panels in a grid of `cols` columns, one shared legend (labels by colour) below.
pub fn panels(out: &Path, title: &str, x_label: &str, ps: &[Panel], cols: usize) -> Result<()> {
    let (pw, ph) = (420i32, 260i32);
    let (pad_l, pad_t, pad_r, pad_b) = (70i32, 40i32, 20i32, 50i32);
    let cols = cols.max(1);
    let rows = ps.len().div_ceil(cols) as i32;
    let mut legend: Vec<(usize, String)> = Vec::new();
    for p in ps {
        for cv in &p.curves {
            if !legend.iter().any(|(c, _)| *c == cv.colour) {
                legend.push((cv.colour, cv.label.clone()));
            }
        }
        for (l, colour, _) in &p.levels {
            if !legend.iter().any(|(c, _)| c == colour) {
                legend.push((*colour, l.clone()));
            }
        }
    }
    let cell_w = pad_l + pw + pad_r;
    let cell_h = pad_t + ph + pad_b;
    let w = cell_w * cols as i32;
    let h = 40 + cell_h * rows + 30 + 22 * legend.len().div_ceil(3) as i32;
    let mut c = Canvas::new(w as usize, h as usize);
    c.text(20, 12, title, 2, INK);
    for (n, p) in ps.iter().enumerate() {
        let ox = cell_w * (n % cols) as i32 + pad_l;
        let oy = 40 + cell_h * (n / cols) as i32 + pad_t;
        let xmax = p.curves.iter().flat_map(|cv| cv.x.iter().cloned()).fold(1.0, f64::max);
        let ymax = p
            .curves
            .iter()
            .flat_map(|cv| cv.y.iter().cloned())
            .chain(p.levels.iter().map(|l| l.2))
            .filter(|v| v.is_finite())
            .fold(1e-3, f64::max)
            * 1.1;
        let to = |x: f64, y: f64| -> (f32, f32) {
            (
                ox as f32 + pw as f32 * (x / xmax) as f32,
                oy as f32 + ph as f32 * (1.0 - (y / ymax).clamp(0.0, 1.0) as f32),
            )
        };
        for k in 0..=4 {
            let yv = ymax * k as f64 / 4.0;
            let (_, py) = to(0.0, yv);
            c.line((ox as f32, py), ((ox + pw) as f32, py), 1, GRID);
            c.text(ox - 62, py as i32 - 5, &tick(yv), 2, INK);
            let xv = xmax * k as f64 / 4.0;
            let (px, _) = to(xv, 0.0);
            c.text(px as i32 - 12, oy + ph + 8, &fmt_x(xv), 2, INK);
        }
        c.line((ox as f32, oy as f32), (ox as f32, (oy + ph) as f32), 2, INK);
        c.line((ox as f32, (oy + ph) as f32), ((ox + pw) as f32, (oy + ph) as f32), 2, INK);
        c.text(ox, oy - 22, &p.title, 2, INK);
        c.text(ox + pw / 2 - text_w(x_label, 2) / 2, oy + ph + 28, x_label, 2, INK);
        for (_, colour, y) in &p.levels {
            let (_, py) = to(0.0, *y);
            let mut x = ox;
            while x < ox + pw {
                c.line((x as f32, py), ((x + 8).min(ox + pw) as f32, py), 2, category(*colour));
                x += 14;
            }
        }
        for cv in &p.curves {
            for i in 1..cv.x.len().min(cv.y.len()) {
                c.line(to(cv.x[i - 1], cv.y[i - 1]), to(cv.x[i], cv.y[i]), 2, category(cv.colour));
            }
        }
    }
    let ly = 40 + cell_h * rows + 10;
    for (k, (colour, label)) in legend.iter().enumerate() {
        let x = 20 + (w / 3) * (k % 3) as i32;
        let y = ly + 22 * (k / 3) as i32;
        c.rect(x, y, x + 16, y + 10, category(*colour));
        c.text(x + 22, y, label, 2, INK);
    }
    save(&c, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
        let d = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut r = d.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    #[test]
    fn heatmap_darkens_the_worst_cell() {
        let dir = std::env::temp_dir().join(format!("bg-fig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("h.png");
        let names: Vec<String> = vec!["A".into(), "B".into()];
        heatmap(&out, "T", &names, &names, &[vec![0.01, 0.5], vec![0.2, 0.02]]).unwrap();
        let (w, _, px) = decode(&out);
        // Indexed PNG: one byte per pixel is the palette index; the darkest ramp entry is used
        // by the 0.5 cell (row 0, col 1) and the lightest by the 0.01 cell.
        let left = 2 * 4 * 2 + 30;
        let at = |x: i32, y: i32| px[(y * w as i32 + x) as usize];
        assert_eq!(at(left + 150 + 5, 80 + 5), RAMP + RAMP_LEN - 1);
        assert_eq!(at(left + 5, 80 + 5), RAMP);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bars_and_panels_write_pngs() {
        let dir = std::env::temp_dir().join(format!("bg-fig2-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let g: Vec<String> = vec!["S1".into(), "S2".into()];
        let m: Vec<String> = vec!["M1".into(), "M2".into(), "M3".into()];
        let v = vec![vec![(0.1, 0.01), (0.2, f64::INFINITY)]; 3];
        grouped_bars(&dir.join("b.png"), "T", &g, &m, &v).unwrap();
        let p = Panel {
            title: "P".into(),
            curves: vec![Curve {
                label: "C".into(),
                colour: 0,
                x: vec![0.0, 1.0, 2.0],
                y: vec![0.3, 0.2, 0.1],
            }],
            levels: vec![("QLB".into(), 1, 0.05)],
        };
        panels(&dir.join("p.png"), "T", "X", &[p], 2).unwrap();
        let (w, h, px) = decode(&dir.join("b.png"));
        assert_eq!((w, h), (1000, 520));
        assert!(px.contains(&category(2)), "every method's colour is drawn");
        let (_, _, px) = decode(&dir.join("p.png"));
        assert!(px.contains(&category(0)) && px.contains(&category(1)));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
