//! 2-D vector helpers over rapier's glam-based vector type.

/// The 2-D vector every part of the simulator uses (rapier's own, glam `Vec2`).
pub type V2 = rapier2d::math::Vector;

/// Unit vector of `v`, or zero for a zero vector.
#[inline]
pub fn unit(v: V2) -> V2 {
    v.normalize_or_zero()
}

/// Is `p` inside the arena [-1, 1]^2?
#[inline]
pub fn in_arena(p: V2) -> bool {
    p.x.abs() <= 1.0 && p.y.abs() <= 1.0
}

/// Angle of `v` in [0, 2 pi).
#[inline]
pub fn angle_0_2pi(v: V2) -> f32 {
    let a = v.y.atan2(v.x);
    if a < 0.0 {
        a + std::f32::consts::TAU
    } else {
        a
    }
}
