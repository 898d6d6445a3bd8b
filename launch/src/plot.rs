//! Learning curves as PNG: recent residual threat per scenario against env steps, from a run's
//! `metrics.csv`.

use anyhow::{bail, Context, Result};
use bodyguard_actor::render::Canvas;
use std::path::Path;

const W: usize = 760;
const H: usize = 440;
const LEFT: f32 = 70.0;
const RIGHT: f32 = 190.0;
const TOP: f32 = 40.0;
const BOTTOM: f32 = 50.0;

// Indices of `crate::figures::palette`.
const BG: u8 = 0;
const INK: u8 = 1;
const GRID: u8 = 2;
const SERIES: [u8; 4] = [3, 4, 5, 6];

/// One named curve.
pub type Series = (String, Vec<f64>);

/// Columns of a metrics file: the x values (env steps) and each `rt_*` series with its name.
pub fn read_metrics(path: &Path) -> Result<(Vec<f64>, Vec<Series>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().context("empty metrics file")?.split(',').collect();
    let xi = header.iter().position(|&h| h == "env_steps").context("no env_steps column")?;
    let series: Vec<(usize, String)> = header
        .iter()
        .enumerate()
        .filter_map(|(i, h)| h.strip_prefix("rt_").map(|n| (i, n.to_string())))
        .collect();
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
    let out = series
        .into_iter()
        .zip(ys)
        .filter(|(_, y)| y.iter().any(|&v| v > 0.0))
        .map(|((_, n), y)| (n, y))
        .collect();
    Ok((x, out))
}

fn fmt_steps(v: f64) -> String {
    if v >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if v >= 1e3 {
        format!("{:.0}K", v / 1e3)
    } else {
        format!("{v:.0}")
    }
}

/// Draw the curves of `metrics` into a PNG at `out`.
pub fn learning_curve(metrics: &Path, out: &Path, title: &str) -> Result<()> {
    let (x, series) = read_metrics(metrics)?;
    if x.len() < 2 || series.is_empty() {
        bail!("not enough data in {} for a learning curve", metrics.display());
    }
    let xmax = x.iter().cloned().fold(1.0, f64::max);
    let ymax = series.iter().flat_map(|(_, y)| y.iter().cloned()).fold(1e-3, f64::max) * 1.1;
    let mut c = Canvas::new(W, H);
    c.px.fill(BG);
    let (pw, ph) = (W as f32 - LEFT - RIGHT, H as f32 - TOP - BOTTOM);
    let to = |xv: f64, yv: f64| -> (f32, f32) {
        (LEFT + pw * (xv / xmax) as f32, TOP + ph * (1.0 - (yv / ymax) as f32))
    };
    for k in 0..=5 {
        let yv = ymax * k as f64 / 5.0;
        let (_, py) = to(0.0, yv);
        c.line((LEFT, py), (LEFT + pw, py), 1, GRID);
        c.text(8, py as i32 - 5, &format!("{yv:.3}"), 2, INK);
        let xv = xmax * k as f64 / 5.0;
        let (px, _) = to(xv, 0.0);
        c.line((px, TOP), (px, TOP + ph), 1, GRID);
        c.text(px as i32 - 12, (TOP + ph) as i32 + 8, &fmt_steps(xv), 2, INK);
    }
    c.line((LEFT, TOP), (LEFT, TOP + ph), 2, INK);
    c.line((LEFT, TOP + ph), (LEFT + pw, TOP + ph), 2, INK);
    c.text(LEFT as i32, 10, title, 2, INK);
    c.text((LEFT + pw / 2.0) as i32 - 40, H as i32 - 18, "ENV STEPS", 2, INK);
    for (k, (name, y)) in series.iter().enumerate() {
        let col = SERIES[k % SERIES.len()];
        for i in 1..x.len() {
            c.line(to(x[i - 1], y[i - 1]), to(x[i], y[i]), 2, col);
        }
        let ly = TOP as i32 + 10 + 22 * k as i32;
        c.rect((LEFT + pw) as i32 + 14, ly, (LEFT + pw) as i32 + 30, ly + 10, col);
        c.text((LEFT + pw) as i32 + 36, ly, name, 2, INK);
    }
    c.text(
        (LEFT + pw) as i32 + 14,
        TOP as i32 + 10 + 22 * series.len() as i32 + 8,
        "RECENT RT",
        2,
        INK,
    );
    crate::figures::save(&c, out)
}
