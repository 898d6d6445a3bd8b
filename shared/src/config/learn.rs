//! `[learn]`: MADDPG and MAUPG's hyper-parameters (and `hidden` for every algorithm).

use super::*;

/// Number format of the learner's matrix products. The default stays fp32 until bf16 has
/// been shown to learn no worse (that needs a CPU with bf16 hardware; the book's Performance page).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// fp32 everywhere.
    #[default]
    Fp32,
    /// Mixed precision: bf16 matrix products; fp32 master weights, Adam moments, losses and
    /// targets; fp32 checkpoints.
    Bf16,
    /// bf16 where the CPU has native bf16 arithmetic (AVX512-BF16 or AMX) and libtorch's
    /// bf16 products are measured faster at start, fp32 otherwise. The launcher resolves it
    /// once and records the choice in the run's config.toml.
    Auto,
}

/// `[learn.bc_policy]`: a frozen actor of another run, the cloning teacher of `scenarios`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcPolicy {
    /// The teacher's run directory (its latest checkpoint's actor is loaded; the run's
    /// config.toml records the absolute path).
    pub checkpoint: std::path::PathBuf,
    /// The scenarios whose rows clone it (among this run's, none also in `bc_teacher`).
    pub scenarios: Vec<String>,
}

/// MADDPG / MAUPG hyper-parameters. Defaults are the reference implementation's
/// (openai/maddpg) as SPEC section 6 lists them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnConfig {
    /// Adam learning rate (actors and critics).
    pub lr: f64,
    /// Discount factor.
    pub gamma: f64,
    /// Transitions per sampled minibatch.
    pub batch_size: usize,
    /// Replay buffer capacity in transitions (one transition = one env step of the team).
    pub replay_capacity: usize,
    /// Soft target update rate.
    pub tau: f64,
    /// Per-agent gradient norm clip.
    pub grad_clip: f64,
    /// Weight of the 1e-3 * mean(logits^2) regulariser in the actor loss.
    pub logit_reg: f64,
    /// Updates start once the buffer holds this many transitions.
    pub learning_starts: usize,
    /// Sampled transitions per received env step (batch 1024 every 100 steps = 10.24).
    pub replay_ratio: f64,
    /// Hidden units per layer (two layers, ReLU).
    pub hidden: usize,
    /// Gumbel-softmax temperature for acting, target actions and the actor loss.
    pub gumbel_temperature: f64,
    /// Number format of the matrix products: "fp32", "bf16" or "auto".
    pub precision: Precision,
    /// Rewards are multiplied by this before they enter the critics' targets (Q is then in
    /// scaled units; evaluation is unaffected).
    pub reward_scale: f64,
    /// One actor and one critic shared by the four guards, with the guard's index (one-hot)
    /// as input, instead of one of each per guard (four times the data per network).
    pub shared_networks: bool,
    /// Weight of an entropy bonus in the actor loss: `- coef * (H(move) + H(msg))` of the
    /// policy's softmax distributions (0: the reference MADDPG).
    pub entropy_coef: f64,
    /// TD3-style twin critics (MATD3: Ackermann et al. 2019): a second critic per agent,
    /// trained on the same target; the target takes the smaller of the two target critics'
    /// values (against Q overestimation), and the actors follow the first critic.
    pub twin_critics: bool,
    /// The actors and every target network are updated once per this many critic updates
    /// (TD3's delayed policy updates; 1: every update, the reference MADDPG).
    pub policy_delay: u32,
    /// n-step returns: actors write rows `o_t | a_t | sum_{m<n} gamma^m r_{t+m} | o_{t+n}`
    /// and the critics bootstrap with `gamma^n` (1: SPEC's one-step target). MADDPG and
    /// MAUPG only; MAPPO's advantages are GAE's (`[ppo] gae_lambda`).
    pub n_step: usize,
    /// Exploration schedule: actors explore with `softmax((x + s g) / tau)` per part (x the
    /// logits, g Gumbel noise, tau `gumbel_temperature`), the noise scale s going linearly
    /// from 1 to `explore_noise_end` over the run's first `explore_anneal_steps` env steps,
    /// then staying there (0: no schedule, s = 1, the reference). At s = 0 the behaviour is
    /// the softmax of the logits (`eval --acting mean`); evaluation's default draw uses the
    /// schedule's final s. The learner's target actions and actor loss keep s = 1.
    pub explore_anneal_steps: u64,
    /// Where the exploration schedule's noise scale ends (see `explore_anneal_steps`).
    pub explore_noise_end: f64,
    /// DE-MADDPG's decomposed critics (Sheikh & Boloni 2020): beside each agent's centralised
    /// critic, now trained on the team part of the reward only (`-alpha` times the threat
    /// term), a local critic `Q_i(o_i, a_i)` trained on the agent's individual part (`-beta
    /// pen_i`, the ring term); the actor ascends the sum of both. Rows then carry the
    /// individual reward beside the whole one. MADDPG and MAUPG, with `n_step = 1`.
    pub decomposed_critics: bool,
    /// Demonstrations (DDPGfD's idea, Vecerik et al. 2017): this share of each actor's envs
    /// (of each scenario's K, rounded) act by QLB instead of the policy, and their rows enter
    /// the replay buffer like the policy's, so the critics see screening from the start (0:
    /// none, the reference). Their episodes are left out of the training curves, which stay
    /// the policy's. MADDPG and MAUPG only (off-policy).
    pub demo_fraction: f64,
    /// The demonstrators' share falls linearly from `demo_fraction` to 0 over the run's first
    /// this many env steps (0: it holds for the whole run).
    pub demo_anneal_steps: u64,
    /// Weight of a behaviour-cloning term towards QLB in the actor loss (the BC regulariser
    /// of DDPG from demonstrations, Nair et al. 2018, and TD3+BC, Fujimoto & Gu 2021): actors
    /// write QLB's action in every state beside the one taken, and each actor's loss adds
    /// `coef * mean |f(mu_i(o_i)) - f_QLB|^2 / 25`, f the force a movement part gives
    /// (0: none, the reference). MADDPG and MAUPG, with `n_step = 1`.
    pub bc_coef: f64,
    /// Weight of the critic's term (`-Q_i`) in each actor's loss: 1 the reference; 0 leaves
    /// the actors only the cloning term (with `bc_coef > 0`): pure behaviour cloning of the
    /// same teacher while the critics still train, the ablation that shows what the MADDPG
    /// updates add (`experiment paper`'s `maupg-cloning` row). MADDPG and MAUPG.
    pub q_coef: f64,
    /// The BC weight falls linearly from `bc_coef` to 0 over the run's first this many env
    /// steps (0: it holds for the whole run).
    pub bc_anneal_steps: u64,
    /// Per scenario, the cloning weight of that scenario's rows instead of `bc_coef`
    /// (`[learn.bc_coef_by_scenario]`, MAUPG with `bc_coef > 0`), e.g. `random-landmark =
    /// 20.0`: a row of scenario `s` adds `bc_weight(t) * coef_s / bc_coef` times its cloning
    /// distance, so the annealing applies to every scenario alike. Scenarios left out keep
    /// `bc_coef`. Empty: `bc_coef` everywhere.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub bc_coef_by_scenario: BTreeMap<String, f64>,
    /// Per scenario, another scenario whose policy is this one's cloning teacher instead of
    /// QLB (MAUPG only, with `bc_coef > 0`): on a row of scenario `s`, the BC target is the
    /// movement softmax of the universal actor itself given the same observation with the
    /// scenario one-hot of `bc_teacher[s]` (no gradient through the teacher), e.g.
    /// `random-landmark = "pie-in-the-face"`. Scenarios left out clone QLB. Both names must
    /// be among the run's scenarios. Empty: every scenario clones QLB.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub bc_teacher: BTreeMap<String, String>,
    /// Another run's trained actor as the cloning teacher of some scenarios instead of QLB
    /// (`[learn.bc_policy]`, MADDPG and MAUPG with `bc_coef > 0`): on a row of one of its
    /// `scenarios`, the BC target is the movement softmax of the frozen actor in the
    /// `checkpoint` run directory (any algorithm: a MAPPO or a MAUPG team, or a MADDPG
    /// specialist, whose actor then sees the observation without the one-hot). None: QLB
    /// (or `bc_teacher`) everywhere.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bc_policy: Option<BcPolicy>,
    /// Start from another run's trained networks instead of fresh ones: the actors, critics
    /// and their targets (twin and local critics too, when this run has them) of the latest
    /// checkpoint in this run directory, whose layout must be this run's. Adam's moments,
    /// the update counters and the replay buffer start fresh: a warm start (fine-tuning,
    /// a curriculum), not a resume (`--resume`). None: fresh networks from the run's seed.
    pub init_from: Option<std::path::PathBuf>,
}

impl Default for LearnConfig {
    /// SPEC's reference ([`LearnConfig::reference`]) with behaviour cloning towards QLB,
    /// `bc_coef = 10` (the 2026-12-18 screens and 10-minute runs, docs/experiments;
    /// on-policy runs get 0, [`TrainConfig::defaults_for`]).
    fn default() -> Self {
        Self { bc_coef: DEFAULT_BC_COEF, ..Self::reference() }
    }
}

/// The default behaviour-cloning weight of MADDPG and MAUPG ([`LearnConfig::bc_coef`]).
pub const DEFAULT_BC_COEF: f64 = 10.0;

/// The default inner edge of the training reward's ring term ([`SimConfig::ring_inner`];
/// SPEC's 0.2, which MAPPO and IPPO keep).
pub const DEFAULT_RING_INNER: f32 = 0.15;

/// SPEC's inner edge of the ring (section 4), where QLB's targets lie.
pub const SPEC_RING_INNER: f32 = 0.2;

impl LearnConfig {
    /// SPEC section 6's reference hyper-parameters (openai/maddpg), the defaults but for
    /// `bc_coef`; code that means the reference (bench e2e) says so.
    pub fn reference() -> Self {
        Self {
            lr: 1e-2,
            gamma: 0.95,
            batch_size: 1024,
            replay_capacity: 1_000_000,
            tau: 0.01,
            grad_clip: 0.5,
            logit_reg: 1e-3,
            learning_starts: 25_600,
            replay_ratio: 10.24,
            hidden: 64,
            gumbel_temperature: 1.0,
            precision: Precision::Fp32,
            reward_scale: 1.0,
            entropy_coef: 0.0,
            shared_networks: false,
            twin_critics: false,
            policy_delay: 1,
            n_step: 1,
            explore_anneal_steps: 0,
            explore_noise_end: 1.0,
            decomposed_critics: false,
            demo_fraction: 0.0,
            demo_anneal_steps: 0,
            bc_coef: 0.0,
            q_coef: 1.0,
            bc_anneal_steps: 0,
            bc_coef_by_scenario: BTreeMap::new(),
            bc_teacher: BTreeMap::new(),
            bc_policy: None,
            init_from: None,
        }
    }

    /// The behaviour-cloning weight after `env_steps` env steps of the run (`bc_coef`,
    /// annealed over `bc_anneal_steps`).
    pub fn bc_weight(&self, env_steps: u64) -> f64 {
        if self.bc_anneal_steps == 0 {
            return self.bc_coef;
        }
        let f = (env_steps as f64 / self.bc_anneal_steps as f64).min(1.0);
        self.bc_coef * (1.0 - f)
    }

    /// The factor on `bc_weight` of scenario `name`'s rows: `bc_coef_by_scenario[name] /
    /// bc_coef` where the table names it (and `bc_coef > 0`), 1 otherwise.
    pub fn bc_scale(&self, name: &str) -> f64 {
        match self.bc_coef_by_scenario.get(name) {
            Some(c) if self.bc_coef > 0.0 => c / self.bc_coef,
            _ => 1.0,
        }
    }

    /// How many of K envs act by QLB (demonstrate) after `env_steps` env steps of the run.
    pub fn demo_envs(&self, env_steps: u64, k: usize) -> usize {
        let share = if self.demo_anneal_steps == 0 {
            self.demo_fraction
        } else {
            let f = (env_steps as f64 / self.demo_anneal_steps as f64).min(1.0);
            self.demo_fraction * (1.0 - f)
        };
        ((share * k as f64).round() as usize).min(k)
    }

    /// The scale of the Gumbel noise actors explore with after `env_steps` env steps of the
    /// run.
    pub fn explore_noise(&self, env_steps: u64) -> f64 {
        if self.explore_anneal_steps == 0 {
            return 1.0;
        }
        let f = (env_steps as f64 / self.explore_anneal_steps as f64).min(1.0);
        1.0 + f * (self.explore_noise_end - 1.0)
    }

    /// The discount of the bootstrap term: `gamma^n_step` (a row's reward sums `n_step`
    /// discounted steps).
    pub fn bootstrap_discount(&self) -> f64 {
        self.gamma.powi(self.n_step as i32)
    }

    /// Is another update due, after `sampled` sampled transitions, `received` env steps
    /// received and `replay_len` transitions held? Updates start at `learning_starts` (and
    /// never before one batch is held), then keep sampled transitions at
    /// `replay_ratio * received`.
    pub fn update_due(&self, sampled: u64, received: u64, replay_len: usize) -> bool {
        replay_len >= self.learning_starts.max(self.batch_size)
            && (sampled + self.batch_size as u64) as f64 <= self.replay_ratio * received as f64
    }

    /// Reject values no update can run with.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key: &'static str, v: f64| ConfigError::Invalid {
            key,
            message: format!("must be > 0, got {v}"),
        };
        for (k, v) in [
            ("learn.lr", self.lr),
            ("learn.tau", self.tau),
            ("learn.grad_clip", self.grad_clip),
            ("learn.replay_ratio", self.replay_ratio),
            ("learn.gumbel_temperature", self.gumbel_temperature),
            ("learn.reward_scale", self.reward_scale),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(k, v));
            }
        }
        if !(self.q_coef.is_finite() && self.q_coef >= 0.0) {
            return Err(ConfigError::Invalid {
                key: "learn.q_coef",
                message: format!("must be >= 0, got {}", self.q_coef),
            });
        }
        if self.q_coef == 0.0 && self.bc_coef <= 0.0 {
            return Err(ConfigError::Invalid {
                key: "learn.q_coef",
                message: "0 leaves the actors nothing to learn from without cloning \
                          (learn.bc_coef > 0)"
                    .into(),
            });
        }
        if !(self.explore_noise_end.is_finite() && self.explore_noise_end >= 0.0) {
            return Err(ConfigError::Invalid {
                key: "learn.explore_noise_end",
                message: format!("must be >= 0, got {}", self.explore_noise_end),
            });
        }
        if !(0.0..=1.0).contains(&self.demo_fraction) {
            return Err(ConfigError::Invalid {
                key: "learn.demo_fraction",
                message: format!("must be in [0, 1], got {}", self.demo_fraction),
            });
        }
        if !(self.bc_coef.is_finite() && self.bc_coef >= 0.0) {
            return Err(ConfigError::Invalid {
                key: "learn.bc_coef",
                message: format!("must be >= 0, got {}", self.bc_coef),
            });
        }
        for (name, c) in &self.bc_coef_by_scenario {
            if !(c.is_finite() && *c >= 0.0) {
                return Err(ConfigError::Invalid {
                    key: "learn.bc_coef_by_scenario",
                    message: format!("`{name}` must be >= 0, got {c}"),
                });
            }
        }
        if !(self.entropy_coef.is_finite() && self.entropy_coef >= 0.0) {
            return Err(ConfigError::Invalid {
                key: "learn.entropy_coef",
                message: format!("must be >= 0, got {}", self.entropy_coef),
            });
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(ConfigError::Invalid {
                key: "learn.gamma",
                message: format!("must be in [0, 1], got {}", self.gamma),
            });
        }
        for (k, v) in [
            ("learn.batch_size", self.batch_size),
            ("learn.replay_capacity", self.replay_capacity),
            ("learn.hidden", self.hidden),
            ("learn.policy_delay", self.policy_delay as usize),
            ("learn.n_step", self.n_step),
        ] {
            if v == 0 {
                return Err(bad(k, 0.0));
            }
        }
        if self.n_step > MAX_N_STEP {
            return Err(ConfigError::Invalid {
                key: "learn.n_step",
                message: format!("must be at most {MAX_N_STEP}, got {}", self.n_step),
            });
        }
        Ok(())
    }
}
