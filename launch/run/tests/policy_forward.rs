//! The actors' plain-Rust policy forward (`bodyguard_actor::policy::Mlp`, no libtorch) against
//! the learner's tch networks, and a checkpoint the learner wrote evaluated through the
//! safetensors reader (`PolicyController`) against the learner's own acting. This test lives
//! in the composition root because it is the one crate that sees both.

use bodyguard_actor::control::Controller;
use bodyguard_actor::policy::{acting_rng, gumbel_softmax, ActingMode, Mlp, PolicyController};
use bodyguard_actor::{VecEnv, VecEnvConfig};
use bodyguard_learner::checkpoint::{self, meta_for};
use bodyguard_learner::maddpg::{with_index, Maddpg};
use bodyguard_learner::nets::StackedMlp;
use bodyguard_learner::ppo::{act_categorical, Mappo};
use bodyguard_shared::{Algo, Critic, NetLayout, TrainConfig, TrainSpec};
use rand::Rng;
use std::path::PathBuf;
use tch::Tensor;

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn the_plain_rust_forward_equals_the_learner_s_networks_on_random_inputs() {
    let mut rng = acting_rng(11);
    for (shared, obs_dim, hidden) in
        [(false, 41, 64), (true, 41, 64), (false, 37, 32), (true, 45, 128)]
    {
        let layout =
            NetLayout { agents: 4, obs_dim, act_dim: 9, hidden, shared, critic: Critic::Q };
        tch::manual_seed(5);
        let net = StackedMlp::new(&layout.actor_tensors());
        let mut mlp = Mlp::new(&layout, 9);
        mlp.load_flat(&net.to_flat());
        for n in [1usize, 3, 32] {
            let obs: Vec<f32> = (0..n * 4 * obs_dim).map(|_| rng.random_range(-3.0..3.0)).collect();
            let mut ours = vec![0.0f32; n * 4 * 9];
            mlp.logits(&obs, &mut ours);
            let x =
                Tensor::of_slice(&obs).reshape(&[n as i64, 4, obs_dim as i64]).permute(&[1, 0, 2]);
            let y = tch::no_grad(|| net.forward(&with_index(&x, &layout)));
            let y = y.permute(&[1, 0, 2]).contiguous();
            let mut theirs = vec![0.0f32; ours.len()];
            let len = theirs.len();
            y.copy_data(&mut theirs, len);
            let err = max_diff(&ours, &theirs);
            assert!(err < 1e-5, "shared {shared}, obs {obs_dim}, hidden {hidden}, n {n}: {err}");
            assert!(theirs.iter().any(|v| v.abs() > 1e-3), "a trivial forward proves nothing");
        }
    }
}

fn temp_run(tag: &str) -> PathBuf {
    tempfile::Builder::new().prefix(&format!("bodyguard-forward-{tag}-")).tempdir().unwrap().keep()
}

/// A fresh MADDPG / MAUPG learner of `cfg` (seeded with its seed), saved as the checkpoint of a
/// temporary run directory named by `tag`.
fn saved_maddpg(cfg: TrainConfig, tag: &str) -> (TrainSpec, Maddpg, PathBuf) {
    let spec = TrainSpec::from_config(&cfg);
    let m = Maddpg::new(spec.layout(), spec.learn.clone(), cfg.seed);
    let run = temp_run(tag);
    checkpoint::save(&run, &m, &meta_for(&spec, &m, 0, 0.0)).unwrap();
    (spec, m, run)
}

fn venv(scenario: usize, onehot: bool) -> VecEnv {
    let mut v = VecEnv::new(&VecEnvConfig {
        scenario,
        num_envs: 3,
        with_guards: true,
        onehot,
        sim: Default::default(),
    });
    v.reset(7, None);
    v
}

#[test]
fn a_maupg_checkpoint_evaluates_through_the_safetensors_reader_as_the_learner_acts() {
    let (spec, m, run) = saved_maddpg(TrainConfig { seed: 3, ..TrainConfig::default() }, "maupg");
    let mut mean = PolicyController::load(&run).unwrap().with_acting(ActingMode::Mean);
    let mut sample = PolicyController::load(&run).unwrap();
    assert_eq!(sample.acting(), ActingMode::Sample, "a policy acts as in training by default");
    assert_eq!(mean.meta.layout(), spec.layout());
    assert!(mean.onehot());
    // The draws come from a generator seeded with the checkpoint's seed.
    let mut rng = acting_rng(3);
    for scenario in 0..4 {
        let mut v = venv(scenario, true);
        for _ in 0..5 {
            let mut ours = vec![0.0f32; 3 * 4 * 9];
            let mut theirs = ours.clone();
            mean.act(&v, &mut ours);
            m.act(v.obs(), None, &mut theirs);
            let err = max_diff(&ours, &theirs);
            assert!(err < 1e-5, "scenario {scenario}: {err}");
            // The Gumbel-softmax draw at temperature 1 over the same logits (softmax is blind
            // to a constant per part, so the log of the learner's softmax stands for them).
            let mut drawn = vec![0.0f32; ours.len()];
            sample.act(&v, &mut drawn);
            let mut expected: Vec<f32> = theirs.iter().map(|p| p.ln()).collect();
            gumbel_softmax(&mut expected, 1.0, &mut rng);
            let err = max_diff(&drawn, &expected);
            assert!(err < 1e-4, "scenario {scenario}: the draw differs by {err}");
            assert!(max_diff(&drawn, &ours) > 1e-2, "a draw equal to the softmax has no noise");
            for part in drawn.chunks(9).flat_map(|a| [&a[..5], &a[5..]]) {
                assert!((part.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{part:?}");
            }
            v.step(&ours);
        }
    }
    std::fs::remove_dir_all(&run).unwrap();
}

#[test]
fn a_mappo_checkpoint_draws_what_the_learner_draws_from_the_same_seed() {
    let cfg = TrainConfig { algo: Algo::Mappo, seed: 4, ..TrainConfig::defaults_for(Algo::Mappo) };
    let spec = TrainSpec::from_config(&cfg);
    let m = Mappo::new(spec.layout(), spec.ppo.clone(), 4);
    let run = temp_run("mappo");
    checkpoint::save(&run, &m, &meta_for(&spec, &m, 0, 0.0)).unwrap();
    let mut policy = PolicyController::load(&run).unwrap();
    assert_eq!(policy.meta.layout(), spec.layout());
    // The controller seeds its draws with the checkpoint's seed.
    let mut rng = acting_rng(4);
    let mut v = venv(2, true);
    for step in 0..20 {
        let mut ours = vec![0.0f32; 3 * 4 * 9];
        let mut theirs = ours.clone();
        let mut logp = vec![0.0f32; 3 * 4];
        policy.act(&v, &mut ours);
        act_categorical(&m.actor, &m.layout, v.obs(), true, &mut rng, &mut theirs, &mut logp);
        assert_eq!(ours, theirs, "step {step}: the draws differ");
        v.step(&ours);
    }
    std::fs::remove_dir_all(&run).unwrap();
}

#[test]
fn a_policy_s_row_does_not_depend_on_the_scenarios_evaluated_before_it() {
    use bodyguard_actor::eval::{evaluate, Evaluee};
    let (_, _, run) = saved_maddpg(TrainConfig { seed: 6, ..TrainConfig::default() }, "reseed");
    let sim = bodyguard_shared::SimConfig { max_steps: 40, ..Default::default() };
    let row = |p: &mut PolicyController, scenario: usize, seed: u64| {
        evaluate(scenario, Evaluee::Policy(p), "policy", 4, seed, &sim)
    };
    let mut p = PolicyController::load(&run).unwrap();
    let alone = row(&mut p, 2, 9);
    let _ = row(&mut p, 0, 9);
    let after = row(&mut p, 2, 9);
    assert_eq!(alone, after, "Street's row after Random Landmark's is Street's row alone");
    // The draws matter (so the equality above is one of the draws): the softmax of the same
    // logits, and another evaluation seed, play other episodes.
    let mut mean = PolicyController::load(&run).unwrap().with_acting(ActingMode::Mean);
    assert_ne!(row(&mut mean, 2, 9).mean_guard_dist, alone.mean_guard_dist);
    assert_ne!(row(&mut p, 2, 10).mean_guard_dist, alone.mean_guard_dist);
    std::fs::remove_dir_all(&run).unwrap();
}

#[test]
fn a_universal_policy_acts_as_on_another_scenario_with_that_scenario_s_one_hot() {
    let (spec, m, run) =
        saved_maddpg(TrainConfig { seed: 5, ..TrainConfig::default() }, "as-scenario");
    let load = || PolicyController::load(&run).unwrap().with_acting(ActingMode::Mean);
    let mut as_pf = load().with_scenario_onehot(3).unwrap();
    assert_eq!(as_pf.as_scenario(), Some(3));
    let mut own = load();
    // On Random Landmark's observations: the learner's actor on the same observations with
    // Pie-in-the-Face's one-hot, not on Random Landmark's own.
    let v = venv(0, true);
    let d = spec.layout().obs_dim;
    let mut obs = v.obs().to_vec();
    for o in obs.chunks_exact_mut(d) {
        o[d - 4..].copy_from_slice(&[0.0, 0.0, 0.0, 1.0]);
    }
    let (mut ours, mut want, mut plain) = (vec![0f32; 108], vec![0f32; 108], vec![0f32; 108]);
    as_pf.act(&v, &mut ours);
    m.act(&obs, None, &mut want);
    own.act(&v, &mut plain);
    assert!(max_diff(&ours, &want) < 1e-5, "{}", max_diff(&ours, &want));
    assert!(max_diff(&ours, &plain) > 1e-4, "the one-hot changed nothing");
    // The environment's observations are left as they were.
    assert_eq!(&v.obs()[d - 4..d], &[1.0, 0.0, 0.0, 0.0]);
    assert!(load().with_scenario_onehot(4).is_err());
    std::fs::remove_dir_all(&run).unwrap();
    // A scenario-specific policy has no one-hot to replace.
    let cfg = TrainConfig { algo: Algo::Maddpg, seed: 5, ..TrainConfig::default() };
    let (_, _, run) = saved_maddpg(cfg, "as-scenario-maddpg");
    let err = PolicyController::load(&run).unwrap().with_scenario_onehot(3).err().unwrap();
    assert_eq!(err, bodyguard_actor::Error::NoOnehot { algo: "maddpg".into() });
    assert!(err.to_string().contains("without the scenario one-hot"), "{err}");
    std::fs::remove_dir_all(&run).unwrap();
}
