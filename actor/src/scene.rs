//! One crowd scene: the entities' state and the rapier2d world that moves them.
//!
//! Entity order is fixed: index 0 is the VIP, then the bodyguards, then the bystanders. The
//! positions and velocities here are the simulator's truth between steps; rapier is used for
//! integration and rigid contacts only. Following SPEC section 1, the MPE velocity update
//! `v <- 0.75 v + F/m dt` (then the speed cap) is applied by us through `set_linvel`, with rapier
//! damping at zero, so the dynamics are MPE's up to contacts, which are rigid here instead of
//! MPE's soft penalty force.

use crate::geom::{in_arena, V2};
use crate::threat::{GUARD_RADIUS, PERSON_RADIUS};
use bodyguard_shared::{COMM_DIM, N_BYSTANDERS};
use rand::Rng;
use rapier2d::prelude::{ColliderBuilder, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle};

/// Simulation time step in seconds.
pub const DT: f32 = 0.1;
/// MPE's velocity retention per step (damping 0.25).
pub const VELOCITY_RETENTION: f32 = 0.75;
/// Speed cap of the VIP and the bystanders.
pub const PERSON_MAX_SPEED: f32 = 1.0;
/// Force limit of a bodyguard, per axis.
pub const GUARD_MAX_FORCE: f32 = 5.0;
/// Radius of a street wall post.
pub const WALL_RADIUS: f32 = 0.05;
/// Radius a rope sensor is drawn and detected with.
pub const ROPE_RADIUS: f32 = 0.02;

/// What a scripted bystander is doing; each scenario uses the modes it needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Walking to `goal`, freezing while a bodyguard is near.
    #[default]
    Walk,
    /// Gave up after being frozen too long; heading to the nearest landmark, not freezing.
    GiveUp,
    /// Street: flocking towards the waypoint at one end.
    Flock,
    /// Pie-in-the-Face unruly bystander: heading for the VIP.
    Charge,
    /// Pie-in-the-Face unruly bystander: walking away to a landmark before charging again.
    Retreat,
    /// Pie-in-the-Face crowd: standing behind the rope for a while.
    Wait,
    /// Pie-in-the-Face crowd: drifting to (and then standing at) the nearest rope post.
    Drift,
}

/// Per-bystander behaviour state.
#[derive(Debug, Clone, Copy, Default)]
pub struct Walker {
    /// Where the bystander is heading.
    pub goal: V2,
    /// Index of the landmark `goal` came from, if any.
    pub landmark: usize,
    /// Current behaviour.
    pub mode: Mode,
    /// Steps spent frozen / blocked / waiting, depending on the mode.
    pub counter: u32,
    /// Street: current Vicsek heading (radians).
    pub heading: f32,
    /// Street: this episode's fixed noise (when noise is drawn once per episode).
    pub noise: f32,
    /// Is this the one unruly bystander (Pie-in-the-Face)?
    pub unruly: bool,
}

/// The static layout of a scenario: fixed for the life of an environment.
#[derive(Debug, Clone, Default)]
pub struct Layout {
    /// Points bystanders walk between (and, in Random Landmark, the VIP's start and goal).
    pub landmarks: Vec<V2>,
    /// Colliding wall posts (Street).
    pub walls: Vec<V2>,
    /// Non-colliding rope sensors (Pie-in-the-Face).
    pub rope: Vec<V2>,
}

/// One environment's state.
pub struct Scene {
    /// Number of bodyguards in the scene (0 for the `none` baseline).
    pub n_guards: usize,
    /// Positions, by entity index.
    pub pos: Vec<V2>,
    /// Velocities, by entity index.
    pub vel: Vec<V2>,
    /// Force applied at the next step, by entity index.
    pub force: Vec<V2>,
    /// Disc radius, by entity index.
    pub radius: Vec<f32>,
    /// Where the VIP walks to.
    pub vip_goal: V2,
    /// The scenario's static layout.
    pub layout: Layout,
    /// Each bodyguard's last communication vector.
    pub comm: Vec<[f32; COMM_DIM]>,
    /// Behaviour state, by bystander index (0-based among bystanders).
    pub walkers: Vec<Walker>,
    /// Steps taken in this episode.
    pub t: u32,
    /// Number of respawns in this episode (entities that left the arena).
    pub respawns: u32,
    physics: PhysicsWorld,
    handles: Vec<RigidBodyHandle>,
}

/// Index of the VIP.
pub const VIP: usize = 0;

impl Scene {
    /// An empty scene with `n_guards` bodyguards and the given static layout.
    pub fn new(n_guards: usize, layout: Layout) -> Self {
        let n = 1 + n_guards + N_BYSTANDERS;
        let mut radius = vec![PERSON_RADIUS; n];
        radius[1..=n_guards].fill(GUARD_RADIUS);
        Self {
            n_guards,
            pos: vec![V2::ZERO; n],
            vel: vec![V2::ZERO; n],
            force: vec![V2::ZERO; n],
            radius,
            vip_goal: V2::ZERO,
            layout,
            comm: vec![[0.0; COMM_DIM]; n_guards],
            walkers: vec![Walker::default(); N_BYSTANDERS],
            t: 0,
            respawns: 0,
            physics: PhysicsWorld::new(),
            handles: Vec::with_capacity(n),
        }
    }

    /// Number of entities (VIP, bodyguards, bystanders).
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// Never true: a scene always holds a VIP.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Entity index of bodyguard `g`.
    #[inline]
    pub fn guard(&self, g: usize) -> usize {
        1 + g
    }

    /// Entity index of bystander `b`.
    #[inline]
    pub fn bystander(&self, b: usize) -> usize {
        1 + self.n_guards + b
    }

    /// The VIP's position.
    #[inline]
    pub fn vip(&self) -> V2 {
        self.pos[VIP]
    }

    /// Bodyguard positions.
    #[inline]
    pub fn guard_pos(&self) -> &[V2] {
        &self.pos[1..=self.n_guards]
    }

    /// Bystander positions.
    #[inline]
    pub fn bystander_pos(&self) -> &[V2] {
        &self.pos[1 + self.n_guards..]
    }

    /// Is any bodyguard within `r` of `p`?
    #[inline]
    pub fn guard_within(&self, p: V2, r: f32) -> bool {
        self.guard_pos().iter().any(|g| g.distance(p) < r)
    }

    /// Start a new episode: zero the dynamic state; the scenario then places everyone.
    pub fn clear(&mut self) {
        self.vel.fill(V2::ZERO);
        self.force.fill(V2::ZERO);
        self.comm.fill([0.0; COMM_DIM]);
        self.walkers.fill(Walker::default());
        self.t = 0;
        self.respawns = 0;
    }

    /// Place the bodyguards on a circle of radius 0.2 around the VIP at 90, 180, 270, 360 deg.
    ///
    /// A VIP that starts on the arena's edge (Shopping Mall, Pie-in-the-Face) would put a
    /// bodyguard outside it, to be respawned at random on the first step: such a bodyguard
    /// takes the nearest free point of the same circle inside the arena instead.
    pub fn place_guards_around_vip(&mut self) {
        use std::f32::consts::{FRAC_PI_2, PI};
        let vip = self.vip();
        let lim = 1.0 - GUARD_RADIUS;
        let on_ring = |a: f32| vip + 0.2 * V2::new(a.cos(), a.sin());
        let inside = |p: V2| p.x.abs() <= lim && p.y.abs() <= lim;
        let mut misplaced = Vec::new();
        for g in 0..self.n_guards {
            let p = on_ring(FRAC_PI_2 * (g + 1) as f32);
            let i = self.guard(g);
            self.pos[i] = p;
            if !inside(p) {
                misplaced.push(g);
            }
        }
        for g in misplaced {
            let i = self.guard(g);
            let a0 = FRAC_PI_2 * (g + 1) as f32;
            let placed: Vec<V2> =
                (0..self.n_guards).filter(|&o| o != g).map(|o| self.pos[self.guard(o)]).collect();
            let free = |p: V2| placed.iter().all(|q| q.distance(p) >= 2.0 * GUARD_RADIUS);
            let step = PI / 36.0;
            let found = (1..36)
                .flat_map(|k| [a0 + step * k as f32, a0 - step * k as f32])
                .map(on_ring)
                .find(|&p| inside(p) && free(p));
            self.pos[i] = found.unwrap_or_else(|| {
                // No room on the circle: just inside the edge (contacts sort out the rest).
                self.pos[i].clamp(V2::splat(-lim), V2::splat(lim))
            });
        }
    }

    /// Is a disc of radius `r` at `p` clear of every entity placed so far (indices < `upto`,
    /// skipping `skip`) and of every wall post?
    pub fn is_free(&self, p: V2, r: f32, upto: usize, skip: usize) -> bool {
        let entities = (0..upto)
            .filter(|&j| j != skip)
            .all(|j| p.distance(self.pos[j]) > r + self.radius[j] + 1e-3);
        entities && self.layout.walls.iter().all(|&w| p.distance(w) > r + WALL_RADIUS + 1e-3)
    }

    /// A uniformly random position in the arena where entity `i` overlaps nothing.
    /// Checks entities with index < `upto` (all of them once the scene is populated).
    pub fn random_free_position(&self, i: usize, upto: usize, rng: &mut impl Rng) -> V2 {
        let r = self.radius[i];
        let lim = 1.0 - r;
        let mut p = V2::ZERO;
        // With 15 small discs in a 2x2 arena a free spot is found in a try or two; the bound
        // only guards against pathological configurations (the last draw is then used).
        for _ in 0..256 {
            p = V2::new(rng.random_range(-lim..lim), rng.random_range(-lim..lim));
            if self.is_free(p, r, upto, i) {
                break;
            }
        }
        p
    }

    /// Rebuild the rapier world from the current state. Called at every reset, so that an
    /// episode depends only on its own seed (no contact caches carried over).
    pub fn rebuild_physics(&mut self) {
        let mut w = PhysicsWorld::new();
        w.gravity = V2::ZERO;
        let p = &mut w.integration_parameters;
        p.dt = DT;
        p.num_solver_iterations = 1;
        p.num_internal_stabilization_iterations = 0;
        p.max_ccd_substeps = 0;
        self.handles.clear();
        for i in 0..self.len() {
            let body = RigidBodyBuilder::dynamic()
                .translation(self.pos[i])
                .linvel(self.vel[i])
                .linear_damping(0.0)
                .can_sleep(false);
            let collider =
                ColliderBuilder::ball(self.radius[i]).mass(1.0).friction(0.0).restitution(0.0);
            let (h, _) = w.insert(body, collider);
            self.handles.push(h);
        }
        if !self.layout.walls.is_empty() || !self.layout.rope.is_empty() {
            let fixed = w.bodies.insert(RigidBodyBuilder::fixed());
            for &p in &self.layout.walls {
                let c = ColliderBuilder::ball(WALL_RADIUS).translation(p).friction(0.0);
                w.colliders.insert_with_parent(c, fixed, &mut w.bodies);
            }
            for &p in &self.layout.rope {
                let c = ColliderBuilder::ball(ROPE_RADIUS).translation(p).sensor(true);
                w.colliders.insert_with_parent(c, fixed, &mut w.bodies);
            }
        }
        self.physics = w;
    }

    /// Advance the physics one step with the forces in `self.force`: MPE's velocity update,
    /// the speed cap of people, rapier's integration and contacts. Entities that left the arena
    /// are reported through `out_of_arena` (their indices), for the scenario to respawn.
    pub fn physics_step(&mut self, out_of_arena: &mut Vec<usize>) {
        out_of_arena.clear();
        for i in 0..self.len() {
            let mut v = VELOCITY_RETENTION * self.vel[i] + self.force[i] * DT;
            let is_guard = i >= 1 && i <= self.n_guards;
            if !is_guard {
                let s = v.length();
                if s > PERSON_MAX_SPEED {
                    v *= PERSON_MAX_SPEED / s;
                }
            }
            self.physics.bodies[self.handles[i]].set_linvel(v, true);
        }
        self.physics.step();
        for i in 0..self.len() {
            let b = &self.physics.bodies[self.handles[i]];
            self.pos[i] = b.translation();
            self.vel[i] = b.linvel();
            if !in_arena(self.pos[i]) {
                out_of_arena.push(i);
            }
        }
        self.t += 1;
    }

    /// Move entity `i` to `p` (with velocity `v`), in our state and in rapier's.
    pub fn teleport(&mut self, i: usize, p: V2, v: V2) {
        self.pos[i] = p;
        self.vel[i] = v;
        let b = &mut self.physics.bodies[self.handles[i]];
        b.set_translation(p, true);
        b.set_linvel(v, true);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_body_reaches_mpe_terminal_speed() {
        // Terminal speed under a constant force F is F dt / (1 - 0.75) = 0.4 F.
        let mut s = Scene::new(0, Layout::default());
        for b in 0..N_BYSTANDERS {
            let i = s.bystander(b);
            s.pos[i] = V2::new(-0.9 + 0.18 * b as f32, 0.9);
        }
        s.pos[VIP] = V2::new(-0.9, -0.9);
        s.rebuild_physics();
        s.force[VIP] = V2::new(0.1, 0.0);
        let mut out = Vec::new();
        for _ in 0..60 {
            s.physics_step(&mut out);
        }
        assert!((s.vel[VIP].x - 0.04).abs() < 1e-4, "{:?}", s.vel[VIP]);
        assert!(s.vel[VIP].y.abs() < 1e-5);
    }

    #[test]
    fn people_are_speed_capped_guards_are_not() {
        let mut s = Scene::new(1, Layout::default());
        for i in 0..s.len() {
            s.pos[i] = V2::new(-0.9 + 0.15 * i as f32, -0.9 + 0.15 * i as f32);
        }
        s.rebuild_physics();
        s.force[VIP] = V2::new(100.0, 0.0);
        s.force[1] = V2::new(5.0, 0.0);
        let mut out = Vec::new();
        for _ in 0..3 {
            s.physics_step(&mut out);
        }
        assert!(s.vel[VIP].length() <= PERSON_MAX_SPEED + 1e-4);
        assert!(s.vel[1].length() > PERSON_MAX_SPEED);
    }
}
