//! B. Shopping Mall: the VIP walks down the middle of a mall, from (0, 1) to (0, -1); ten
//! shops line the walls at x = +-0.9 and the bystanders walk from shop to shop.

use super::{landmark_walkers, scatter_walkers, Scenario, ScenarioEntry, SimRng};
use crate::geom::V2;
use crate::scene::{Layout, Scene, VIP};
use bodyguard_shared::SimConfig;

pub const ENTRY: ScenarioEntry = ScenarioEntry {
    name: "shopping-mall",
    summary: "the VIP walks down a mall; bystanders walk between 10 shops on both sides",
    make: |cfg| Box::new(ShoppingMall { cfg: cfg.clone() }),
};

const SHOP_Y: [f32; 5] = [-0.9, -0.5, 0.0, 0.5, 0.9];

pub struct ShoppingMall {
    cfg: SimConfig,
}

impl Scenario for ShoppingMall {
    fn name(&self) -> &'static str {
        ENTRY.name
    }

    fn reward_weights(&self) -> (f32, f32) {
        (2.0, 1.0)
    }

    fn layout(&self) -> Layout {
        let landmarks = [-0.9f32, 0.9]
            .iter()
            .flat_map(|&x| SHOP_Y.iter().map(move |&y| V2::new(x, y)))
            .collect();
        Layout { landmarks, ..Layout::default() }
    }

    fn reset(&self, scene: &mut Scene, rng: &mut SimRng) {
        scene.pos[VIP] = V2::new(0.0, 1.0);
        scene.vip_goal = V2::new(0.0, -1.0);
        scene.place_guards_around_vip();
        scatter_walkers(scene, 0, rng);
    }

    fn behave(&self, scene: &mut Scene, rng: &mut SimRng) {
        landmark_walkers(scene, &self.cfg, 0, rng);
    }
}
