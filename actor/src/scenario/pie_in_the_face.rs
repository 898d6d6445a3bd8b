//! D. Pie-in-the-Face: a red carpet between two ropes, a crowd behind them, and one unruly
//! bystander who crosses the rope to hit the VIP with a pie.

use super::{nearest_landmark, random_landmark, Scenario, ScenarioEntry, SimRng, ARRIVE_RADIUS};
use crate::geom::{unit, V2};
use crate::scene::{Layout, Mode, Scene, Walker, VIP};
use crate::threat::PERSON_RADIUS;
use bodyguard_shared::{SimConfig, N_BYSTANDERS};
use rand::Rng;

pub const ENTRY: ScenarioEntry = ScenarioEntry {
    name: "pie-in-the-face",
    summary: "a red carpet; one unruly bystander crosses the rope and charges the VIP",
    make: |cfg| Box::new(PieInTheFace { cfg: cfg.clone() }),
};

const SPOT_X: [f32; 5] = [-1.0, -0.5, 0.0, 0.5, 1.0];
const SPOT_Y: f32 = 0.7;
const ROPE_Y: f32 = 0.6;
/// The unruly bystander has reached the VIP when the discs (almost) touch.
const HIT_DISTANCE: f32 = 2.0 * PERSON_RADIUS + 0.01;

pub struct PieInTheFace {
    cfg: SimConfig,
}

impl Scenario for PieInTheFace {
    fn name(&self) -> &'static str {
        ENTRY.name
    }

    fn reward_weights(&self) -> (f32, f32) {
        (4.0, 1.0)
    }

    /// Landmarks are the crowd's ten places behind the ropes (where the unruly bystander
    /// retreats to); the rope is ten sensor posts on each side.
    fn layout(&self) -> Layout {
        let landmarks = [SPOT_Y, -SPOT_Y]
            .iter()
            .flat_map(|&y| SPOT_X.iter().map(move |&x| V2::new(x, y)))
            .collect();
        let rope = [ROPE_Y, -ROPE_Y]
            .iter()
            .flat_map(|&y| (0..10).map(move |k| V2::new(-0.9 + 0.2 * k as f32, y)))
            .collect();
        Layout { landmarks, rope, ..Layout::default() }
    }

    fn reset(&self, scene: &mut Scene, rng: &mut SimRng) {
        scene.pos[VIP] = V2::new(0.9, 0.0);
        scene.vip_goal = V2::new(-0.9, 0.0);
        scene.place_guards_around_vip();
        let unruly = rng.random_range(0..N_BYSTANDERS);
        for b in 0..N_BYSTANDERS {
            let i = scene.bystander(b);
            scene.pos[i] = scene.layout.landmarks[b];
            scene.walkers[b] = Walker {
                goal: scene.layout.landmarks[b],
                landmark: b,
                mode: if b == unruly { Mode::Charge } else { Mode::Wait },
                unruly: b == unruly,
                ..Walker::default()
            };
        }
    }

    fn behave(&self, scene: &mut Scene, rng: &mut SimRng) {
        let force = self.cfg.pie.crowd_force;
        let vip = scene.vip();
        let n_l = scene.layout.landmarks.len();
        for b in 0..N_BYSTANDERS {
            let i = scene.bystander(b);
            let p = scene.pos[i];
            let mut w = scene.walkers[b];
            let mut f = V2::ZERO;
            match w.mode {
                Mode::Charge => {
                    if p.distance(vip) < HIT_DISTANCE {
                        // The pie landed: walk off, then come back for more.
                        w.landmark = random_landmark(n_l, 0, usize::MAX, rng);
                        w.goal = scene.layout.landmarks[w.landmark];
                        w.mode = Mode::Retreat;
                        w.counter = 0;
                    } else if scene.guard_within(p, self.cfg.freeze_radius) {
                        w.counter += 1;
                        if w.counter >= self.cfg.give_up_steps {
                            w.landmark = random_landmark(n_l, 0, usize::MAX, rng);
                            w.goal = scene.layout.landmarks[w.landmark];
                            w.mode = Mode::Retreat;
                            w.counter = 0;
                        }
                    } else {
                        f = force * unit(vip - p);
                    }
                }
                Mode::Retreat => {
                    if p.distance(w.goal) < ARRIVE_RADIUS {
                        w.mode = Mode::Charge;
                    } else {
                        f = force * unit(w.goal - p);
                    }
                }
                Mode::Wait => {
                    w.counter += 1;
                    if w.counter >= self.cfg.pie.wait_steps {
                        let post = nearest_landmark(&scene.layout.rope, p, usize::MAX);
                        w.goal = scene.layout.rope[post];
                        w.mode = Mode::Drift;
                    }
                }
                Mode::Drift => {
                    if p.distance(w.goal) > ARRIVE_RADIUS {
                        f = force * unit(w.goal - p);
                    }
                }
                Mode::Walk | Mode::GiveUp | Mode::Flock => {}
            }
            scene.force[i] = f;
            scene.walkers[b] = w;
        }
    }
}
