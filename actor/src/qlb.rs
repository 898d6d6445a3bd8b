//! Quadrant load balancing (Bhatia et al. 2016), from the math in SPEC section 5.
//!
//! Each bodyguard, independently and every step: bin the threatening bystanders into the four
//! quadrants around the VIP, visit the quadrants by decreasing threat, let the *other*
//! bodyguards already in a quadrant absorb up to [`WORK_LOAD`] bystanders each, and serve the
//! first quadrant whose need is left over; with nothing to serve, take a formation slot.

use crate::geom::{angle_0_2pi, unit, V2};
use crate::threat::{p_attack, GUARD_RADIUS};
pub use bodyguard_shared::QlbForce;
use std::f32::consts::{FRAC_PI_2, FRAC_PI_4};

/// Bystanders one bodyguard can handle.
pub const WORK_LOAD: u32 = 2;
/// Distance from the VIP of every QLB target.
pub const STANDOFF: f32 = 0.2;

/// Quadrant 0..4 of direction `v`: [0, 90), [90, 180), [180, 270), [270, 360) degrees.
#[inline]
pub fn quadrant(v: V2) -> usize {
    ((angle_0_2pi(v) / FRAC_PI_2) as usize).min(3)
}

/// Per-quadrant summary of the threat around the VIP.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Quadrants {
    /// T_q = 1 - prod(1 - p) over the quadrant's bystanders.
    pub threat: [f32; 4],
    /// Bystanders within the threat range, per quadrant.
    pub count: [u32; 4],
    /// Sum of p(d_b) * unit(b - VIP), per quadrant.
    pub direction: [V2; 4],
}

/// Bin the bystanders within `range` of the VIP into quadrants.
pub fn quadrants(vip: V2, bystanders: &[V2], range: f32) -> Quadrants {
    let mut q = Quadrants::default();
    let mut safe = [1.0f32; 4];
    for &b in bystanders {
        let rel = b - vip;
        let p = p_attack(rel.length(), range);
        if p == 0.0 {
            continue;
        }
        let k = quadrant(rel);
        safe[k] *= 1.0 - p;
        q.count[k] += 1;
        q.direction[k] += p * unit(rel);
    }
    q.threat = safe.map(|s| 1.0 - s);
    q
}

/// Which quadrant bodyguard `me` serves, or `None` when nothing needs it.
pub fn assign(me: usize, guards: &[V2], vip: V2, q: &Quadrants) -> Option<usize> {
    let mut order = [0usize, 1, 2, 3];
    // Decreasing threat; ties by quadrant index, so the choice is deterministic.
    order.sort_by(|&a, &b| q.threat[b].total_cmp(&q.threat[a]).then(a.cmp(&b)));
    for &k in &order {
        if q.threat[k] <= 0.0 {
            break;
        }
        let others =
            guards.iter().enumerate().filter(|&(j, &g)| j != me && quadrant(g - vip) == k).count()
                as u32;
        let need = q.count[k].saturating_sub(WORK_LOAD * others);
        if need > 0 {
            return Some(k);
        }
    }
    None
}

/// Radius of the outer screen a formation slot moves to when its own place is off the arena.
pub const OUTER_STANDOFF: f32 = 0.38;

/// Formation slot `g` at `STANDOFF` from the VIP: front-left, front-right, behind-left,
/// behind-right, i.e. the VIP's heading rotated by +45, -45, +135, -135 degrees.
///
/// A VIP walking along the arena's edge has no room behind it: a slot that falls off the arena
/// is mirrored to the front, on an outer screen at `OUTER_STANDOFF` (clear of the inner slot).
pub fn formation_slot(g: usize, vip: V2, heading: V2) -> V2 {
    const ANGLES: [f32; 4] = [FRAC_PI_4, -FRAC_PI_4, 3.0 * FRAC_PI_4, -3.0 * FRAC_PI_4];
    let h = if heading == V2::ZERO { V2::X } else { unit(heading) };
    let rotate = |a: f32| V2::new(h.x * a.cos() - h.y * a.sin(), h.x * a.sin() + h.y * a.cos());
    let a = ANGLES[g % 4];
    let slot = vip + STANDOFF * rotate(a);
    let lim = 1.0 - GUARD_RADIUS;
    if slot.x.abs() <= lim && slot.y.abs() <= lim {
        slot
    } else {
        let mirrored = a.signum() * std::f32::consts::PI - a;
        vip + OUTER_STANDOFF * rotate(mirrored)
    }
}

/// Where bodyguard `me` should go. A target off the arena is pulled back in: an entity that
/// leaves the arena is respawned at random, which no bodyguard would choose.
pub fn target(me: usize, guards: &[V2], vip: V2, heading: V2, q: &Quadrants) -> V2 {
    let t = match assign(me, guards, vip, q) {
        Some(k) => vip + STANDOFF * unit(q.direction[k]),
        None => formation_slot(me, vip, heading),
    };
    let lim = 1.0 - GUARD_RADIUS;
    t.clamp(V2::splat(-lim), V2::splat(lim))
}

/// The force that moves a bodyguard at `p` towards `target`: clamp(gain (target - p), 5),
/// within `limit`'s bound (see [`QlbForce`]).
pub fn force(p: V2, target: V2, gain: f32, max_force: f32, limit: QlbForce) -> V2 {
    let f = (gain * (target - p)).clamp(V2::splat(-max_force), V2::splat(max_force));
    match limit {
        QlbForce::Axes => f,
        QlbForce::Actions => {
            let l1 = f.x.abs() + f.y.abs();
            if l1 > max_force {
                f * (max_force / l1)
            } else {
                f
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f32, y: f32) -> V2 {
        V2::new(x, y)
    }

    #[test]
    fn quadrants_by_angle() {
        assert_eq!(quadrant(v(1.0, 0.0)), 0);
        assert_eq!(quadrant(v(1.0, 1.0)), 0);
        assert_eq!(quadrant(v(0.0, 1.0)), 1);
        assert_eq!(quadrant(v(-1.0, 0.5)), 1);
        assert_eq!(quadrant(v(-1.0, 0.0)), 2);
        assert_eq!(quadrant(v(-1.0, -1.0)), 2);
        assert_eq!(quadrant(v(0.0, -1.0)), 3);
        assert_eq!(quadrant(v(1.0, -0.01)), 3);
    }

    #[test]
    fn quadrant_threat_and_counts() {
        let vip = v(0.0, 0.0);
        let bs = [v(0.2, 0.1), v(0.1, 0.2), v(-0.3, 0.0), v(0.9, 0.9)];
        let q = quadrants(vip, &bs, 0.4);
        assert_eq!(q.count, [2, 0, 1, 0]);
        let p0 = p_attack(v(0.2, 0.1).length(), 0.4);
        let p1 = p_attack(v(0.1, 0.2).length(), 0.4);
        assert!((q.threat[0] - (1.0 - (1.0 - p0) * (1.0 - p1))).abs() < 1e-6);
        assert_eq!(q.threat[1], 0.0);
        assert!(q.threat[2] > 0.0);
    }

    #[test]
    fn load_balancing_with_work_load_two() {
        let vip = v(0.0, 0.0);
        // Three bystanders in quadrant 0, one (less threatening) in quadrant 2.
        let bs = [v(0.15, 0.05), v(0.2, 0.1), v(0.1, 0.2), v(-0.35, -0.01)];
        let q = quadrants(vip, &bs, 0.4);
        assert!(q.threat[0] > q.threat[2]);
        // Guard 1 sits in quadrant 0 and absorbs two of its three: guard 0 still serves it.
        let guards = [v(-0.2, 0.0), v(0.1, 0.1), v(0.0, -0.2), v(0.0, -0.3)];
        assert_eq!(assign(0, &guards, vip, &q), Some(0));
        // With two others in quadrant 0, its need (3 - 4) is met: move on to quadrant 2.
        let guards = [v(-0.2, 0.0), v(0.1, 0.1), v(0.1, 0.15), v(0.0, -0.3)];
        assert_eq!(assign(0, &guards, vip, &q), Some(2));
        // A bodyguard never counts itself: guard 1 is in quadrant 0 but still serves it,
        // since only guard 2 (one other) is there to absorb two of three.
        assert_eq!(assign(1, &guards, vip, &q), Some(0));
        // The target lies 0.2 from the VIP, towards the quadrant's threat.
        let t = target(0, &[v(-0.2, 0.0); 4], vip, v(0.0, -1.0), &q);
        assert!((t.length() - STANDOFF).abs() < 1e-5);
        assert_eq!(quadrant(t), 0);
    }

    #[test]
    fn formation_slots_when_nothing_threatens() {
        let vip = v(0.5, 0.5);
        let q = quadrants(vip, &[v(-0.9, -0.9)], 0.4);
        assert_eq!(q.count, [0; 4]);
        let guards = [vip; 4];
        let heading = v(0.0, -1.0); // walking down: front is -y, left is +x
        let slots: Vec<V2> = (0..4).map(|g| target(g, &guards, vip, heading, &q) - vip).collect();
        let s = STANDOFF * std::f32::consts::FRAC_1_SQRT_2;
        let want = [v(s, -s), v(-s, -s), v(s, s), v(-s, s)];
        for (got, want) in slots.iter().zip(want) {
            assert!((*got - want).length() < 1e-5, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn slots_off_the_arena_move_to_an_outer_front_screen() {
        // VIP against the top edge, walking down: behind is off the arena.
        let vip = v(0.0, 1.0);
        let heading = v(0.0, -1.0);
        let front_left = formation_slot(0, vip, heading);
        let behind_left = formation_slot(2, vip, heading);
        assert!((front_left - vip).length() - STANDOFF < 1e-5);
        assert!(((behind_left - vip).length() - OUTER_STANDOFF).abs() < 1e-5);
        // Mirrored to the same (left, +x) side, in front (below the VIP).
        assert!(behind_left.x > 0.0 && behind_left.y < vip.y);
        assert!(behind_left.distance(front_left) > 2.0 * GUARD_RADIUS);
    }

    #[test]
    fn force_is_clamped_per_axis() {
        assert_eq!(force(v(0.0, 0.0), v(10.0, -0.1), 4.0, 5.0, QlbForce::Axes), v(5.0, -0.4));
        assert_eq!(force(v(0.0, 0.0), v(10.0, 10.0), 4.0, 5.0, QlbForce::Axes), v(5.0, 5.0));
    }

    #[test]
    fn the_actions_limit_keeps_what_an_action_can_ask_for_and_scales_the_rest() {
        // Within |f_x| + |f_y| <= 5: unchanged.
        assert_eq!(force(v(0.0, 0.0), v(0.3, -0.2), 8.0, 5.0, QlbForce::Actions), v(2.4, -1.6));
        // The diagonal corner of the axes' square, (5, 5), scaled along itself to (2.5, 2.5).
        let f = force(v(0.0, 0.0), v(10.0, 10.0), 4.0, 5.0, QlbForce::Actions);
        assert!((f - v(2.5, 2.5)).length() < 1e-6, "{f:?}");
        // Clamped per axis first, then scaled: (5, -0.4) has L1 5.4.
        let f = force(v(0.0, 0.0), v(10.0, -0.1), 4.0, 5.0, QlbForce::Actions);
        assert!((f.x.abs() + f.y.abs() - 5.0).abs() < 1e-5 && (f.y / f.x + 0.08).abs() < 1e-6);
    }
}
