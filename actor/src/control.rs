//! Scripted controllers: they write the same `[K][G][9]` action buffer a policy would.
//!
//! The environment reads an action after the (Gumbel-)softmax, as MPE does: force =
//! 5 (m[+x] - m[-x], m[+y] - m[-y]), and the last four floats are the broadcast message.

use crate::env::VecEnv;
use crate::geom::V2;
use crate::qlb;
use crate::scenario::SimRng;
use crate::scene::GUARD_MAX_FORCE;
use bodyguard_shared::{SimConfig, ACT_DIM, COMM_DIM, MOVE_DIM};
use rand::{Rng, SeedableRng};
use std::fmt;
use std::str::FromStr;

/// The scripted controllers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// No bodyguards in the scene at all: RT equals TT.
    None,
    /// Uniformly random one-hot movement and message every step.
    Random,
    /// Quadrant load balancing.
    Qlb,
}

impl ControllerKind {
    /// All of them, for help texts and tests.
    pub const ALL: [ControllerKind; 3] = [Self::None, Self::Random, Self::Qlb];

    /// Does this controller put bodyguards in the scene?
    pub fn has_guards(self) -> bool {
        self != Self::None
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::None => "none",
            Self::Random => "random",
            Self::Qlb => "qlb",
        })
    }
}

impl FromStr for ControllerKind {
    type Err = bodyguard_shared::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(Self::None),
            "random" => Ok(Self::Random),
            "qlb" => Ok(Self::Qlb),
            _ => {
                Err(bodyguard_shared::UnknownName::new("controller", s, &["none", "random", "qlb"]))
            }
        }
    }
}

/// Writes actions for every env and bodyguard of a [`VecEnv`].
pub trait Controller {
    /// Fill `actions` (`[K][G][ACT_DIM]`) for the envs' current state.
    fn act(&mut self, envs: &VecEnv, actions: &mut [f32]);
}

/// The action that makes the environment apply `force` (each axis within +-5), with a
/// zero message.
pub fn action_from_force(force: V2, out: &mut [f32]) {
    let m = force / GUARD_MAX_FORCE;
    out[1] = m.x.max(0.0);
    out[2] = (-m.x).max(0.0);
    out[3] = m.y.max(0.0);
    out[4] = (-m.y).max(0.0);
    out[0] = (1.0 - out[1..MOVE_DIM].iter().sum::<f32>()).max(0.0);
    out[MOVE_DIM..ACT_DIM].fill(0.0);
}

/// Uniformly random one-hot movement and message.
pub struct RandomController {
    rng: SimRng,
}

impl RandomController {
    /// Seeded, so evaluations are reproducible.
    pub fn new(seed: u64) -> Self {
        Self { rng: SimRng::seed_from_u64(seed) }
    }
}

impl Controller for RandomController {
    fn act(&mut self, _envs: &VecEnv, actions: &mut [f32]) {
        for a in actions.chunks_exact_mut(ACT_DIM) {
            a.fill(0.0);
            a[self.rng.random_range(0..MOVE_DIM)] = 1.0;
            a[MOVE_DIM + self.rng.random_range(0..COMM_DIM)] = 1.0;
        }
    }
}

/// Quadrant load balancing, per env and bodyguard (see [`qlb`]).
pub struct QlbController {
    gain: f32,
    range: f32,
    limit: qlb::QlbForce,
}

impl QlbController {
    /// With the gain and threat range of `cfg`.
    pub fn new(cfg: &SimConfig) -> Self {
        Self { gain: cfg.qlb_gain, range: cfg.threat_range, limit: cfg.qlb_force }
    }
}

impl QlbController {
    /// Write QLB's actions for the first `n` envs of `envs` only (demonstrators beside a
    /// policy that acts in the others; `[learn] demo_fraction`).
    pub fn act_first(&self, envs: &VecEnv, n: usize, actions: &mut [f32]) {
        let g = envs.n_guards();
        for (k, env) in envs.envs().iter().enumerate().take(n) {
            let s = &env.scene;
            let vip = s.vip();
            let q = qlb::quadrants(vip, s.bystander_pos(), self.range);
            let heading = s.vip_goal - vip;
            for i in 0..g {
                let t = qlb::target(i, s.guard_pos(), vip, heading, &q);
                let f = qlb::force(s.guard_pos()[i], t, self.gain, GUARD_MAX_FORCE, self.limit);
                let o = (k * g + i) * ACT_DIM;
                action_from_force(f, &mut actions[o..o + ACT_DIM]);
            }
        }
    }
}

impl Controller for QlbController {
    fn act(&mut self, envs: &VecEnv, actions: &mut [f32]) {
        self.act_first(envs, envs.envs().len(), actions);
    }
}

/// A boxed scripted controller of the given kind.
pub fn scripted(kind: ControllerKind, cfg: &SimConfig, seed: u64) -> Box<dyn Controller> {
    match kind {
        ControllerKind::Qlb => Box::new(QlbController::new(cfg)),
        // `none` has no bodyguards: nothing to write.
        ControllerKind::Random | ControllerKind::None => Box::new(RandomController::new(seed)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_from_force_round_trips() {
        let mut a = [0.0; ACT_DIM];
        action_from_force(V2::new(2.5, -5.0), &mut a);
        let f = GUARD_MAX_FORCE * V2::new(a[1] - a[2], a[3] - a[4]);
        assert!((f - V2::new(2.5, -5.0)).length() < 1e-6);
        assert!(a.iter().all(|&x| x >= 0.0));
        assert_eq!(&a[MOVE_DIM..], &[0.0; COMM_DIM]);
    }

    #[test]
    fn controller_names_parse() {
        for k in ControllerKind::ALL {
            assert_eq!(k.to_string().parse::<ControllerKind>().unwrap(), k);
        }
        let err = "qbl".parse::<ControllerKind>().unwrap_err().to_string();
        assert!(err.contains("qbl") && err.contains("qlb"), "{err}");
    }
}
