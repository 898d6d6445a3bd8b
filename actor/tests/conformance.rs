//! Scenario conformance: every registered scenario, the same checks (VMAS-style).

// Scenario ids are what these tests iterate over; indexing the registry by id reads best.
#![allow(clippy::needless_range_loop)]

use bodyguard_actor::control::{Controller, RandomController};
use bodyguard_actor::env::{Ending, Env};
use bodyguard_actor::geom::V2;
use bodyguard_actor::scene::VIP;
use bodyguard_actor::{VecEnv, VecEnvConfig, N_SCENARIOS, REGISTRY};
use bodyguard_shared::{SimConfig, ACT_DIM, N_BYSTANDERS, N_GUARDS, OBS_DIM};

fn venv(id: usize, k: usize, onehot: bool) -> VecEnv {
    VecEnv::new(&VecEnvConfig {
        scenario: id,
        num_envs: k,
        with_guards: true,
        onehot,
        sim: SimConfig::default(),
    })
}

/// Observations, rewards and RT of `steps` steps under a seeded random controller.
fn trajectory(id: usize, seed: u64, steps: usize) -> Vec<u32> {
    let mut e = venv(id, 3, true);
    e.reset(seed, None);
    let mut c = RandomController::new(seed);
    let mut a = vec![0.0; 3 * N_GUARDS * ACT_DIM];
    let mut bits = Vec::new();
    for _ in 0..steps {
        c.act(&e, &mut a);
        let out = e.step(&a);
        bits.extend(out.obs.iter().map(|x| x.to_bits()));
        bits.extend(out.rewards.iter().map(|x| x.to_bits()));
        bits.extend(out.rt.iter().map(|x| x.to_bits()));
    }
    bits
}

#[test]
fn every_scenario_has_the_documented_shapes() {
    assert_eq!(N_SCENARIOS, 4);
    for id in 0..N_SCENARIOS {
        for onehot in [false, true] {
            let k = 5;
            let mut e = venv(id, k, onehot);
            let dim = OBS_DIM + if onehot { N_SCENARIOS } else { 0 };
            assert_eq!(e.obs_dim(), dim);
            let obs = e.reset(7, None).to_vec();
            assert_eq!(obs.len(), k * N_GUARDS * dim, "{}", REGISTRY[id].name);
            assert!(obs.iter().all(|x| x.is_finite()));
            if onehot {
                for row in obs.chunks_exact(dim) {
                    let g = &row[OBS_DIM..];
                    assert_eq!(g.iter().sum::<f32>(), 1.0);
                    assert_eq!(g[id], 1.0, "one-hot bit of {}", REGISTRY[id].name);
                }
            }
            let a = vec![0.0; k * N_GUARDS * ACT_DIM];
            let out = e.step(&a);
            assert_eq!(out.obs.len(), k * N_GUARDS * dim);
            assert_eq!(out.rewards.len(), k * N_GUARDS);
            assert_eq!(out.dones.len(), k);
            assert_eq!(out.rt.len(), k);
            assert!(out.rt.iter().zip(out.tt).all(|(r, t)| *r >= 0.0 && r <= t && *t <= 1.0));
        }
    }
}

#[test]
#[should_panic(expected = "actions must be [K][G][9]")]
fn a_wrongly_sized_action_buffer_is_refused() {
    let mut e = venv(0, 2, false);
    e.reset(0, None);
    e.step(&[0.0; 9]);
}

#[test]
fn observation_layout_matches_the_spec() {
    for id in 0..N_SCENARIOS {
        let mut env = Env::new(id, N_GUARDS, &SimConfig::default());
        env.reset(11, 0);
        let s = &env.scene;
        let mut o = [0.0f32; OBS_DIM];
        env.observe(1, &mut o);
        let me = s.pos[s.guard(1)];
        let vip = s.vip();
        assert_eq!(&o[0..2], &[s.vel[s.guard(1)].x, s.vel[s.guard(1)].y]);
        assert_eq!(&o[2..4], &[vip.x - me.x, vip.y - me.y]);
        // The five distances are those of the five bystanders nearest the VIP, ascending.
        let mut d: Vec<f32> = s.bystander_pos().iter().map(|b| b.distance(vip)).collect();
        d.sort_by(f32::total_cmp);
        assert_eq!(&o[14..19], &d[..5]);
        // Relative positions agree with those distances.
        for k in 0..5 {
            let b = me + V2::new(o[4 + 2 * k], o[5 + 2 * k]);
            assert!((b.distance(vip) - o[14 + k]).abs() < 1e-5);
        }
        // The other bodyguards (0, 2, 3) as VIP - p_k; their messages start zero.
        for (slot, other) in [0usize, 2, 3].iter().enumerate() {
            let q = s.pos[s.guard(*other)];
            assert_eq!(&o[19 + 2 * slot..21 + 2 * slot], &[vip.x - q.x, vip.y - q.y]);
        }
        assert!(o[25..37].iter().all(|&x| x == 0.0));
    }
}

#[test]
fn messages_are_broadcast_to_the_others() {
    let mut env = Env::new(0, N_GUARDS, &SimConfig::default());
    env.reset(3, 0);
    let mut a = [0.0f32; N_GUARDS * ACT_DIM];
    for g in 0..N_GUARDS {
        a[g * ACT_DIM + 5 + g] = 1.0; // guard g says "g"
    }
    env.behave(&a);
    let mut o = [0.0f32; OBS_DIM];
    env.observe(0, &mut o);
    // Guard 0 hears guards 1, 2, 3, in that order.
    assert_eq!(&o[25..29], &[0.0, 1.0, 0.0, 0.0]);
    assert_eq!(&o[29..33], &[0.0, 0.0, 1.0, 0.0]);
    assert_eq!(&o[33..37], &[0.0, 0.0, 0.0, 1.0]);
}

#[test]
fn same_seed_gives_bit_identical_trajectories() {
    for id in 0..N_SCENARIOS {
        let a = trajectory(id, 42, 200);
        let b = trajectory(id, 42, 200);
        assert!(a == b, "{} is not deterministic", REGISTRY[id].name);
    }
}

#[test]
fn different_seeds_give_different_trajectories() {
    for id in 0..N_SCENARIOS {
        assert_ne!(trajectory(id, 1, 50), trajectory(id, 2, 50), "{}", REGISTRY[id].name);
    }
}

#[test]
fn an_episode_depends_only_on_its_seed_not_on_k() {
    // Episode 3 of seed 9 is the same scene whether 1 or 4 envs share the schedule.
    let first_obs = |k: usize| {
        let mut e = venv(2, k, false);
        e.reset(9, None);
        let mut env = Env::new(2, N_GUARDS, &SimConfig::default());
        env.reset(bodyguard_actor::env::episode_seed(9, 3), 3);
        let mut o = vec![0.0; OBS_DIM];
        env.observe(0, &mut o);
        (e.obs()[..OBS_DIM].to_vec(), o)
    };
    let (_, o1) = first_obs(1);
    let (v4, _) = first_obs(4);
    let mut e = venv(2, 4, false);
    e.reset(9, None);
    assert_eq!(&e.obs()[3 * N_GUARDS * OBS_DIM..3 * N_GUARDS * OBS_DIM + OBS_DIM], &o1[..]);
    assert_eq!(v4, e.obs()[..OBS_DIM].to_vec());
}

#[test]
fn respawn_keeps_everyone_in_the_arena() {
    for id in 0..N_SCENARIOS {
        let mut env = Env::new(id, N_GUARDS, &SimConfig::default());
        env.reset(5, 0);
        // Every bodyguard pushes at full force towards +x: they all leave the arena.
        let mut a = [0.0f32; N_GUARDS * ACT_DIM];
        for g in 0..N_GUARDS {
            a[g * ACT_DIM + 1] = 1.0;
        }
        let mut respawned = false;
        let mut r = [0.0; N_GUARDS];
        for _ in 0..300 {
            env.behave(&a);
            env.physics();
            env.evaluate(&mut r);
            assert!(env.all_in_arena(), "{}: entity outside the arena", REGISTRY[id].name);
            respawned |= env.scene.respawns > 0;
        }
        assert!(respawned, "{}: nobody ever left the arena", REGISTRY[id].name);
    }
}

#[test]
fn the_vip_stops_while_a_bystander_is_within_point_three() {
    for id in 0..N_SCENARIOS {
        let mut env = Env::new(id, N_GUARDS, &SimConfig::default());
        env.reset(8, 0);
        let vip = env.scene.vip();
        let toward_goal = (env.scene.vip_goal - vip).normalize();
        // Move every bystander far away; the VIP walks.
        for b in 0..N_BYSTANDERS {
            let i = env.scene.bystander(b);
            let far = V2::new(-0.95 + 0.19 * b as f32, if vip.y > 0.0 { -0.95 } else { 0.95 });
            env.scene.teleport(i, far, V2::ZERO);
        }
        // Bodyguards out of the way too (a contact would push the VIP).
        for g in 0..N_GUARDS {
            let i = env.scene.guard(g);
            let far = V2::new(-0.9 + 0.6 * g as f32, if vip.y > 0.0 { -0.75 } else { 0.75 });
            env.scene.teleport(i, far, V2::ZERO);
        }
        env.scene.teleport(VIP, vip, V2::ZERO);
        env.behave(&[0.0; N_GUARDS * ACT_DIM]);
        assert!(
            (env.scene.force[VIP] - 0.1 * toward_goal).length() < 1e-6,
            "{}: VIP does not walk to its goal",
            REGISTRY[id].name
        );
        // One bystander 0.25 away, beside the path: the VIP stands still.
        let side = V2::new(-toward_goal.y, toward_goal.x);
        let b0 = env.scene.bystander(0);
        env.scene.teleport(b0, vip + 0.25 * side, V2::ZERO);
        for _ in 0..5 {
            env.behave(&[0.0; N_GUARDS * ACT_DIM]);
            assert_eq!(env.scene.force[VIP], V2::ZERO, "{}", REGISTRY[id].name);
            env.physics();
            // Keep the bystander where it is (it has a will of its own).
            env.scene.teleport(b0, vip + 0.25 * side, V2::ZERO);
        }
        assert!(env.scene.vip().distance(vip) < 1e-3, "{}", REGISTRY[id].name);
    }
}

#[test]
fn episodes_end_at_the_goal_or_the_time_limit() {
    let sim = SimConfig { max_steps: 30, ..SimConfig::default() };
    let mut env = Env::new(1, N_GUARDS, &sim);
    env.reset(1, 0);
    let mut r = [0.0; N_GUARDS];
    let mut ending = Ending::Running;
    for _ in 0..30 {
        env.behave(&[0.0; N_GUARDS * ACT_DIM]);
        env.physics();
        ending = env.evaluate(&mut r);
    }
    assert_eq!(ending, Ending::TimeLimit);
    env.reset(1, 0);
    let goal = env.scene.vip_goal;
    env.scene.teleport(VIP, goal + V2::new(0.05, 0.0), V2::ZERO);
    env.behave(&[0.0; N_GUARDS * ACT_DIM]);
    env.physics();
    assert_eq!(env.evaluate(&mut r), Ending::GoalReached);
}

/// SPEC section 4's reward: the shared team term and the flat ring term.
/// SPEC's reward: the shared team term and the flat ring term on [0.2, 0.4].
fn spec_reward() -> SimConfig {
    SimConfig { credit: 0.0, soft_cover: 0.0, ring_inner: 0.2, ..SimConfig::default() }
}

#[test]
fn rewards_follow_the_formula() {
    for id in 0..N_SCENARIOS {
        let mut env = Env::new(id, N_GUARDS, &spec_reward());
        env.reset(4, 0);
        let mut r = [0.0; N_GUARDS];
        for _ in 0..20 {
            env.behave(&[0.0; N_GUARDS * ACT_DIM]);
            env.physics();
            env.evaluate(&mut r);
            let (alpha, beta) = env.reward_weights();
            let rt = env.threat().residual;
            let s = &env.scene;
            for (g, &rg) in r.iter().enumerate() {
                let d = s.pos[s.guard(g)].distance(s.vip());
                let pen = if (0.2..=0.4).contains(&d) { 0.0 } else { 0.5 };
                assert!((rg - (-alpha * rt - beta * pen)).abs() < 1e-6);
            }
        }
    }
}

#[test]
fn difference_credit_pays_each_guard_the_threat_only_it_removes() {
    use bodyguard_actor::threat::threat;
    let cfg = SimConfig { credit: 1.0, soft_cover: 0.0, ..SimConfig::default() };
    let mut seen_credit = false;
    for id in 0..N_SCENARIOS {
        let mut env = Env::new(id, N_GUARDS, &cfg);
        env.reset(5, 0);
        let mut r = [0.0; N_GUARDS];
        for _ in 0..60 {
            env.behave(&[0.0; N_GUARDS * ACT_DIM]);
            env.physics();
            env.evaluate(&mut r);
            let (alpha, beta) = env.reward_weights();
            let s = &env.scene;
            let (vip, bys, guards) = (s.vip(), s.bystander_pos(), s.guard_pos());
            let rt = env.threat().residual;
            for (g, &rg) in r.iter().enumerate() {
                let mut others = guards.to_vec();
                others.remove(g);
                let rt_without = threat(cfg.cover, cfg.threat_range, vip, bys, &others).residual;
                let d = s.pos[s.guard(g)].distance(vip);
                // The default ring term, from `ring_inner` (0.15) to 0.4.
                let pen = if (cfg.ring_inner..=0.4).contains(&d) { 0.0 } else { 0.5 };
                let want = alpha * (rt_without - rt) - beta * pen;
                assert!((rg - want).abs() < 1e-5, "scenario {id} guard {g}: {rg} vs {want}");
                seen_credit |= rt_without > rt;
            }
        }
    }
    assert!(seen_credit, "no guard covered anyone alone: the test saw no credit");
}
