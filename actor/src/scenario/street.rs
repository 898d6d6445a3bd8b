//! C. Street: the VIP walks down a street lined with wall posts while two flocks of
//! bystanders stream along it in both directions (Vicsek headings).

use super::{Scenario, ScenarioEntry, SimRng, WALK_FORCE};
use crate::geom::{unit, V2};
use crate::scene::{Layout, Mode, Scene, Walker, VIP};
use bodyguard_shared::{StreetConfig, N_BYSTANDERS};
use rand::Rng;

pub const ENTRY: ScenarioEntry = ScenarioEntry {
    name: "street",
    summary: "a walled street; two flocks stream past the VIP in both directions (Vicsek)",
    make: |cfg| Box::new(Street { cfg: cfg.street.clone(), give_up_steps: cfg.give_up_steps }),
};

const START_Y: [f32; 5] = [-0.9, -0.5, -0.1, 0.3, 0.7];
/// The waypoints lie beyond the ends of the street.
const WAYPOINT_Y: f32 = 1.3;
/// Bystanders keep to their side of the street: waypoints (and re-entry points) are drawn
/// within this distance of their starting lane, so the two sides' traffic overlaps in the
/// middle of the street, where the VIP walks.
const LANE_JITTER: f32 = 0.9;

/// Waypoints and re-entry points stay this far from the street's centre line (clear of the
/// wall posts at x = +-0.9).
const STREET_HALF_WIDTH: f32 = 0.8;
/// Below this speed towards its waypoint a bystander counts as blocked (a free walker
/// moves at 0.04).
const BLOCKED_SPEED: f32 = 0.01;

pub struct Street {
    cfg: StreetConfig,
    /// Blocked steps after which a bystander turns round (as the landmark walkers give up).
    give_up_steps: u32,
}

impl Street {
    /// Bystander `b` heads up the street (+y) when even, down when odd: half go each way.
    fn direction(b: usize) -> f32 {
        if b.is_multiple_of(2) {
            1.0
        } else {
            -1.0
        }
    }

    fn draw_noise(&self, rng: &mut SimRng) -> f32 {
        let h = 0.5 * self.cfg.vicsek_eta;
        if h > 0.0 {
            rng.random_range(-h..h)
        } else {
            0.0
        }
    }

    /// A point of bystander `b`'s side of the street (it started at x = -0.6 or +0.6).
    fn lane_x(b: usize, rng: &mut SimRng) -> f32 {
        let lane = if b < 5 { -0.6 } else { 0.6 };
        (lane + rng.random_range(-LANE_JITTER..LANE_JITTER))
            .clamp(-STREET_HALF_WIDTH, STREET_HALF_WIDTH)
    }

    /// A waypoint beyond the end of the street that `dir` (+1 up, -1 down) points to.
    fn waypoint(b: usize, dir: f32, rng: &mut SimRng) -> V2 {
        V2::new(Self::lane_x(b, rng), dir * WAYPOINT_Y)
    }
}

impl Scenario for Street {
    fn name(&self) -> &'static str {
        ENTRY.name
    }

    fn reward_weights(&self) -> (f32, f32) {
        (2.5, 2.0)
    }

    fn layout(&self) -> Layout {
        let walls = [-0.9f32, 0.9]
            .iter()
            .flat_map(|&x| (0..10).map(move |k| V2::new(x, -1.0 + 0.25 * k as f32)))
            .collect();
        Layout { walls, ..Layout::default() }
    }

    fn reset(&self, scene: &mut Scene, rng: &mut SimRng) {
        scene.pos[VIP] = V2::new(0.05, 0.95);
        scene.vip_goal = V2::new(0.0, -0.9);
        scene.place_guards_around_vip();
        for b in 0..N_BYSTANDERS {
            let i = scene.bystander(b);
            let x = if b < 5 { -0.6 } else { 0.6 };
            scene.pos[i] = V2::new(x, START_Y[b % 5]);
            let goal = Self::waypoint(b, Self::direction(b), rng);
            let d = goal - scene.pos[i];
            scene.walkers[b] = Walker {
                goal,
                mode: Mode::Flock,
                heading: d.y.atan2(d.x),
                noise: self.draw_noise(rng),
                ..Walker::default()
            };
        }
    }

    fn behave(&self, scene: &mut Scene, rng: &mut SimRng) {
        // Synchronous Vicsek update: every new heading is computed from the old ones.
        let r2 = self.cfg.vicsek_radius * self.cfg.vicsek_radius;
        let mut headings = [0.0f32; N_BYSTANDERS];
        let first = scene.bystander(0);
        for (b, h) in headings.iter_mut().enumerate() {
            let p = scene.pos[first + b];
            let mut mean = V2::ZERO;
            let mut n = 0u32;
            for (j, w) in scene.walkers.iter().enumerate() {
                // Neighbours include the bystander itself, as in Vicsek's model.
                if scene.pos[first + j].distance_squared(p) <= r2 {
                    mean += V2::new(w.heading.cos(), w.heading.sin());
                    n += 1;
                }
            }
            let dir = unit(scene.walkers[b].goal - p) + mean / n.max(1) as f32;
            let noise = if self.cfg.noise_per_episode {
                scene.walkers[b].noise
            } else {
                self.draw_noise(rng)
            };
            *h = dir.y.atan2(dir.x) + noise;
        }
        for (b, &h) in headings.iter().enumerate() {
            let i = first + b;
            let w = &mut scene.walkers[b];
            w.heading = h;
            scene.force[i] = WALK_FORCE * V2::new(h.cos(), h.sin());
            // Vicsek walkers push straight on; one wedged against the VIP's group would stay
            // there for good, so a bystander blocked for too long turns round.
            let progress = scene.vel[i].dot(unit(w.goal - scene.pos[i]));
            w.counter = if progress < BLOCKED_SPEED { w.counter + 1 } else { 0 };
            if w.counter >= self.give_up_steps {
                w.goal = Self::waypoint(b, -w.goal.y.signum(), rng);
                w.counter = 0;
            }
        }
    }

    fn respawn(&self, scene: &mut Scene, i: usize, rng: &mut SimRng) {
        if i < scene.bystander(0) {
            // A bodyguard: anywhere free.
            let p = scene.random_free_position(i, scene.len(), rng);
            scene.teleport(i, p, V2::ZERO);
            return;
        }
        // A bystander re-enters at the far end from its waypoint and walks the street again.
        let b = i - scene.bystander(0);
        let dir = scene.walkers[b].goal.y.signum();
        let r = scene.radius[i];
        let mut p = V2::ZERO;
        for _ in 0..64 {
            p = V2::new(Self::lane_x(b, rng), -dir * (1.0 - r));
            if scene.is_free(p, r, scene.len(), i) {
                break;
            }
        }
        let goal = Self::waypoint(b, dir, rng);
        let w = &mut scene.walkers[b];
        w.goal = goal;
        w.counter = 0;
        w.heading = (goal - p).y.atan2((goal - p).x);
        scene.teleport(i, p, V2::ZERO);
    }
}
