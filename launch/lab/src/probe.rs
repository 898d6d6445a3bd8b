//! `bodyguard experiment probe`: what a trained MADDPG / MAUPG critic makes of QLB's actions.
//!
//! An open question of the learning work: the off-policy learner holds the ring and screens little, even
//! with QLB's transitions in its replay buffer and a reward under which QLB's return is far
//! better. Is it the critic (it does not value QLB's moves above the policy's own) or the
//! deterministic policy gradient (it does, but `dQ/da` at the policy's action does not lead
//! there)? At the states of a few episodes, driven by QLB or by the policy itself, the probe
//! compares, per guard, the value its actor ascends at three movements: the policy's own (the
//! softmax of its logits, as evaluated), QLB's, and a uniformly random one-hot move, the others'
//! actions being the driver's; and it measures the cosine between the actor's ascent direction
//! and the step towards QLB's movement ([`bodyguard_learner::maddpg::Maddpg::probe`]).
//!
//! A critic's `Q_i(s, a)` values acting `a` now and following the current policy afterwards,
//! so a QLB move that pays in QLB's hands need not beat the policy's own move in the policy's
//! hands: the probe reads the learner's own view (ranking and gradient), not the truth.

use anyhow::{bail, Context, Result};
use bodyguard_actor::control::{Controller, QlbController, RandomController};
use bodyguard_actor::env::{Env, VecEnv, VecEnvConfig};
use bodyguard_actor::scenario::{parse_scenarios, REGISTRY};
use bodyguard_learner::checkpoint;
use bodyguard_learner::maddpg::Maddpg;
use bodyguard_shared::{TrainConfig, TrainSpec, ACT_DIM, MOVE_DIM};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::path::PathBuf;
use tch::{Kind, Tensor};

/// Who acts in the probed episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Driver {
    /// QLB: the states (and the others' actions) a demonstrator visits.
    Qlb,
    /// The policy, deterministic: the states it visits when evaluated.
    Policy,
}

impl Driver {
    /// `qlb`, `policy` or `both`.
    pub fn parse_list(s: &str) -> Result<Vec<Driver>> {
        match s {
            "qlb" => Ok(vec![Driver::Qlb]),
            "policy" => Ok(vec![Driver::Policy]),
            "both" => Ok(vec![Driver::Qlb, Driver::Policy]),
            _ => bail!("unknown driver `{s}`: expected qlb, policy or both"),
        }
    }
}

impl std::fmt::Display for Driver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Driver::Qlb => "qlb",
            Driver::Policy => "policy",
        })
    }
}

/// What to probe.
pub struct ProbeArgs {
    /// Run directory (its config.toml and latest checkpoint).
    pub run: PathBuf,
    /// Scenarios (`None`: the run's).
    pub scenarios: Option<String>,
    /// Episodes per scenario and driver (played at once).
    pub episodes: u64,
    /// Episode seed.
    pub seed: u64,
    /// Who acts.
    pub drivers: Vec<Driver>,
    /// Probe every this many steps of each episode.
    pub every: u64,
    /// Steps of the Monte Carlo check of the critic's ranking (0: none).
    pub mc_horizon: u64,
    /// The Monte Carlo check takes every guard at every this many steps of each episode
    /// (a multiple of `every`).
    pub mc_every: u64,
}

/// One scenario and driver: means over the probed guard-steps.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeRow {
    /// Scenario name.
    pub scenario: String,
    /// Who acted.
    pub driver: Driver,
    /// Guard-steps probed.
    pub samples: u64,
    /// Share of guard-steps where the critic values QLB's move above the policy's own.
    pub prefer_qlb: f64,
    /// Mean of Q(QLB's move) - Q(the policy's move).
    pub dq_qlb: f64,
    /// Share where it values a random one-hot move above the policy's own.
    pub prefer_random: f64,
    /// Mean of Q(random move) - Q(the policy's move).
    pub dq_random: f64,
    /// Share where the actor's ascent direction points towards QLB's move (cosine > 0).
    pub towards_qlb: f64,
    /// Mean cosine between the ascent direction and the step towards QLB's move.
    pub cos_qlb: f64,
    /// Share where the critic prefers QLB's move and the gradient points towards it.
    pub prefer_and_towards: f64,
    /// Mean value at the policy's own action (the scale of the differences).
    pub q_pi: f64,
    /// Monte Carlo check: guard-steps checked (0: none).
    pub mc_samples: u64,
    /// Share of them where QLB's move truly pays more (Monte Carlo, the policy acting after).
    pub mc_qlb_better: f64,
    /// Mean true Q(QLB's move) - Q(the policy's move), in the critic's units.
    pub mc_dq_qlb: f64,
    /// 95% CI half-width of `mc_dq_qlb` (over the guard-steps).
    pub mc_dq_ci: f64,
    /// Correlation of two Monte Carlo estimates with independent exploration noise (how well
    /// one guard-step's true difference is known; `mc_dq_qlb` is their mean).
    pub mc_reliability: f64,
    /// Mean of the critic's Q(QLB's move) - Q(the policy's move) on the same guard-steps.
    pub mc_dq_critic: f64,
    /// Share where the critic's difference has the sign of the true one.
    pub mc_sign_agree: f64,
    /// Pearson correlation of the critic's and the true differences.
    pub mc_corr: f64,
}

#[derive(Default)]
struct Sums {
    n: u64,
    prefer_qlb: u64,
    dq_qlb: f64,
    prefer_random: u64,
    dq_random: f64,
    towards: u64,
    cos: f64,
    both: u64,
    q_pi: f64,
}

impl Sums {
    fn add(&mut self, p: &bodyguard_learner::maddpg::CriticProbe) {
        let v = |t: &Tensor| Vec::<f32>::from(t.reshape(&[-1]).to_kind(Kind::Float));
        let (dq, dr, cos, q) = (v(&p.dq_alt), v(&p.dq_other), v(&p.cos_alt), v(&p.q_pi));
        for i in 0..dq.len() {
            self.n += 1;
            self.prefer_qlb += u64::from(dq[i] > 0.0);
            self.dq_qlb += f64::from(dq[i]);
            self.prefer_random += u64::from(dr[i] > 0.0);
            self.dq_random += f64::from(dr[i]);
            self.towards += u64::from(cos[i] > 0.0);
            self.cos += f64::from(cos[i]);
            self.both += u64::from(dq[i] > 0.0 && cos[i] > 0.0);
            self.q_pi += f64::from(q[i]);
        }
    }

    fn row(
        &self,
        scenario: &str,
        driver: Driver,
        pairs: &[Pair],
        t1: &[f64],
        t2: &[f64],
    ) -> ProbeRow {
        let n = self.n.max(1) as f64;
        let critic: Vec<f64> = pairs.iter().map(|p| f64::from(p.dq_critic)).collect();
        let truth: Vec<f64> = t1.iter().zip(t2).map(|(a, b)| 0.5 * (a + b)).collect();
        let truth = &truth[..];
        let m = truth.len().max(1) as f64;
        let mean = |x: &[f64]| x.iter().sum::<f64>() / m;
        let (mt, mc) = (mean(truth), mean(&critic));
        let var = |x: &[f64], mx: f64| x.iter().map(|v| (v - mx).powi(2)).sum::<f64>();
        let corr = |x: &[f64], y: &[f64]| {
            let (mx, my) = (mean(x), mean(y));
            let cov: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
            cov / (var(x, mx) * var(y, my)).sqrt().max(1e-30)
        };
        let sd = (var(truth, mt) / (m - 1.0).max(1.0)).sqrt();
        ProbeRow {
            mc_samples: truth.len() as u64,
            mc_dq_ci: 1.96 * sd / m.sqrt(),
            mc_reliability: corr(t1, t2),
            mc_qlb_better: truth.iter().filter(|&&t| t > 0.0).count() as f64 / m,
            mc_dq_qlb: mt,
            mc_dq_critic: mc,
            mc_sign_agree: truth
                .iter()
                .zip(&critic)
                .filter(|(t, c)| (**t > 0.0) == (**c > 0.0))
                .count() as f64
                / m,
            mc_corr: corr(truth, &critic),
            scenario: scenario.to_string(),
            driver,
            samples: self.n,
            prefer_qlb: self.prefer_qlb as f64 / n,
            dq_qlb: self.dq_qlb / n,
            prefer_random: self.prefer_random as f64 / n,
            dq_random: self.dq_random / n,
            towards_qlb: self.towards as f64 / n,
            cos_qlb: self.cos / n,
            prefer_and_towards: self.both as f64 / n,
            q_pi: self.q_pi / n,
        }
    }
}

/// Load the run's learner (critics included) and probe it on every scenario and driver.
pub fn probe(a: &ProbeArgs) -> Result<Vec<ProbeRow>> {
    if a.episodes == 0 || a.every == 0 || a.mc_every == 0 {
        bail!("--episodes, --every and --mc-every must be at least 1");
    }
    if !a.mc_every.is_multiple_of(a.every) {
        bail!("--mc-every ({}) must be a multiple of --every ({})", a.mc_every, a.every);
    }
    let cfg_path = a.run.join("config.toml");
    let cfg = TrainConfig::load(&cfg_path)
        .with_context(|| format!("cannot probe {}: no readable config.toml", a.run.display()))?;
    if cfg.algo.on_policy() {
        bail!(
            "cannot probe {}: it is a {} run, whose value function V(s) takes no action; the probe \
             reads MADDPG / MAUPG critics Q(s, a)",
            a.run.display(),
            cfg.algo
        );
    }
    let spec = TrainSpec::from_config(&cfg);
    bodyguard_learner::init_torch_threads();
    let mut m = Maddpg::new(spec.layout(), spec.learn.clone(), 0);
    let meta = checkpoint::resume(&a.run, &mut m)
        .with_context(|| format!("cannot probe {}", a.run.display()))?;
    let scenarios = match &a.scenarios {
        Some(s) => parse_scenarios(s)?,
        None => cfg.scenarios.ids().to_vec(),
    };
    let mut rows = Vec::new();
    for &id in &scenarios {
        for &driver in &a.drivers {
            let (sums, pairs, taken) =
                probe_scenario(&m, &meta.sim, spec.algo.onehot(), id, driver, a)?;
            // Two estimates with independent exploration noise: their mean is the truth, their
            // agreement says how far one estimate can be trusted.
            let t1 = monte_carlo(&m, &meta.sim, id, a, &pairs, &taken, a.seed)?;
            let t2 = monte_carlo(&m, &meta.sim, id, a, &pairs, &taken, a.seed ^ 0x5eed)?;
            rows.push(sums.row(REGISTRY[id].name, driver, &pairs, &t1, &t2));
        }
    }
    Ok(rows)
}

/// One guard-step whose critic ranking the Monte Carlo check tests.
struct Pair {
    /// Episode (env index) and step.
    e: usize,
    t: usize,
    /// The guard.
    i: usize,
    /// Branch A: the driver's team action with guard i acting the policy's own action.
    a: Vec<f32>,
    /// Branch B: the same with guard i moving as QLB (its message the policy's).
    b: Vec<f32>,
    /// The critic's Q(B) - Q(A).
    dq_critic: f32,
    /// The team's observations at (e, t), which the replay must reach.
    obs: Vec<f32>,
}

fn probe_scenario(
    m: &Maddpg,
    sim: &bodyguard_shared::SimConfig,
    onehot: bool,
    scenario: usize,
    driver: Driver,
    a: &ProbeArgs,
) -> Result<(Sums, Vec<Pair>, Vec<Vec<f32>>)> {
    let k = a.episodes as usize;
    let mut v = VecEnv::new(&VecEnvConfig {
        scenario,
        num_envs: k,
        with_guards: true,
        onehot,
        sim: sim.clone(),
    });
    v.reset(a.seed, Some(a.episodes));
    let (g, d) = (v.n_guards(), v.obs_dim());
    if d != m.layout.obs_dim {
        bail!("the run's networks take {} observations, the scenario gives {d}", m.layout.obs_dim);
    }
    let qlb = QlbController::new(sim);
    let mut random = RandomController::new(a.seed);
    let span = g * ACT_DIM;
    let (mut pol, mut alt, mut rnd) =
        (vec![0.0; k * span], vec![0.0; k * span], vec![0.0; k * span]);
    let mut demo = vec![0.0; k * span];
    let mut sums = Sums::default();
    let mut pairs = Vec::new();
    // Per episode, the driver's actions of every step (the Monte Carlo branches replay them).
    let mut taken: Vec<Vec<f32>> = vec![Vec::new(); k];
    let (mut obs, mut team, mut qlb_rows, mut other) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut t = 0usize;
    while (0..k).any(|e| v.is_active(e)) {
        m.act(v.obs(), None, &mut pol);
        // QLB drives as a demonstrator writes its actions (message zero); guard i's
        // alternative is QLB's movement with the policy's message.
        qlb.act_first(&v, k, &mut demo);
        alt.copy_from_slice(&demo);
        for (q, p) in alt.chunks_exact_mut(ACT_DIM).zip(pol.chunks_exact(ACT_DIM)) {
            q[MOVE_DIM..].copy_from_slice(&p[MOVE_DIM..]);
        }
        let acting = match driver {
            Driver::Qlb => &demo,
            Driver::Policy => &pol,
        };
        let live: Vec<usize> = (0..k).filter(|&e| v.is_active(e)).collect();
        for &e in &live {
            taken[e].extend_from_slice(&acting[e * span..(e + 1) * span]);
        }
        if (t as u64).is_multiple_of(a.every) {
            random.act(&v, &mut rnd);
            for r in rnd.chunks_exact_mut(ACT_DIM).zip(pol.chunks_exact(ACT_DIM)) {
                r.0[MOVE_DIM..].copy_from_slice(&r.1[MOVE_DIM..]);
            }
            for x in [&mut obs, &mut team, &mut qlb_rows, &mut other] {
                x.clear();
            }
            for &e in &live {
                obs.extend_from_slice(&v.obs()[e * g * d..(e + 1) * g * d]);
                team.extend_from_slice(&acting[e * span..(e + 1) * span]);
                qlb_rows.extend_from_slice(&alt[e * span..(e + 1) * span]);
                other.extend_from_slice(&rnd[e * span..(e + 1) * span]);
            }
            let b = live.len() as i64;
            let t3 = |x: &[f32], w: usize| Tensor::of_slice(x).reshape(&[b, g as i64, w as i64]);
            let w = ACT_DIM;
            let p = m.probe(&t3(&obs, d), &t3(&team, w), &t3(&qlb_rows, w), &t3(&other, w));
            sums.add(&p);
            if a.mc_horizon > 0 && (t as u64).is_multiple_of(a.mc_every) {
                let dq = Vec::<f32>::from(p.dq_alt.reshape(&[-1])); // [agents][rows]
                for (row, &e) in live.iter().enumerate() {
                    for i in 0..g {
                        let base = &acting[e * span..(e + 1) * span];
                        let (mut pa, mut pb) = (base.to_vec(), base.to_vec());
                        let own = e * span + i * ACT_DIM..e * span + (i + 1) * ACT_DIM;
                        pa[i * ACT_DIM..(i + 1) * ACT_DIM].copy_from_slice(&pol[own.clone()]);
                        pb[i * ACT_DIM..(i + 1) * ACT_DIM].copy_from_slice(&alt[own]);
                        pairs.push(Pair {
                            e,
                            t,
                            i,
                            a: pa,
                            b: pb,
                            dq_critic: dq[i * live.len() + row],
                            obs: v.obs()[e * g * d..(e + 1) * g * d].to_vec(),
                        });
                    }
                }
            }
        }
        v.step(acting);
        t += 1;
    }
    Ok((sums, pairs, taken))
}

/// One guard's action `p` (the policy's softmax probabilities, per part) turned into its
/// Gumbel-softmax sample with noise `g`: `softmax((ln p + g) / tau)` per part, which is
/// `softmax((logits + g) / tau)` (ln p is the logits less a constant per part).
fn explore(p: &mut [f32], g: &[f32], tau: f32) {
    for part in [0..MOVE_DIM, MOVE_DIM..ACT_DIM] {
        let y: Vec<f32> = part.clone().map(|c| (p[c].max(1e-30).ln() + g[c]) / tau).collect();
        let mx = y.iter().copied().fold(f32::MIN, f32::max);
        let z: f32 = y.iter().map(|v| (v - mx).exp()).sum();
        for (c, v) in part.zip(&y) {
            p[c] = (v - mx).exp() / z;
        }
    }
}

/// Gumbel(0, 1) noise.
fn gumbel(rng: &mut StdRng) -> f32 {
    let u: f32 = rng.random_range(1e-7f32..1.0);
    -(-u.ln()).ln()
}

/// The truth the critic estimates, by Monte Carlo: for each pair, replay its episode to step
/// t with the driver's actions, take the two branches' team actions there, then let the policy
/// act (exploring as the critics' targets assume: Gumbel-softmax at the run's temperature) for
/// `horizon` steps, the two branches with the same noise; the result is guard i's discounted
/// reward of branch B minus branch A, times the run's reward scale (the critic's units).
fn monte_carlo(
    m: &Maddpg,
    sim: &bodyguard_shared::SimConfig,
    scenario: usize,
    a: &ProbeArgs,
    pairs: &[Pair],
    taken: &[Vec<f32>],
    noise_seed: u64,
) -> Result<Vec<f64>> {
    let g = bodyguard_shared::N_GUARDS;
    let span = g * ACT_DIM;
    let d = m.layout.obs_dim;
    let (gamma, scale, tau) = (m.cfg.gamma, m.cfg.reward_scale, m.cfg.gumbel_temperature as f32);
    let n = 2 * pairs.len();
    let mut envs: Vec<Env> = (0..n).map(|_| Env::new(scenario, g, sim)).collect();
    let mut rewards = vec![0.0f32; g];
    let mut seen = vec![0.0f32; g * d];
    // Replay each pair's episode to its step t (both branches), then take the branch actions.
    for (j, env) in envs.iter_mut().enumerate() {
        let p = &pairs[j / 2];
        env.reset(sim.scene_seed(a.seed, p.e as u64), p.e as u64);
        for s in 0..p.t {
            env.behave(&taken[p.e][s * span..(s + 1) * span]);
            env.physics();
            env.evaluate(&mut rewards);
        }
        for i in 0..g {
            env.observe(i, &mut seen[i * d..(i + 1) * d]);
        }
        if seen != p.obs {
            bail!(
                "the replay of episode {} did not reach its step {} (simulator not deterministic?)",
                p.e,
                p.t
            );
        }
    }
    let mut ret = vec![0.0f64; n];
    let mut live = vec![true; n];
    let step = |env: &mut Env, act: &[f32], rewards: &mut [f32]| {
        env.behave(act);
        env.physics();
        env.evaluate(rewards)
    };
    for (j, env) in envs.iter_mut().enumerate() {
        let p = &pairs[j / 2];
        let act = if j % 2 == 0 { &p.a } else { &p.b };
        let end = step(env, act, &mut rewards);
        ret[j] = f64::from(rewards[p.i]);
        live[j] = end == bodyguard_actor::Ending::Running;
    }
    let mut rngs: Vec<StdRng> =
        (0..pairs.len()).map(|q| StdRng::seed_from_u64(noise_seed ^ ((q as u64) << 20))).collect();
    let (mut obs, mut probs, mut noise) =
        (vec![0.0f32; n * g * d], vec![0.0f32; n * span], vec![0.0f32; span]);
    let mut disc = 1.0;
    for _ in 1..a.mc_horizon {
        disc *= gamma;
        if !live.iter().any(|&l| l) {
            break;
        }
        for (j, env) in envs.iter().enumerate() {
            for i in 0..g {
                env.observe(i, &mut obs[(j * g + i) * d..(j * g + i + 1) * d]);
            }
        }
        m.act(&obs, None, &mut probs);
        for (q, rng) in rngs.iter_mut().enumerate() {
            noise.iter_mut().for_each(|x| *x = gumbel(rng));
            for j in [2 * q, 2 * q + 1] {
                let pr = &mut probs[j * span..(j + 1) * span];
                for (act, nz) in pr.chunks_exact_mut(ACT_DIM).zip(noise.chunks_exact(ACT_DIM)) {
                    explore(act, nz, tau);
                }
            }
        }
        for (j, env) in envs.iter_mut().enumerate() {
            if !live[j] {
                continue;
            }
            let end = step(env, &probs[j * span..(j + 1) * span], &mut rewards);
            ret[j] += disc * f64::from(rewards[pairs[j / 2].i]);
            live[j] = end == bodyguard_actor::Ending::Running;
        }
    }
    Ok((0..pairs.len()).map(|q| scale * (ret[2 * q + 1] - ret[2 * q])).collect())
}

/// The rows as a terminal table.
pub fn table(rows: &[ProbeRow]) -> String {
    let header = [
        "scenario",
        "driver",
        "guard-steps",
        "prefers QLB's move",
        "mean dQ (QLB)",
        "prefers a random move",
        "mean dQ (random)",
        "gradient towards QLB",
        "mean cos",
        "both",
        "mean Q",
        "MC guard-steps",
        "MC: QLB's move pays more",
        "MC mean dQ",
        "critic mean dQ",
        "signs agree",
        "corr",
        "MC reliability",
    ];
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.scenario.clone(),
                r.driver.to_string(),
                r.samples.to_string(),
                format!("{:.2}", r.prefer_qlb),
                format!("{:+.4}", r.dq_qlb),
                format!("{:.2}", r.prefer_random),
                format!("{:+.4}", r.dq_random),
                format!("{:.2}", r.towards_qlb),
                format!("{:+.2}", r.cos_qlb),
                format!("{:.2}", r.prefer_and_towards),
                format!("{:.2}", r.q_pi),
                r.mc_samples.to_string(),
                format!("{:.2}", r.mc_qlb_better),
                format!("{:+.4} ± {:.4}", r.mc_dq_qlb, r.mc_dq_ci),
                format!("{:+.4}", r.mc_dq_critic),
                format!("{:.2}", r.mc_sign_agree),
                format!("{:+.2}", r.mc_corr),
                format!("{:+.2}", r.mc_reliability),
            ]
        })
        .collect();
    bodyguard_run::table::render(&header, &cells)
}

#[cfg(test)]
mod tests {
    use super::*;
    use bodyguard_shared::{Algo, LearnConfig};

    fn fresh(scenario: &str) -> (Maddpg, bodyguard_shared::SimConfig, usize) {
        let cfg = TrainConfig {
            algo: Algo::Maddpg,
            scenarios: scenario.parse().unwrap(),
            learn: LearnConfig { hidden: 16, ..LearnConfig::default() },
            ..TrainConfig::default()
        };
        let spec = TrainSpec::from_config(&cfg);
        let id = parse_scenarios(scenario).unwrap()[0];
        (Maddpg::new(spec.layout(), spec.learn.clone(), 3), cfg.sim, id)
    }

    fn args(driver: Driver) -> ProbeArgs {
        ProbeArgs {
            run: PathBuf::new(),
            scenarios: None,
            episodes: 2,
            seed: 4,
            drivers: vec![driver],
            every: 25,
            mc_horizon: 15,
            mc_every: 125,
        }
    }

    #[test]
    fn exploring_with_no_noise_at_temperature_one_is_the_policy_and_noise_can_flip_it() {
        let p0 = [0.5f32, 0.2, 0.1, 0.1, 0.1, 0.7, 0.1, 0.1, 0.1];
        let mut p = p0;
        explore(&mut p, &[0.0; ACT_DIM], 1.0);
        assert!(p.iter().zip(&p0).all(|(a, b)| (a - b).abs() < 1e-6), "{p:?}");
        let mut g = [0.0f32; ACT_DIM];
        (g[4], g[8]) = (20.0, 20.0);
        explore(&mut p, &g, 1.0);
        assert!(p[4] > 0.999 && p[8] > 0.999, "{p:?}");
    }

    #[test]
    fn the_monte_carlo_branches_differ_only_by_the_branch_action() {
        let (m, sim, id) = fresh("street");
        for driver in [Driver::Qlb, Driver::Policy] {
            let a = args(driver);
            let (sums, mut pairs, taken) = probe_scenario(&m, &sim, false, id, driver, &a).unwrap();
            // 2 episodes of 500 steps (or fewer) probed every 25 steps, 4 guards.
            assert!(sums.n > 0 && sums.n <= 2 * 20 * 4, "{}", sums.n);
            assert!(!pairs.is_empty() && pairs.len() <= 2 * 4 * 4, "{}", pairs.len());
            assert!(pairs.iter().all(|p| p.t % 125 == 0 && p.a != p.b));
            let truth = monte_carlo(&m, &sim, id, &a, &pairs, &taken, 1).unwrap();
            assert!(truth.iter().any(|&t| t != 0.0), "some moves change what follows");
            // The same action in both branches: replayed to the same state, the same noise after.
            for p in &mut pairs {
                p.b = p.a.clone();
            }
            let same = monte_carlo(&m, &sim, id, &a, &pairs, &taken, 1).unwrap();
            assert!(same.iter().all(|&t| t == 0.0), "{same:?}");
            // A replay that cannot reach the probed state is an error, not a number.
            pairs[0].obs[0] += 1.0;
            let err = monte_carlo(&m, &sim, id, &a, &pairs, &taken, 1).unwrap_err().to_string();
            assert!(err.contains("did not reach"), "{err}");
        }
    }
}
