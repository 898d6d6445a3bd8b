//! A. Random Landmark: 12 landmarks scattered uniformly; the VIP walks between two of them
//! while the bystanders do random-waypoint navigation among the other ten.

use super::{landmark_walkers, scatter_walkers, Scenario, ScenarioEntry, SimRng};
use crate::geom::V2;
use crate::scene::{Layout, Scene, VIP};
use bodyguard_shared::SimConfig;
use rand::Rng;

pub const ENTRY: ScenarioEntry = ScenarioEntry {
    name: "random-landmark",
    summary: "12 random landmarks; the VIP walks between two, bystanders wander among the rest",
    make: |cfg| Box::new(RandomLandmark { cfg: cfg.clone() }),
};

/// Number of landmarks (the VIP's start and goal are landmarks 0 and 1).
const N_LANDMARKS: usize = 12;
/// Landmarks are drawn in [-EXTENT, EXTENT]^2 so that the bodyguards' starting circle
/// (radius 0.2) around the VIP stays in the arena.
const EXTENT: f32 = 0.75;
/// The VIP's start and goal are redrawn until at least this far apart (otherwise an episode
/// can end at its first step).
const MIN_TRIP: f32 = 0.5;

pub struct RandomLandmark {
    cfg: SimConfig,
}

impl Scenario for RandomLandmark {
    fn name(&self) -> &'static str {
        ENTRY.name
    }

    fn reward_weights(&self) -> (f32, f32) {
        (2.0, 2.0)
    }

    fn layout(&self) -> Layout {
        // Landmarks move every episode; `reset` draws them.
        Layout { landmarks: vec![V2::ZERO; N_LANDMARKS], ..Layout::default() }
    }

    fn reset(&self, scene: &mut Scene, rng: &mut SimRng) {
        let mut draw =
            || V2::new(rng.random_range(-EXTENT..EXTENT), rng.random_range(-EXTENT..EXTENT));
        let lm = &mut scene.layout.landmarks;
        lm[0] = draw();
        lm[1] = draw();
        while lm[0].distance(lm[1]) < MIN_TRIP {
            lm[1] = draw();
        }
        for l in lm[2..].iter_mut() {
            *l = draw();
        }
        scene.pos[VIP] = scene.layout.landmarks[0];
        scene.vip_goal = scene.layout.landmarks[1];
        scene.place_guards_around_vip();
        scatter_walkers(scene, 2, rng);
    }

    fn behave(&self, scene: &mut Scene, rng: &mut SimRng) {
        landmark_walkers(scene, &self.cfg, 2, rng);
    }
}
