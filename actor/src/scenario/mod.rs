//! Scenarios: what the VIP and the bystanders do, and where the walls are.
//!
//! A scenario is one file with one type implementing [`Scenario`], plus one line in
//! [`REGISTRY`]. The registry order fixes each scenario's id, which is the index of its bit in
//! the one-hot `g` that MAUPG appends to observations.

mod pie_in_the_face;
mod random_landmark;
mod shopping_mall;
mod street;

use crate::geom::{unit, V2};
use crate::scene::{Layout, Mode, Scene};
use bodyguard_shared::{SimConfig, N_BYSTANDERS};
use rand::Rng;

/// The random number generator every scene draws from (seeded per episode).
pub type SimRng = rand_pcg::Pcg64Mcg;

/// A walker is at its goal when closer than this.
pub const ARRIVE_RADIUS: f32 = 0.05;
/// Walking force of landmark walkers and of the VIP.
pub const WALK_FORCE: f32 = 0.1;

/// One crowd scenario.
pub trait Scenario: Send {
    /// Registry name, e.g. `street`.
    fn name(&self) -> &'static str;
    /// Reward weights (alpha on the residual threat, beta on the distance penalty).
    fn reward_weights(&self) -> (f32, f32);
    /// The static layout: landmarks, wall posts, rope sensors.
    fn layout(&self) -> Layout;
    /// Place the VIP (and its goal) and the bystanders, and set the bystanders' behaviour
    /// state, for a new episode. Bodyguards are placed by the caller around the VIP.
    fn reset(&self, scene: &mut Scene, rng: &mut SimRng);
    /// Set `scene.force` of every bystander for this step.
    fn behave(&self, scene: &mut Scene, rng: &mut SimRng);
    /// Entity `i` (a bodyguard or a bystander) left the arena: put it back. The default is a
    /// uniformly random free position at rest, as SPEC section 1 says.
    fn respawn(&self, scene: &mut Scene, i: usize, rng: &mut SimRng) {
        let p = scene.random_free_position(i, scene.len(), rng);
        scene.teleport(i, p, V2::ZERO);
    }
}

/// A registered scenario.
pub struct ScenarioEntry {
    /// The name users type.
    pub name: &'static str,
    /// One line for help texts.
    pub summary: &'static str,
    /// Build it from the simulator configuration.
    pub make: fn(&SimConfig) -> Box<dyn Scenario>,
}

/// Every scenario, in one-hot order.
pub const REGISTRY: &[ScenarioEntry] =
    &[random_landmark::ENTRY, shopping_mall::ENTRY, street::ENTRY, pie_in_the_face::ENTRY];

pub use bodyguard_shared::scenario::{
    parse_scenarios, scenario_id, valid_names, write_onehot, UnknownScenario, N_SCENARIOS,
};

// The registry builds the scenarios `shared` names, in its order (a test holds the names).
const _: () = assert!(REGISTRY.len() == N_SCENARIOS);

/// Build scenario `id`.
pub fn make(id: usize, cfg: &SimConfig) -> Box<dyn Scenario> {
    (REGISTRY[id].make)(cfg)
}

/// Index of the landmark nearest `p`, other than `except`.
pub fn nearest_landmark(landmarks: &[V2], p: V2, except: usize) -> usize {
    let mut best = (f32::INFINITY, 0);
    for (k, l) in landmarks.iter().enumerate() {
        let d = l.distance_squared(p);
        if k != except && d < best.0 {
            best = (d, k);
        }
    }
    best.1
}

/// A uniformly random landmark index in `lo..landmarks.len()`, other than `except`.
pub fn random_landmark(n: usize, lo: usize, except: usize, rng: &mut SimRng) -> usize {
    loop {
        let k = rng.random_range(lo..n);
        if k != except || n - lo < 2 {
            return k;
        }
    }
}

/// Place bystanders at uniformly random free positions, each walking to a random landmark in
/// `lo..`.
pub fn scatter_walkers(scene: &mut Scene, lo: usize, rng: &mut SimRng) {
    let n_l = scene.layout.landmarks.len();
    for b in 0..N_BYSTANDERS {
        let i = scene.bystander(b);
        scene.pos[i] = scene.random_free_position(i, i, rng);
        let k = random_landmark(n_l, lo, usize::MAX, rng);
        scene.walkers[b] = crate::scene::Walker {
            goal: scene.layout.landmarks[k],
            landmark: k,
            ..Default::default()
        };
    }
}

/// The landmark walkers of Random Landmark and Shopping Mall (SPEC section 3): push towards the
/// goal landmark; freeze while a bodyguard is near; after `give_up_steps` frozen steps, head for
/// the nearest other landmark without freezing; on arrival pick a random landmark in `lo..`.
pub fn landmark_walkers(scene: &mut Scene, cfg: &SimConfig, lo: usize, rng: &mut SimRng) {
    let n_l = scene.layout.landmarks.len();
    for b in 0..N_BYSTANDERS {
        let i = scene.bystander(b);
        let p = scene.pos[i];
        let mut w = scene.walkers[b];
        if p.distance(w.goal) < ARRIVE_RADIUS {
            let k = random_landmark(n_l, lo, w.landmark, rng);
            w = crate::scene::Walker { goal: scene.layout.landmarks[k], landmark: k, ..w };
            w.mode = Mode::Walk;
            w.counter = 0;
        }
        let mut f = WALK_FORCE * unit(w.goal - p);
        if w.mode == Mode::Walk && scene.guard_within(p, cfg.freeze_radius) {
            f = V2::ZERO;
            w.counter += 1;
            if w.counter >= cfg.give_up_steps {
                let k = nearest_landmark(&scene.layout.landmarks[..], p, w.landmark);
                let k = if k < lo { random_landmark(n_l, lo, w.landmark, rng) } else { k };
                w.goal = scene.layout.landmarks[k];
                w.landmark = k;
                w.mode = Mode::GiveUp;
                w.counter = 0;
            }
        }
        scene.force[i] = f;
        scene.walkers[b] = w;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_names_are_unique_and_resolvable() {
        let names: Vec<&str> = REGISTRY.iter().map(|e| e.name).collect();
        assert_eq!(names, ["random-landmark", "shopping-mall", "street", "pie-in-the-face"]);
        assert_eq!(names, bodyguard_shared::scenario::SCENARIO_NAMES);
        for (id, n) in names.iter().enumerate() {
            assert_eq!(scenario_id(n).unwrap(), id);
            assert_eq!(make(id, &SimConfig::default()).name(), *n);
        }
    }

    #[test]
    fn unknown_scenario_lists_the_valid_ones() {
        let err = scenario_id("mall").unwrap_err().to_string();
        assert!(err.contains("`mall`"), "{err}");
        for n in valid_names() {
            assert!(err.contains(n), "{err}");
        }
        assert_eq!(parse_scenarios("all").unwrap(), vec![0, 1, 2, 3]);
        assert_eq!(parse_scenarios("street, shopping-mall").unwrap(), vec![2, 1]);
        assert!(parse_scenarios("street,nope").is_err());
    }

    #[test]
    fn nearest_landmark_skips_the_excluded_one() {
        let l = [V2::new(0.0, 0.0), V2::new(0.5, 0.0), V2::new(1.0, 0.0)];
        assert_eq!(nearest_landmark(&l, V2::new(0.1, 0.0), usize::MAX), 0);
        assert_eq!(nearest_landmark(&l, V2::new(0.1, 0.0), 0), 1);
    }
}
