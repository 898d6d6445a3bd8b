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

fn fmt_steps(v: f64) -> String {
    if v >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if v >= 1e3 {
        format!("{:.0}K", v / 1e3)
    } else {
        format!("{v:.0}")
    }
}

/// One panel of curves with its own y range, in the box at (`x0`, `y0`) of size `W x H`.
fn panel(c: &mut Canvas, x0: f32, y0: f32, x: &[f64], series: &[Series], title: &str) {
    let xmax = x.iter().cloned().fold(1.0, f64::max);
    let lo = series.iter().flat_map(|(_, y)| y.iter().cloned()).fold(0.0, f64::min);
    let hi = series.iter().flat_map(|(_, y)| y.iter().cloned()).fold(1e-3, f64::max);
    let (ymin, ymax) = (lo * 1.1, hi * 1.1);
    let (pw, ph) = (W as f32 - LEFT - RIGHT, H as f32 - TOP - BOTTOM);
    let (left, top) = (x0 + LEFT, y0 + TOP);
    let to = |xv: f64, yv: f64| -> (f32, f32) {
        (left + pw * (xv / xmax) as f32, top + ph * (1.0 - ((yv - ymin) / (ymax - ymin)) as f32))
    };
    for k in 0..=5 {
        let yv = ymin + (ymax - ymin) * k as f64 / 5.0;
        let (_, py) = to(0.0, yv);
        c.line((left, py), (left + pw, py), 1, GRID);
        let label = if ymax - ymin >= 10.0 { format!("{yv:.0}") } else { format!("{yv:.3}") };
        c.text(x0 as i32 + 8, py as i32 - 5, &label, 2, INK);
        let xv = xmax * k as f64 / 5.0;
        let (px, _) = to(xv, ymin);
        c.line((px, top), (px, top + ph), 1, GRID);
        c.text(px as i32 - 12, (top + ph) as i32 + 8, &fmt_steps(xv), 2, INK);
    }
    c.line((left, top), (left, top + ph), 2, INK);
    c.line((left, top + ph), (left + pw, top + ph), 2, INK);
    c.text(left as i32, y0 as i32 + 10, title, 2, INK);
    c.text((left + pw / 2.0) as i32 - 40, (y0 + H as f32) as i32 - 18, "ENV STEPS", 2, INK);
    for (k, (name, y)) in series.iter().enumerate() {
        let col = SERIES[k % SERIES.len()];
        for i in 1..x.len() {
            c.line(to(x[i - 1], y[i - 1]), to(x[i], y[i]), 2, col);
        }
        let ly = top as i32 + 10 + 22 * k as i32;
        c.rect((left + pw) as i32 + 14, ly, (left + pw) as i32 + 30, ly + 10, col);
        c.text((left + pw) as i32 + 36, ly, name, 2, INK);
    }
}

/// Draw a run's training curves from `metrics` into a PNG at `out`: recent RT, ring
/// occupancy and cover per scenario, and the learner's critic loss, mean Q and policy
/// entropies, one panel each (two columns, three rows).
pub fn learning_curve(metrics: &Path, out: &Path, title: &str) -> Result<()> {
    let (x, rt) = read_metrics(metrics)?;
    if x.len() < 2 || rt.is_empty() {
        bail!("not enough data in {} for a learning curve", metrics.display());
    }
    let trained: Vec<&str> = rt.iter().map(|(n, _)| n.as_str()).collect();
    let per_scenario = |prefix: &str| {
        let p = format!("{prefix}_");
        read_columns(metrics, |h| {
            h.strip_prefix(p.as_str()).filter(|n| trained.contains(n)).map(String::from)
        })
        .map(|(_, s)| s)
    };
    let named = |cols: &[&str]| {
        read_columns(metrics, |h| cols.contains(&h).then(|| h.replace('_', " "))).map(|(_, s)| s)
    };
    let panels: Vec<(String, Vec<Series>)> = vec![
        (title.to_string(), rt.clone()),
        ("RING OCCUPANCY".into(), per_scenario("ring")?),
        ("COVER (1 - RT/TT)".into(), per_scenario("cover")?),
        ("CRITIC LOSS".into(), named(&["critic_loss"])?),
        ("MEAN Q".into(), named(&["q_mean"])?),
        ("POLICY ENTROPY (NATS)".into(), named(&["entropy_move", "entropy_msg"])?),
    ];
    let mut c = Canvas::new(2 * W, 3 * H);
    c.px.fill(BG);
    for (k, (name, series)) in panels.iter().enumerate() {
        let (x0, y0) = ((k % 2 * W) as f32, (k / 2 * H) as f32);
        panel(&mut c, x0, y0, &x, series, name);
    }
    crate::figures::save(&c, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_are_picked_by_name_and_torn_rows_skipped() {
        let dir = std::env::temp_dir().join(format!("plot-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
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
        learning_curve(&m, &png, "TEST").unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
