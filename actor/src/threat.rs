//! The threat model (SPEC section 2): chance of attack, cover, residual and total threat.
//!
//! Pure functions over positions, so the simulator, QLB, the renderer and the tests all use
//! the same arithmetic.

use crate::geom::V2;
use bodyguard_shared::CoverModel;

/// Radius of the VIP and of every bystander.
pub const PERSON_RADIUS: f32 = 0.05;
/// Radius of a bodyguard, which is also its cover radius.
pub const GUARD_RADIUS: f32 = 0.08;
/// ln(0.01): p(d) = 0.01^(d / range) = exp(LN_001 * d / range).
const LN_001: f32 = -4.605_170_2;

/// Chance that a bystander at centre distance `d` from the VIP attacks.
///
/// 1 on contact (d < r_b + r_vip), 0 beyond `range`, `0.01^(d / range)` in between.
#[inline]
pub fn p_attack(d: f32, range: f32) -> f32 {
    if d < 2.0 * PERSON_RADIUS {
        1.0
    } else if d > range {
        0.0
    } else {
        (LN_001 * d / range).exp()
    }
}

/// Distance from point `p` to the segment `a`-`b`.
#[inline]
pub fn point_segment_distance(p: V2, a: V2, b: V2) -> f32 {
    let ab = b - a;
    let len2 = ab.length_squared();
    let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (a + ab * t - p).length()
}

/// Does the bodyguard at `g` cover bystander `b` from the VIP at `vip`?
#[inline]
pub fn covers(model: CoverModel, b: V2, vip: V2, g: V2) -> bool {
    match model {
        CoverModel::Disc => point_segment_distance(g, b, vip) <= GUARD_RADIUS,
        CoverModel::Ellipse => b.distance(g) + g.distance(vip) <= 1.01 * b.distance(vip),
    }
}

/// Is bystander `b` covered by any of `guards`?
#[inline]
pub fn covered(model: CoverModel, b: V2, vip: V2, guards: &[V2]) -> bool {
    guards.iter().any(|&g| covers(model, b, vip, g))
}

/// Residual threat RT and total threat TT of one scene at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Threat {
    /// 1 - prod over uncovered bystanders of (1 - p).
    pub residual: f32,
    /// 1 - prod over all bystanders of (1 - p): what the VIP faces with no bodyguards.
    pub total: f32,
}

/// RT and TT for a VIP at `vip`, bystanders and bodyguards at the given positions.
pub fn threat(model: CoverModel, range: f32, vip: V2, bystanders: &[V2], guards: &[V2]) -> Threat {
    let mut safe_all = 1.0f32;
    let mut safe_uncovered = 1.0f32;
    for &b in bystanders {
        let p = p_attack(b.distance(vip), range);
        if p == 0.0 {
            continue;
        }
        safe_all *= 1.0 - p;
        if !covered(model, b, vip, guards) {
            safe_uncovered *= 1.0 - p;
        }
    }
    Threat { residual: 1.0 - safe_uncovered, total: 1.0 - safe_all }
}

/// RT and TT as [`threat`] gives them, and in `without[i]` the residual threat the scene would
/// have if bodyguard i covered nobody (the counterfactual of a difference reward:
/// `without[i] - residual` is the threat only bodyguard i removes). At most 32 bodyguards.
pub fn threat_and_counterfactuals(
    model: CoverModel,
    range: f32,
    vip: V2,
    bystanders: &[V2],
    guards: &[V2],
    without: &mut [f32],
) -> Threat {
    assert!(guards.len() <= 32 && without.len() >= guards.len());
    let mut safe_all = 1.0f32;
    let mut safe_uncovered = 1.0f32;
    let mut safe_without = [1.0f32; 32];
    for &b in bystanders {
        let p = p_attack(b.distance(vip), range);
        if p == 0.0 {
            continue;
        }
        safe_all *= 1.0 - p;
        let mut mask = 0u32;
        for (k, &g) in guards.iter().enumerate() {
            mask |= (covers(model, b, vip, g) as u32) << k;
        }
        if mask == 0 {
            safe_uncovered *= 1.0 - p;
        }
        for (k, s) in safe_without.iter_mut().enumerate().take(guards.len()) {
            if mask & !(1 << k) == 0 {
                *s *= 1.0 - p;
            }
        }
    }
    for (w, s) in without.iter_mut().zip(&safe_without).take(guards.len()) {
        *w = 1.0 - s;
    }
    Threat { residual: 1.0 - safe_uncovered, total: 1.0 - safe_all }
}

/// A smooth relaxation of [`threat_and_counterfactuals`] for shaping the training reward
/// (evaluation always uses the hard test): bodyguard k covers bystander b with "probability"
/// `c = sigmoid((0.08 - dist(g_k, segment b-VIP)) / width)` (the disc test as `width -> 0`),
/// a bystander stays a threat with `u_b = prod_k (1 - c_kb)`, and RT = 1 - prod_b
/// (1 - p_b u_b). `without[i]` is the same without bodyguard i. A guard near the line gets
/// part of the credit, so the reward slopes towards covering positions.
pub fn soft_threat_and_counterfactuals(
    width: f32,
    range: f32,
    vip: V2,
    bystanders: &[V2],
    guards: &[V2],
    without: &mut [f32],
) -> f32 {
    assert!(guards.len() <= 32 && without.len() >= guards.len() && width > 0.0);
    let mut safe = 1.0f32;
    let mut safe_without = [1.0f32; 32];
    let mut open = [1.0f32; 32];
    for &b in bystanders {
        let p = p_attack(b.distance(vip), range);
        if p == 0.0 {
            continue;
        }
        for (k, &g) in guards.iter().enumerate() {
            let d = point_segment_distance(g, b, vip);
            let c = 1.0 / (1.0 + ((d - GUARD_RADIUS) / width).exp());
            open[k] = 1.0 - c;
        }
        let u: f32 = open[..guards.len()].iter().product();
        safe *= 1.0 - p * u;
        let n = guards.len();
        for (k, sw) in safe_without.iter_mut().enumerate().take(n) {
            // u without guard k's factor (recomputed: a factor may be 0).
            let uk: f32 =
                open[..n].iter().enumerate().filter(|&(j, _)| j != k).map(|(_, o)| o).product();
            *sw *= 1.0 - p * uk;
        }
    }
    for (w, s) in without.iter_mut().zip(&safe_without).take(guards.len()) {
        *w = 1.0 - s;
    }
    1.0 - safe
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f32, y: f32) -> V2 {
        V2::new(x, y)
    }

    #[test]
    fn counterfactuals_credit_only_the_cover_a_guard_alone_gives() {
        let vip = v(0.0, 0.0);
        let bys = [v(0.3, 0.0), v(-0.3, 0.0), v(0.0, 0.35)];
        // Guards 0 and 1 both cover the first bystander, guard 2 the second, guard 3 nobody.
        let guards = [v(0.15, 0.0), v(0.2, 0.01), v(-0.15, 0.0), v(0.0, -0.3)];
        let mut without = [0.0; 4];
        let t = threat_and_counterfactuals(CoverModel::Disc, 0.4, vip, &bys, &guards, &mut without);
        assert_eq!(t, threat(CoverModel::Disc, 0.4, vip, &bys, &guards));
        let p = |d: f32| p_attack(d, 0.4);
        // Only the third bystander is uncovered.
        assert!((t.residual - p(0.35)).abs() < 1e-6);
        // Removing guard 0 or 1 changes nothing (the other still covers); guard 2's removal
        // uncovers the second bystander; guard 3 covers nobody.
        for k in [0, 1, 3] {
            assert!((without[k] - t.residual).abs() < 1e-6, "guard {k}: {without:?}");
        }
        let want = 1.0 - (1.0 - p(0.3)) * (1.0 - p(0.35));
        assert!((without[2] - want).abs() < 1e-6, "{without:?}");
        for (k, w) in without.iter().enumerate() {
            let mut others = guards.to_vec();
            others.remove(k);
            let direct = threat(CoverModel::Disc, 0.4, vip, &bys, &others).residual;
            assert!((w - direct).abs() < 1e-6, "guard {k}: {w} vs {direct}");
        }
    }

    #[test]
    fn the_soft_cover_tends_to_the_hard_one_and_slopes_towards_the_line() {
        let vip = v(0.0, 0.0);
        let bys = [v(0.3, 0.0), v(-0.3, 0.0), v(0.0, 0.35)];
        let guards = [v(0.15, 0.0), v(0.2, 0.01), v(-0.15, 0.0), v(0.0, -0.3)];
        let (mut hard, mut soft) = ([0.0; 4], [0.0; 4]);
        let t = threat_and_counterfactuals(CoverModel::Disc, 0.4, vip, &bys, &guards, &mut hard);
        let rt = soft_threat_and_counterfactuals(1e-4, 0.4, vip, &bys, &guards, &mut soft);
        assert!((rt - t.residual).abs() < 1e-4, "{rt} vs {}", t.residual);
        for k in 0..4 {
            assert!((soft[k] - hard[k]).abs() < 1e-4, "guard {k}: {soft:?} vs {hard:?}");
        }
        // One bystander, one guard moving towards its line: RT_-i - RT (the credit) grows.
        let credit = |y: f32| {
            let mut w = [0.0];
            let rt = soft_threat_and_counterfactuals(
                0.05,
                0.4,
                vip,
                &[v(0.3, 0.0)],
                &[v(0.15, y)],
                &mut w,
            );
            w[0] - rt
        };
        assert!(
            credit(0.3) < credit(0.2) && credit(0.2) < credit(0.1) && credit(0.1) < credit(0.0)
        );
        assert!(credit(0.3) >= 0.0);
    }

    #[test]
    fn chance_of_attack_follows_the_exponential() {
        let r = 0.4;
        assert!((p_attack(0.1, r) - 0.01f32.powf(0.25)).abs() < 1e-6);
        assert!((p_attack(0.2, r) - 0.1).abs() < 1e-6);
        assert!((p_attack(0.3, r) - 0.01f32.powf(0.75)).abs() < 1e-6);
        assert!((p_attack(0.4, r) - 0.01).abs() < 1e-6);
        assert_eq!(p_attack(0.4001, r), 0.0);
        assert_eq!(p_attack(0.099, r), 1.0, "discs touching");
        assert_eq!(p_attack(0.0, r), 1.0);
    }

    #[test]
    fn disc_cover_on_beside_and_behind() {
        let vip = v(0.0, 0.0);
        let b = v(0.3, 0.0);
        // On the line between them.
        assert!(covers(CoverModel::Disc, b, vip, v(0.15, 0.0)));
        // Beside the line but within the cover radius.
        assert!(covers(CoverModel::Disc, b, vip, v(0.15, 0.079)));
        // Beside the line, out of reach.
        assert!(!covers(CoverModel::Disc, b, vip, v(0.15, 0.09)));
        // Behind the VIP: the segment does not reach it.
        assert!(!covers(CoverModel::Disc, b, vip, v(-0.15, 0.0)));
        // Behind the bystander, past the segment's end.
        assert!(!covers(CoverModel::Disc, b, vip, v(0.45, 0.0)));
    }

    #[test]
    fn ellipse_cover_is_thinner_than_disc() {
        let vip = v(0.0, 0.0);
        let b = v(0.3, 0.0);
        assert!(covers(CoverModel::Ellipse, b, vip, v(0.15, 0.0)));
        assert!(covers(CoverModel::Ellipse, b, vip, v(0.15, 0.01)));
        // Within the disc, outside the 1% ellipse.
        assert!(covers(CoverModel::Disc, b, vip, v(0.15, 0.05)));
        assert!(!covers(CoverModel::Ellipse, b, vip, v(0.15, 0.05)));
        assert!(!covers(CoverModel::Ellipse, b, vip, v(-0.15, 0.0)));
    }

    #[test]
    fn residual_threat_of_two_uncovered_bystanders() {
        let vip = v(0.0, 0.0);
        let bs = [v(0.2, 0.0), v(0.0, -0.3)];
        let (p1, p2) = (p_attack(0.2, 0.4), p_attack(0.3, 0.4));
        let t = threat(CoverModel::Disc, 0.4, vip, &bs, &[v(0.9, 0.9)]);
        let want = 1.0 - (1.0 - p1) * (1.0 - p2);
        assert!((t.residual - want).abs() < 1e-6);
        assert!((t.total - want).abs() < 1e-6);
        // Cover the first: only the second counts for RT; TT is unchanged.
        let t = threat(CoverModel::Disc, 0.4, vip, &bs, &[v(0.1, 0.0)]);
        assert!((t.residual - p2).abs() < 1e-6);
        assert!((t.total - want).abs() < 1e-6);
        // Nobody in range: zero.
        let t = threat(CoverModel::Disc, 0.4, vip, &[v(0.9, 0.0)], &[]);
        assert_eq!(t, Threat { residual: 0.0, total: 0.0 });
    }
}
