//! Plain-text tables for the terminal.

use bodyguard_actor::eval::EvalRow;

/// Render `rows` under `header` with columns padded to their widest cell; the first column
/// left-aligned, the rest right-aligned.
pub fn render(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut width: Vec<usize> = header.iter().map(|h| h.len()).collect();
    for r in rows {
        for (w, c) in width.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count());
        }
    }
    let line = |cells: &mut dyn Iterator<Item = &str>| {
        let mut s = String::new();
        for (i, (c, w)) in cells.zip(&width).enumerate() {
            if i == 0 {
                s.push_str(&format!("{c:<w$}"));
            } else {
                s.push_str(&format!("  {c:>w$}"));
            }
        }
        s.trim_end().to_string()
    };
    let mut out = line(&mut header.iter().copied());
    out.push('\n');
    out.push_str(&"-".repeat(width.iter().sum::<usize>() + 2 * (width.len() - 1)));
    out.push('\n');
    for r in rows {
        out.push_str(&line(&mut r.iter().map(|s| s.as_str())));
        out.push('\n');
    }
    out
}

/// The evaluation table every command prints (`eval`, `train`'s final table, RUN/eval/table.md):
/// one row per scenario and controller.
pub fn eval_table(rows: &[EvalRow]) -> String {
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.scenario.clone(),
                r.controller.clone(),
                // With fixed layouts the CIs are over the layouts: say how many.
                if r.ci_units == r.episodes {
                    r.episodes.to_string()
                } else {
                    format!("{} ({} layouts)", r.episodes, r.ci_units)
                },
                format!("{:.4} ± {:.4}", r.avg_rt, r.avg_rt_ci95),
                format!("{:.4}", r.avg_tt),
                format!("{:.2}", r.goal_reached),
                format!("{:.1}", r.mean_len),
                format!("{:.2}", r.ring_frac),
                format!("{:.2}", r.cover_frac),
                format!("{:.1} ± {:.1}", r.mean_return, r.mean_return_ci95),
            ]
        })
        .collect();
    render(
        &[
            "scenario",
            "controller",
            "episodes",
            "avg RT (95% CI)",
            "avg TT",
            "goal",
            "mean len",
            "ring",
            "cover",
            "return (95% CI)",
        ],
        &body,
    )
}
