//! Simulator and training configuration. Every field has the SPEC default except the
//! training reward's two shaping levers (`credit`, `soft_cover`, chosen by the lever screens and runs);
//! `configs/reference.toml` is SPEC's reference in full. A TOML file may
//! override any field, and an unknown key is an error (a typo must not silently fall back
//! to a default).

use crate::spec::Algo;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file asked for.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for this schema (includes unknown keys).
    #[error("invalid config file {path}: {message}")]
    Parse {
        /// The file asked for.
        path: String,
        /// What the parser said, with the offending key and line.
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("invalid config value `{key}`: {message}")]
    Invalid {
        /// The dotted key.
        key: &'static str,
        /// What is wrong with it.
        message: String,
    },
}

/// How a bodyguard covers a bystander (SPEC section 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum CoverModel {
    /// Bhatia et al.'s line of sight: the segment bystander-VIP passes through the
    /// bodyguard's disc (radius 0.08).
    #[default]
    Disc,
    /// The authors' Python test: d(b,k) + d(k,VIP) within 1% of d(b,VIP).
    Ellipse,
}

/// The force limit QLB's controller obeys (SPEC section 5, step 6: "clamp(gain (target - p),
/// 5), the same force limit as learned agents").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum QlbForce {
    /// Each axis clamped to +-5 on its own: diagonally up to 5 sqrt(2), twice what an action
    /// can ask for there.
    #[default]
    Axes,
    /// The forces an action can ask for: `5 (m[+x] - m[-x], m[+y] - m[-y])` with `m` a
    /// probability vector, i.e. |f_x| + |f_y| <= 5; a force beyond is scaled down along its
    /// own direction.
    Actions,
}

/// The individual ring term of the reward (SPEC section 4) as training sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RingShaping {
    /// SPEC's: 0.5 anywhere outside 0.2 <= d <= 0.4, 0 inside (nothing points back).
    #[default]
    Flat,
    /// 0 inside the ring, rising linearly with the distance outside it to 0.5 at 0.2 away
    /// (and 0.5 beyond): the same ring, with a slope that points to it.
    Dense,
}

/// Street scenario (Vicsek flocking) parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreetConfig {
    /// Vicsek neighbourhood radius (the authors' code used 1.5, the whole arena).
    pub vicsek_radius: f32,
    /// Vicsek heading noise amplitude: noise is uniform in [-eta/2, eta/2].
    pub vicsek_eta: f32,
    /// Draw each bystander's noise once per episode (the authors' code) instead of every step.
    pub noise_per_episode: bool,
}

impl Default for StreetConfig {
    fn default() -> Self {
        Self { vicsek_radius: 0.3, vicsek_eta: 0.5, noise_per_episode: false }
    }
}

/// Pie-in-the-Face scenario parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PieConfig {
    /// Walking force of the red-carpet crowd (20x the landmark walkers' 0.1).
    pub crowd_force: f32,
    /// Steps the orderly bystanders wait before drifting to their nearest rope post.
    pub wait_steps: u32,
}

impl Default for PieConfig {
    fn default() -> Self {
        Self { crowd_force: 2.0, wait_steps: 50 }
    }
}

/// One scenario's reward weights in `[sim.weights]`; a key left out keeps the scenario's own.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardWeights {
    /// Weight of the team's threat term.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f32>,
    /// Weight of the individual ring term.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta: Option<f32>,
    /// The difference-reward weight of this scenario's team term, instead of `[sim] credit`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub credit: Option<f32>,
}

/// Everything the simulator needs; defaults are SPEC's, except the training reward's
/// `credit = 1` and `soft_cover = 0.02` (chosen by the lever screens; SPEC's
/// reward is `credit = 0, soft_cover = 0`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Episode length limit in steps (truncation, not termination).
    pub max_steps: u32,
    /// Distance beyond which a bystander poses no threat.
    pub threat_range: f32,
    /// Cover test: "disc" (default) or "ellipse".
    pub cover: CoverModel,
    /// The VIP stops while any bystander is within this distance (the social norm).
    pub vip_stop_radius: f32,
    /// The VIP reached its goal when closer than this.
    pub goal_radius: f32,
    /// Walkers freeze while a bodyguard is within this distance.
    pub freeze_radius: f32,
    /// Frozen (or blocked) steps after which a walker gives up and changes goal.
    pub give_up_steps: u32,
    /// Proportional gain of the QLB controller: force = clamp(gain * (target - p), 5).
    pub qlb_gain: f32,
    /// QLB's force limit: "axes" (each axis within +-5) or "actions" (what a learned
    /// bodyguard's action can ask for, |f_x| + |f_y| <= 5).
    pub qlb_force: QlbForce,
    /// Street scenario parameters.
    pub street: StreetConfig,
    /// Pie-in-the-Face scenario parameters.
    pub pie: PieConfig,
    /// Weight of the team's threat term in every scenario's reward, instead of the
    /// scenario's own alpha (SPEC 3). 0 trains ring-keeping alone (a learnability check);
    /// evaluation always reports RT, whatever the reward.
    pub alpha: Option<f32>,
    /// Weight of the individual ring term, instead of the scenario's own beta.
    pub beta: Option<f32>,
    /// Per-scenario reward weights, instead of a scenario's own (SPEC 3), keyed by scenario
    /// name: `[sim.weights]` then `random-landmark = { alpha = 2.0, beta = 1.0 }` (either
    /// key may be left out). `alpha` and `beta` above, when set, apply over these.
    pub weights: BTreeMap<String, RewardWeights>,
    /// Shape of the ring term: "flat" (SPEC) or "dense".
    pub ring_shaping: RingShaping,
    /// Inner edge of the training reward's ring term (SPEC: 0.2): the individual term charges
    /// a guard nearer the VIP than this, or farther than 0.4. QLB's targets lie at 0.2, on
    /// SPEC's edge, so it is charged about half of the time; a lower edge lets a guard stand
    /// where the nearest bystanders can be covered. Evaluation's `ring_frac` keeps SPEC's
    /// [0.2, 0.4].
    pub ring_inner: f32,
    /// Weight w of the difference reward in the team term: guard i's team term becomes
    /// `-alpha ((1 - w) RT + w (RT - RT_-i))`, where RT_-i is the residual threat had guard i
    /// covered nobody; `RT_-i - RT` is the threat guard i alone removes. 0 (SPEC): the
    /// shared -alpha RT; 1: pure difference reward (each guard credited for its own cover).
    pub credit: f32,
    /// Width of a smooth cover test in the training reward's threat term (0, SPEC: the hard
    /// disc test). With w > 0 a guard near a bystander-VIP line is credited in part
    /// (`sigmoid((0.08 - distance to the segment) / width)`), so the team term slopes
    /// towards covering positions. Evaluation always uses the hard test.
    pub soft_cover: f32,
    /// 0 (the default): every episode is a fresh random layout. N > 0: the authors'
    /// protocol (SPEC 8): episode e replays layout e mod N of a fixed set of N, the same
    /// set in training and evaluation whatever the run or evaluation seed (their code used 1
    /// layout in Random Landmark and Shopping Mall, 9 in Street).
    pub layouts: u32,
    /// Seed of the fixed layout set (with `layouts` > 0).
    pub layout_seed: u64,
}

impl SimConfig {
    /// The scene seed of episode `episode` of a schedule seeded `base`: a fresh layout per
    /// episode, or one of the fixed set's.
    pub fn scene_seed(&self, base: u64, episode: u64) -> u64 {
        if self.layouts > 0 {
            crate::episode_seed(self.layout_seed, episode % self.layouts as u64)
        } else {
            crate::episode_seed(base, episode)
        }
    }
}

impl SimConfig {
    /// The reward weights (alpha, beta) of scenario `scenario`, whose own are `own`, after
    /// this config's overrides: `weights[scenario]`, then `alpha` and `beta`.
    pub fn reward_weights(&self, scenario: &str, own: (f32, f32)) -> (f32, f32) {
        let w = self.weights.get(scenario);
        let alpha = w.and_then(|w| w.alpha).unwrap_or(own.0);
        let beta = w.and_then(|w| w.beta).unwrap_or(own.1);
        (self.alpha.unwrap_or(alpha), self.beta.unwrap_or(beta))
    }

    /// The difference-reward weight of scenario `scenario`: `weights[scenario].credit`, else
    /// `credit`.
    pub fn credit_of(&self, scenario: &str) -> f32 {
        self.weights.get(scenario).and_then(|w| w.credit).unwrap_or(self.credit)
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            max_steps: 500,
            threat_range: 0.4,
            cover: CoverModel::Disc,
            vip_stop_radius: 0.3,
            goal_radius: 0.1,
            freeze_radius: 0.3,
            give_up_steps: 50,
            qlb_gain: 8.0,
            qlb_force: QlbForce::Axes,
            street: StreetConfig::default(),
            pie: PieConfig::default(),
            alpha: None,
            beta: None,
            weights: BTreeMap::new(),
            ring_shaping: RingShaping::Flat,
            ring_inner: DEFAULT_RING_INNER,
            credit: 1.0,
            soft_cover: 0.02,
            layouts: 0,
            layout_seed: 0,
        }
    }
}

impl SimConfig {
    /// Parse a `[sim]`-less TOML document holding `SimConfig` fields.
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, ConfigError> {
        let cfg: SimConfig = toml::from_str(text)
            .map_err(|e| ConfigError::Parse { path: path.to_string(), message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read and validate a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Read { path: path.display().to_string(), source })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Reject values no scene can run with.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn positive(key: &'static str, v: f32) -> Result<(), ConfigError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid { key, message: format!("must be > 0, got {v}") })
            }
        }
        if self.max_steps == 0 {
            return Err(ConfigError::Invalid { key: "max_steps", message: "must be > 0".into() });
        }
        positive("threat_range", self.threat_range)?;
        positive("vip_stop_radius", self.vip_stop_radius)?;
        positive("goal_radius", self.goal_radius)?;
        positive("freeze_radius", self.freeze_radius)?;
        positive("qlb_gain", self.qlb_gain)?;
        positive("street.vicsek_radius", self.street.vicsek_radius)?;
        positive("pie.crowd_force", self.pie.crowd_force)?;
        if !(self.soft_cover.is_finite() && self.soft_cover >= 0.0) {
            return Err(ConfigError::Invalid {
                key: "soft_cover",
                message: format!("must be >= 0, got {}", self.soft_cover),
            });
        }
        if !(0.0..0.4).contains(&self.ring_inner) {
            return Err(ConfigError::Invalid {
                key: "ring_inner",
                message: format!(
                    "must be in [0, 0.4) (the ring's outer edge is 0.4), got {}",
                    self.ring_inner
                ),
            });
        }
        if !(0.0..=1.0).contains(&self.credit) {
            return Err(ConfigError::Invalid {
                key: "credit",
                message: format!("must be in [0, 1], got {}", self.credit),
            });
        }
        for (name, w) in &self.weights {
            crate::scenario::scenario_id(name)
                .map_err(|e| ConfigError::Invalid { key: "weights", message: e.to_string() })?;
            for (k, v) in [("alpha", w.alpha), ("beta", w.beta)] {
                if let Some(v) = v.filter(|v| !(v.is_finite() && *v >= 0.0)) {
                    return Err(ConfigError::Invalid {
                        key: "weights",
                        message: format!("{name}.{k} must be >= 0, got {v}"),
                    });
                }
            }
            if let Some(c) = w.credit.filter(|c| !(0.0..=1.0).contains(c)) {
                return Err(ConfigError::Invalid {
                    key: "weights",
                    message: format!("{name}.credit must be in [0, 1], got {c}"),
                });
            }
        }
        if !(self.street.vicsek_eta.is_finite() && self.street.vicsek_eta >= 0.0) {
            return Err(ConfigError::Invalid {
                key: "street.vicsek_eta",
                message: format!("must be >= 0, got {}", self.street.vicsek_eta),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_scenario_weights_replace_a_scenarios_own_and_alpha_beta_apply_over_them() {
        let text =
            "[weights]\nrandom-landmark = { beta = 1.0 }\nstreet = { alpha = 3.0, beta = 0.5 }\n";
        let cfg = SimConfig::from_toml_str(text, "t").unwrap();
        assert_eq!(cfg.reward_weights("random-landmark", (2.0, 2.0)), (2.0, 1.0));
        assert_eq!(cfg.reward_weights("street", (2.5, 2.0)), (3.0, 0.5));
        assert_eq!(cfg.reward_weights("shopping-mall", (2.0, 1.0)), (2.0, 1.0), "not listed");
        let over = SimConfig { alpha: Some(0.0), ..cfg.clone() };
        assert_eq!(over.reward_weights("street", (2.5, 2.0)), (0.0, 0.5), "alpha wins");
        // What a run directory's config.toml holds reads back the same.
        let back = SimConfig::from_toml_str(&toml::to_string(&cfg).unwrap(), "t").unwrap();
        assert_eq!(back, cfg);

        let err = SimConfig::from_toml_str("[weights]\nmall = { beta = 1.0 }\n", "t")
            .unwrap_err()
            .to_string();
        assert!(err.contains("`mall`") && err.contains("pie-in-the-face"), "{err}");
        let err = SimConfig::from_toml_str("[weights]\nstreet = { beta = -1.0 }\n", "t")
            .unwrap_err()
            .to_string();
        assert!(err.contains("street.beta") && err.contains("-1"), "{err}");
        let err = SimConfig::from_toml_str("[weights]\nstreet = { gamma = 1.0 }\n", "t")
            .unwrap_err()
            .to_string();
        assert!(err.contains("gamma"), "{err}");
    }

    #[test]
    fn per_scenario_credit_replaces_the_global_one_for_its_scenario_only() {
        let text = "[weights]\nrandom-landmark = { alpha = 20.0, credit = 0.0 }\n";
        let cfg = SimConfig::from_toml_str(text, "t").unwrap();
        assert_eq!(cfg.credit_of("random-landmark"), 0.0);
        assert_eq!(cfg.credit_of("street"), 1.0, "the default credit elsewhere");
        assert_eq!(cfg.reward_weights("random-landmark", (2.0, 2.0)), (20.0, 2.0));
        let back = SimConfig::from_toml_str(&toml::to_string(&cfg).unwrap(), "t").unwrap();
        assert_eq!(back, cfg);
        let err = SimConfig::from_toml_str("[weights]\nstreet = { credit = 1.5 }\n", "t")
            .unwrap_err()
            .to_string();
        assert!(err.contains("street.credit") && err.contains("1.5"), "{err}");
    }

    #[test]
    fn partial_file_keeps_other_defaults() {
        let cfg =
            SimConfig::from_toml_str("max_steps = 100\n[street]\nvicsek_eta = 0.1\n", "t").unwrap();
        assert_eq!(cfg.max_steps, 100);
        assert_eq!(cfg.street.vicsek_eta, 0.1);
        assert_eq!(cfg.street.vicsek_radius, 0.3);
        assert_eq!(cfg.cover, CoverModel::Disc);
        assert_eq!(cfg.qlb_force, QlbForce::Axes, "SPEC's per-axis clamp by default");
        let cfg = SimConfig::from_toml_str("qlb_force = \"actions\"\n", "t").unwrap();
        assert_eq!(cfg.qlb_force, QlbForce::Actions);
    }

    #[test]
    fn unknown_key_is_an_error_naming_it() {
        let err = SimConfig::from_toml_str("max_stepz = 100\n", "t").unwrap_err();
        assert!(err.to_string().contains("max_stepz"), "{err}");
        let err = SimConfig::from_toml_str("[street]\nradius = 1\n", "t").unwrap_err();
        assert!(err.to_string().contains("radius"), "{err}");
    }

    #[test]
    fn out_of_range_values_are_rejected() {
        let err = SimConfig::from_toml_str("threat_range = -1.0\n", "t").unwrap_err();
        assert!(err.to_string().contains("threat_range"), "{err}");
        let err = SimConfig::from_toml_str("max_steps = 0\n", "t").unwrap_err();
        assert!(err.to_string().contains("max_steps"), "{err}");
        let err = SimConfig::from_toml_str("cover = \"square\"\n", "t").unwrap_err();
        assert!(err.to_string().contains("square") || err.to_string().contains("cover"), "{err}");
        let err = SimConfig::from_toml_str("qlb_force = \"l2\"\n", "t").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("l2") && msg.contains("actions"), "names the valid values: {msg}");
        for bad in ["0.4", "-0.1", "nan"] {
            let err = SimConfig::from_toml_str(&format!("ring_inner = {bad}\n"), "t").unwrap_err();
            assert!(err.to_string().contains("ring_inner"), "{err}");
        }
        assert_eq!(SimConfig::from_toml_str("ring_inner = 0.1\n", "t").unwrap().ring_inner, 0.1);
    }
}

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
    /// on-policy runs get 0, [`TrainConfig::apply_algo_defaults`]).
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

/// The longest n-step window `[learn] n_step` takes (an actor keeps n steps per env).
pub const MAX_N_STEP: usize = 64;

/// The team term's weight MAPPO and IPPO train with unless the config sets `[sim] alpha`.
pub const MAPPO_ALPHA: f32 = 20.0;

/// MAPPO / IPPO hyper-parameters (`[ppo]`; `algo = "mappo"` or `"ippo"`). Defaults are the
/// MAPPO paper's MPE values (Yu et al. 2022, SPEC section 8); the rollout is sized for this
/// project's longer episodes. The networks' width is `learn.hidden`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Adam learning rate (actor and value function).
    pub lr: f64,
    /// Adam epsilon (MAPPO's 1e-5).
    pub adam_eps: f64,
    /// Discount factor.
    pub gamma: f64,
    /// GAE(lambda).
    pub gae_lambda: f64,
    /// Surrogate clip: the ratio is clipped to [1 - clip, 1 + clip].
    pub clip: f64,
    /// Value clip: a new value prediction may move at most this far (in normalised units)
    /// from the rollout's before its loss stops growing (0: no value clipping).
    pub value_clip: f64,
    /// Huber loss threshold of the value loss (normalised units).
    pub huber_delta: f64,
    /// Weight of the value loss.
    pub value_coef: f64,
    /// Passes over each rollout. The MAPPO paper uses 5 to 15 (10 on MPE, 5 on its hard
    /// SMAC maps); 5 here halves the learner's time per env step (it is the learner that
    /// bounds MAPPO's throughput on 2 cores), and learned about as well in the same wall
    /// time (one 10-minute seed: docs/experiments, 2026-12-15).
    pub epochs: usize,
    /// Minibatches per pass (the rollout's team steps split at random).
    pub minibatches: usize,
    /// Weight of the entropy bonus (movement + message parts).
    pub entropy_coef: f64,
    /// Gradient norm clip, per network.
    pub grad_clip: f64,
    /// Value targets normalised by running statistics of the returns.
    pub value_norm: bool,
    /// Team env steps per rollout (one update round of `epochs` x `minibatches` steps).
    pub rollout: usize,
    /// A round ends early once the KL divergence between the policy that acted and the
    /// updated one exceeds 1.5 x this (0: never; Stable-Baselines3's `target_kl`).
    pub target_kl: f64,
    /// Rows whose acting policy is more than this many versions older than the learner's are
    /// dropped (counted as `stale_rows`); the rest enter the clipped ratio with the log-prob
    /// of the policy that acted.
    pub max_policy_lag: u64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            lr: 7e-4,
            adam_eps: 1e-5,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            value_clip: 0.2,
            huber_delta: 10.0,
            value_coef: 1.0,
            epochs: 5,
            minibatches: 1,
            entropy_coef: 0.01,
            grad_clip: 10.0,
            value_norm: true,
            rollout: 4096,
            target_kl: 0.0,
            max_policy_lag: 1,
        }
    }
}

impl PpoConfig {
    /// Reject values no update can run with.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid { key, message: format!("must be > 0, got {v}") })
            }
        };
        positive("ppo.lr", self.lr)?;
        positive("ppo.adam_eps", self.adam_eps)?;
        positive("ppo.clip", self.clip)?;
        positive("ppo.huber_delta", self.huber_delta)?;
        positive("ppo.grad_clip", self.grad_clip)?;
        for (key, v) in [("ppo.gamma", self.gamma), ("ppo.gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(ConfigError::Invalid {
                    key,
                    message: format!("must be in [0, 1], got {v}"),
                });
            }
        }
        for (key, v) in [
            ("ppo.target_kl", self.target_kl),
            ("ppo.value_clip", self.value_clip),
            ("ppo.value_coef", self.value_coef),
            ("ppo.entropy_coef", self.entropy_coef),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError::Invalid {
                    key,
                    message: format!("must be >= 0, got {v}"),
                });
            }
        }
        for (key, v) in [("ppo.epochs", self.epochs), ("ppo.minibatches", self.minibatches)] {
            if v == 0 {
                return Err(ConfigError::Invalid { key, message: "must be at least 1".into() });
            }
        }
        if self.rollout < self.minibatches {
            return Err(ConfigError::Invalid {
                key: "ppo.rollout",
                message: format!(
                    "{} team steps cannot be split into {} minibatches",
                    self.rollout, self.minibatches
                ),
            });
        }
        Ok(())
    }
}

/// Who chooses the actors' actions (`behaviour` in a train config).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Behaviour {
    /// The learned policy, exploring.
    Policy,
    /// Quadrant load balancing (scripted).
    Qlb,
    /// Uniformly random actions (scripted).
    Random,
}

/// Which team the first stage of an off-policy run trains as its cloning teacher (`[teacher]
/// algo`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TeacherAlgo {
    /// A universal MAPPO teacher where the teacher's budget is long enough to beat QLB
    /// (at least [`TEACHER_AUTO_MIN_SECONDS`] of wall time or [`TEACHER_AUTO_MIN_ENV_STEPS`]
    /// env steps), for a MADDPG or MAUPG run that clones (`bc_coef > 0`) with no teacher named
    /// in `[learn.bc_policy]`, on this host alone; none otherwise.
    Auto,
    /// Always a universal MAPPO teacher (an error where one cannot be trained).
    Mappo,
    /// No teacher stage: clone QLB (and `[learn.bc_policy]`, if named).
    None,
}

impl TeacherAlgo {
    /// `auto`, `mappo` or `none` (`train --teacher`).
    pub fn parse(s: &str) -> Result<Self, crate::UnknownName> {
        match s {
            "auto" => Ok(TeacherAlgo::Auto),
            "mappo" => Ok(TeacherAlgo::Mappo),
            "none" => Ok(TeacherAlgo::None),
            _ => Err(crate::UnknownName::new("teacher", s, &["auto", "mappo", "none"])),
        }
    }
}

/// `[teacher]`: the first stage of a MADDPG or MAUPG run. A universal MAPPO team (its own
/// defaults, this run's scenarios, seed, actors and `[sim]`) trains into `RUN/teacher/`; it is
/// then evaluated beside QLB on `pick_episodes` episodes per scenario (episode seeds
/// [`TEACHER_PICK_SEED_BASE`] + seed, never an evaluation's), and the run (the student) clones
/// its frozen actor (`[learn.bc_policy]`, weight `bc_coef`) on the scenarios where it protects
/// better than QLB, QLB elsewhere. 2026-12-24: MAUPG cloning a 40M-env-step MAPPO team
/// on all four scenarios at `bc_coef = 20` is below QLB with CIs apart on all four.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeacherConfig {
    /// `auto` (the default), `mappo` or `none`.
    pub algo: TeacherAlgo,
    /// The teacher's share of the run's budget (0 < share < 1; wall time or env steps, as the
    /// budget is); the student gets the rest. Unused where `budget` is set.
    pub share: f64,
    /// The teacher's own budget; the student then gets the run's whole `budget`. Unset: `share`.
    pub budget: Option<Budget>,
    /// The student's cloning weight on the scenarios that clone the teacher (`learn.bc_coef`
    /// stays the weight of those that clone QLB).
    pub bc_coef: f64,
    /// Clone the teacher only on the scenarios where its mean RT is below QLB's on the pick
    /// episodes; `false`: on every scenario of the run.
    pub pick: bool,
    /// Episodes per scenario and controller of that comparison (with `pick = false` it is only
    /// reported; 0 skips it).
    pub pick_episodes: u64,
}

impl Default for TeacherConfig {
    fn default() -> Self {
        Self {
            algo: TeacherAlgo::Auto,
            share: 0.75,
            budget: None,
            bc_coef: 20.0,
            pick: true,
            pick_episodes: 50,
        }
    }
}

/// `[teacher] algo = "auto"` trains a teacher from this much wall time of the teacher's budget
/// on (its share of a 30-minute run; universal MAPPO stays above QLB on Pie-in-the-Face for its
/// first ~25M env steps, docs/results/mappo-60min, and a short teacher only takes the
/// student's time).
pub const TEACHER_AUTO_MIN_SECONDS: f64 = 1350.0;

/// Likewise for an env-step budget (its share of a 20M-env-step run).
pub const TEACHER_AUTO_MIN_ENV_STEPS: u64 = 15_000_000;

/// Episode seeds of the teacher-versus-QLB comparison: this plus the run's seed (evaluations
/// use the run's seed + 1, `experiment paper` 1,000,000 + seed, the held-out tables 9101-9103).
pub const TEACHER_PICK_SEED_BASE: u64 = 7_000_000;

/// Episode seeds of the time-to-QLB evaluations during training
/// ([`TrainConfig::time_to_qlb_every_s`]): this plus the run's seed. They choose nothing.
pub const TIME_TO_QLB_SEED_BASE: u64 = 8_000_000;

/// Where a run trains, as far as its teacher stage cares ([`TrainConfig::teacher_plan`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// A learner and actor processes on this host.
    Distributed,
    /// `train --serial`: everything in one process.
    Serial,
    /// `train --hosts`: actors on other hosts too.
    MultiHost,
}

/// The two budgets of a run with a teacher stage ([`TrainConfig::teacher_plan`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeacherPlan {
    /// The MAPPO teacher's.
    pub teacher: Budget,
    /// The student's (the run's own training).
    pub student: Budget,
}

impl TeacherConfig {
    /// Reject values no run can use.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let invalid = |key, message| Err(ConfigError::Invalid { key, message });
        if !(self.share > 0.0 && self.share < 1.0) {
            return invalid("teacher.share", format!("must be in (0, 1), got {}", self.share));
        }
        if !(self.bc_coef.is_finite() && self.bc_coef > 0.0) {
            return invalid("teacher.bc_coef", format!("must be > 0, got {}", self.bc_coef));
        }
        if self.pick && self.pick_episodes == 0 {
            return invalid(
                "teacher.pick_episodes",
                "must be at least 1 with pick = true (0: no comparison, with pick = false)".into(),
            );
        }
        Ok(())
    }
}

/// A training run's configuration file (`bodyguard train --config FILE`); command-line flags
/// override it. The run directory gets the resolved copy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// `maupg` (one policy, scenario one-hot), `maddpg` (scenario-specific), `mappo`
    /// (universal MAPPO: shared actor, centralised value) or `ippo` (its local-value twin).
    pub algo: Algo,
    /// `all` or a comma-separated list of scenario names.
    pub scenarios: String,
    /// Actor processes (scenarios are assigned round-robin).
    pub actors: usize,
    /// Environments each actor steps together (K). In serial mode: per scenario.
    pub envs_per_actor: usize,
    /// Learner updates between weight broadcasts.
    pub publish_every: u64,
    /// Who chooses the actors' actions: `policy` (the learned one, exploring), or a scripted
    /// controller, `qlb` or `random` (to test the pipeline or seed the replay).
    pub behaviour: Behaviour,
    /// Wall time (`90s`, `10m`, `1h`) or env steps (`500k`, `5M`, `200000`).
    pub budget: Budget,
    /// Run seed.
    pub seed: u64,
    /// Seconds between checkpoints (one is always written at the end).
    pub checkpoint_every_s: f64,
    /// Episodes per scenario and controller in the final evaluation table.
    pub eval_episodes: u64,
    /// Time to QLB: every this many seconds of training the run's newest checkpoint is
    /// evaluated beside QLB on `time_to_qlb_episodes` episodes per scenario (episode seed
    /// [`TIME_TO_QLB_SEED_BASE`] + seed), into `RUN/eval.csv`; the first wall time and env
    /// steps at which it is below QLB on every scenario go into summary.json and the final
    /// table (0: off). Distributed runs of the learned policy only.
    pub time_to_qlb_every_s: f64,
    /// Episodes per scenario of each time-to-QLB evaluation.
    pub time_to_qlb_episodes: u64,
    /// Learning hyper-parameters (MADDPG / MAUPG; `hidden` for every algorithm).
    pub learn: LearnConfig,
    /// MAPPO / IPPO hyper-parameters.
    pub ppo: PpoConfig,
    /// Simulator parameters.
    pub sim: SimConfig,
    /// The teacher stage of a MADDPG or MAUPG run (`[teacher]`).
    pub teacher: TeacherConfig,
    /// The `[sim]` keys the file this came from set ([`TrainConfig::load`]): the keys whose
    /// per-algorithm defaults ([`TrainConfig::apply_algo_defaults`]) it overrides.
    #[serde(skip)]
    pub sim_keys_set: Vec<String>,
    /// The `[learn]` keys that file set (likewise).
    #[serde(skip)]
    pub learn_keys_set: Vec<String>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            algo: Algo::Maupg,
            scenarios: "all".into(),
            actors: 2,
            envs_per_actor: 8,
            publish_every: 10,
            behaviour: Behaviour::Policy,
            budget: Budget::Seconds(180.0),
            seed: 0,
            checkpoint_every_s: 60.0,
            eval_episodes: 50,
            time_to_qlb_every_s: 120.0,
            time_to_qlb_episodes: 50,
            learn: LearnConfig::default(),
            ppo: PpoConfig::default(),
            sim: SimConfig::default(),
            teacher: TeacherConfig::default(),
            sim_keys_set: Vec::new(),
            learn_keys_set: Vec::new(),
        }
    }
}

/// How long a run trains. Written as text (`90s`, `10m`, `500k`; [`Budget::parse`]) in config
/// files and on the command line, and back as the shortest exact form (`10m`, not `600s`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Budget {
    /// Wall-clock seconds.
    Seconds(f64),
    /// Env steps.
    EnvSteps(u64),
}

impl Budget {
    /// `90s`, `10m`, `1h` (time) or `500k`, `5M`, `200000` (env steps).
    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        let bad = || ConfigError::Invalid {
            key: "budget",
            message: format!("`{s}`: expected a time like 90s, 10m, 1h or env steps like 500k, 5M"),
        };
        let s = s.trim();
        let (num, unit) = s.split_at(s.find(|c: char| c.is_ascii_alphabetic()).unwrap_or(s.len()));
        let v: f64 = num.parse().map_err(|_| bad())?;
        if !(v.is_finite() && v > 0.0) {
            return Err(bad());
        }
        Ok(match unit {
            "s" => Budget::Seconds(v),
            "m" => Budget::Seconds(v * 60.0),
            "h" => Budget::Seconds(v * 3600.0),
            "" => Budget::EnvSteps(v as u64),
            "k" | "K" => Budget::EnvSteps((v * 1e3) as u64),
            "M" => Budget::EnvSteps((v * 1e6) as u64),
            _ => return Err(bad()),
        })
    }
}

impl std::fmt::Display for Budget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Budget::Seconds(s) if s >= 3600.0 && s % 3600.0 == 0.0 => write!(f, "{}h", s / 3600.0),
            Budget::Seconds(s) if s >= 60.0 && s % 60.0 == 0.0 => write!(f, "{}m", s / 60.0),
            Budget::Seconds(s) => write!(f, "{s}s"),
            Budget::EnvSteps(n) if n >= 1_000_000 && n % 1_000_000 == 0 => {
                write!(f, "{}M", n / 1_000_000)
            }
            Budget::EnvSteps(n) if n >= 1000 && n % 1000 == 0 => write!(f, "{}k", n / 1000),
            Budget::EnvSteps(n) => write!(f, "{n}"),
        }
    }
}

impl TryFrom<String> for Budget {
    type Error = ConfigError;
    fn try_from(s: String) -> Result<Self, ConfigError> {
        Budget::parse(&s)
    }
}

impl From<Budget> for String {
    fn from(b: Budget) -> String {
        b.to_string()
    }
}

impl TrainConfig {
    /// Read a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Read { path: p.clone(), source })?;
        Self::from_toml_str(&text, &p)
    }

    /// Parse a TOML document (`path` names it in errors), remembering which `[sim]` and
    /// `[learn]` keys it set.
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, ConfigError> {
        let mut cfg: TrainConfig = toml::from_str(text)
            .map_err(|e| ConfigError::Parse { path: path.into(), message: e.to_string() })?;
        let table: toml::Table = toml::from_str(text).unwrap_or_default();
        if let Some(toml::Value::Table(sim)) = table.get("sim") {
            cfg.sim_keys_set = sim.keys().cloned().collect();
        }
        if let Some(toml::Value::Table(learn)) = table.get("learn") {
            cfg.learn_keys_set = learn.keys().cloned().collect();
        }
        Ok(cfg)
    }

    /// The per-algorithm defaults, for the `[sim]` and `[learn]` keys the config file did not
    /// set: MAPPO and IPPO train on SPEC's shared team term (`credit = 0`, `soft_cover = 0`,
    /// which their centralised value is made for) weighted `alpha = 20` in every scenario
    /// (SPEC's 2-4 let the ring penalty win: the team settles in the ring and stops screening;
    /// the MAPPO screens in docs/experiments), with SPEC's ring (`ring_inner = 0.2`) and no
    /// behaviour cloning (`bc_coef = 0`: an on-policy update needs the policy's own actions);
    /// MADDPG and MAUPG keep the defaults (`credit = 1`, `soft_cover = 0.02`, `ring_inner =
    /// 0.15`, `bc_coef = 10`, the scenarios' own alpha, chosen for them by the lever screens and runs).
    /// Call it once the algorithm is final (after command-line flags).
    pub fn apply_algo_defaults(&mut self) {
        if !self.algo.on_policy() {
            return;
        }
        let unset = |k: &str| !self.sim_keys_set.iter().any(|s| s == k);
        if unset("credit") {
            self.sim.credit = 0.0;
        }
        if unset("soft_cover") {
            self.sim.soft_cover = 0.0;
        }
        // A file that sets a team weight per scenario (`[sim.weights]`) asks for those: the
        // global alpha would apply over them.
        if unset("alpha") && !self.sim.weights.values().any(|w| w.alpha.is_some()) {
            self.sim.alpha = Some(MAPPO_ALPHA);
        }
        if unset("ring_inner") {
            self.sim.ring_inner = SPEC_RING_INNER;
        }
        if !self.learn_keys_set.iter().any(|s| s == "bc_coef") {
            self.learn.bc_coef = 0.0;
        }
    }

    /// The budgets of the teacher stage (`[teacher]`), where the run has one: `None` for
    /// `algo = "none"`, an on-policy run, a run that names its teacher in `[learn.bc_policy]`,
    /// and, under `auto`, a run that does not clone (`bc_coef = 0`), a scripted `behaviour`, a
    /// serial or multi-host run (`placement`) or a teacher budget below the auto minimum. With
    /// `algo = "mappo"`, a run that cannot train one (on-policy, scripted, serial, multi-host)
    /// is an error naming why.
    pub fn teacher_plan(&self, placement: Placement) -> Result<Option<TeacherPlan>, ConfigError> {
        let t = &self.teacher;
        let auto = match t.algo {
            TeacherAlgo::None => return Ok(None),
            TeacherAlgo::Auto => true,
            TeacherAlgo::Mappo => false,
        };
        if self.learn.bc_policy.is_some() {
            return Ok(None);
        }
        let cannot = if self.algo.on_policy() {
            Some(format!("algo {} is on-policy and clones nothing", self.algo))
        } else if self.behaviour != Behaviour::Policy {
            Some(format!("behaviour = {:?} acts scripted", self.behaviour).to_lowercase())
        } else if placement == Placement::MultiHost {
            Some(
                "a multi-host run (--hosts) trains on several hosts: train the teacher there \
                 first (`train --algo mappo --hosts ...`) and name it in [learn.bc_policy]"
                    .into(),
            )
        } else if placement == Placement::Serial {
            Some("a teacher stage runs distributed: drop --serial".into())
        } else {
            None
        };
        match (cannot, auto) {
            (Some(_), true) => return Ok(None),
            (Some(why), false) => {
                return Err(ConfigError::Invalid {
                    key: "teacher.algo",
                    message: format!(
                        "\"mappo\": no teacher stage here: {why}; set [teacher] algo = \"none\""
                    ),
                })
            }
            (None, _) => {}
        }
        if auto && self.learn.bc_coef <= 0.0 {
            return Ok(None);
        }
        let (teacher, student) = match t.budget {
            Some(b) => (b, self.budget),
            None => match self.budget {
                Budget::Seconds(s) => {
                    (Budget::Seconds(s * t.share), Budget::Seconds(s * (1.0 - t.share)))
                }
                Budget::EnvSteps(n) => {
                    let k =
                        ((n as f64 * t.share).round() as u64).clamp(1, n.saturating_sub(1).max(1));
                    (Budget::EnvSteps(k), Budget::EnvSteps(n.saturating_sub(k).max(1)))
                }
            },
        };
        let long_enough = match teacher {
            Budget::Seconds(s) => s >= TEACHER_AUTO_MIN_SECONDS,
            Budget::EnvSteps(n) => n >= TEACHER_AUTO_MIN_ENV_STEPS,
        };
        if auto && !long_enough {
            return Ok(None);
        }
        Ok(Some(TeacherPlan { teacher, student }))
    }

    /// The teacher's configuration: universal MAPPO with its own defaults (its `[learn]`
    /// the defaults, no cloning) on this run's scenarios, seed, actors, `[ppo]` and `[sim]`
    /// (where this run's file left a `[sim]` key unset, MAPPO's default), trained on `budget`.
    pub fn teacher_config(&self, budget: Budget) -> TrainConfig {
        let mut t = TrainConfig {
            algo: Algo::Mappo,
            scenarios: self.scenarios.clone(),
            actors: self.actors,
            envs_per_actor: self.envs_per_actor,
            publish_every: self.publish_every,
            budget,
            seed: self.seed,
            checkpoint_every_s: self.checkpoint_every_s,
            eval_episodes: self.eval_episodes,
            time_to_qlb_every_s: self.time_to_qlb_every_s,
            time_to_qlb_episodes: self.time_to_qlb_episodes,
            ppo: self.ppo.clone(),
            sim: self.sim.clone(),
            teacher: TeacherConfig { algo: TeacherAlgo::None, ..TeacherConfig::default() },
            sim_keys_set: self.sim_keys_set.clone(),
            ..TrainConfig::default()
        };
        t.learn.precision = self.learn.precision;
        t.apply_algo_defaults();
        t
    }

    /// This run with `plan` written in absolute budgets: `budget` the student's, `[teacher]
    /// budget` the teacher's (so that planned again, or resumed, it gives the same plan).
    pub fn with_plan(&self, plan: TeacherPlan) -> TrainConfig {
        let mut c = self.clone();
        c.budget = plan.student;
        c.teacher.algo = TeacherAlgo::Mappo;
        c.teacher.budget = Some(plan.teacher);
        c
    }

    /// The student's configuration once the teacher in `checkpoint` has been compared with
    /// QLB: [`TrainConfig::with_plan`] and, where `cloned` names scenarios, `[learn.bc_policy]`
    /// on them at `teacher.bc_coef` (every other scenario keeps `learn.bc_coef` towards QLB,
    /// through `[learn.bc_coef_by_scenario]`, unless that already names it).
    pub fn with_teacher(
        &self,
        checkpoint: std::path::PathBuf,
        cloned: &[String],
        plan: TeacherPlan,
    ) -> TrainConfig {
        let mut c = self.with_plan(plan);
        if cloned.is_empty() {
            return c;
        }
        let qlb_coef = c.learn.bc_coef;
        c.learn.bc_coef = c.teacher.bc_coef;
        if let Ok(ids) = crate::scenario::parse_scenarios(&c.scenarios) {
            for id in ids {
                let name = crate::scenario::SCENARIO_NAMES[id].to_string();
                if !cloned.contains(&name) {
                    c.learn.bc_coef_by_scenario.entry(name).or_insert(qlb_coef);
                }
            }
        }
        c.learn.bc_policy = Some(BcPolicy { checkpoint, scenarios: cloned.to_vec() });
        c
    }

    /// Reject values no run can use.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.sim.validate()?;
        self.learn.validate()?;
        self.ppo.validate()?;
        self.teacher.validate()?;
        if !(self.time_to_qlb_every_s.is_finite() && self.time_to_qlb_every_s >= 0.0) {
            return Err(ConfigError::Invalid {
                key: "time_to_qlb_every_s",
                message: format!("must be >= 0 (0: off), got {}", self.time_to_qlb_every_s),
            });
        }
        if self.time_to_qlb_every_s > 0.0 && self.time_to_qlb_episodes == 0 {
            return Err(ConfigError::Invalid {
                key: "time_to_qlb_episodes",
                message: "must be at least 1 while time_to_qlb_every_s > 0".into(),
            });
        }
        if self.algo.on_policy() && self.learn.n_step != 1 {
            return Err(ConfigError::Invalid {
                key: "learn.n_step",
                message: format!(
                    "n-step rows are for MADDPG and MAUPG, got {} with algo {}; MAPPO and IPPO \
                     use GAE ([ppo] gae_lambda)",
                    self.learn.n_step, self.algo
                ),
            });
        }
        if self.learn.decomposed_critics && (self.algo.on_policy() || self.learn.n_step != 1) {
            return Err(ConfigError::Invalid {
                key: "learn.decomposed_critics",
                message: format!(
                    "decomposed critics are for MADDPG and MAUPG with n_step = 1, got algo {} \
                     and n_step {}",
                    self.algo, self.learn.n_step
                ),
            });
        }
        if self.learn.bc_coef > 0.0 && (self.algo.on_policy() || self.learn.n_step != 1) {
            return Err(ConfigError::Invalid {
                key: "learn.bc_coef",
                message: format!(
                    "behaviour cloning towards QLB (default {DEFAULT_BC_COEF} for MADDPG and \
                     MAUPG) is for MADDPG and MAUPG with n_step = 1, got algo {} and n_step {}; \
                     set learn.bc_coef = 0 to train without it",
                    self.algo, self.learn.n_step
                ),
            });
        }
        self.check_bc_teacher()?;
        self.check_bc_policy()?;
        self.check_bc_coef_by_scenario()?;
        if self.algo.on_policy() && self.learn.demo_fraction > 0.0 {
            return Err(ConfigError::Invalid {
                key: "learn.demo_fraction",
                message: format!(
                    "demonstrations are for the off-policy MADDPG and MAUPG, got algo {}: an \
                     on-policy update needs rows from the policy it updates",
                    self.algo
                ),
            });
        }
        if self.actors == 0 || self.actors > crate::ipc::MAX_ACTORS {
            return Err(ConfigError::Invalid {
                key: "actors",
                message: format!("must be in 1..={}, got {}", crate::ipc::MAX_ACTORS, self.actors),
            });
        }
        if self.publish_every == 0 {
            return Err(ConfigError::Invalid {
                key: "publish_every",
                message: "must be at least 1".into(),
            });
        }
        if self.envs_per_actor == 0 {
            return Err(ConfigError::Invalid {
                key: "envs_per_actor",
                message: "must be at least 1".into(),
            });
        }
        if self.eval_episodes == 0 {
            return Err(ConfigError::Invalid {
                key: "eval_episodes",
                message: "must be at least 1".into(),
            });
        }
        Ok(())
    }

    /// `[learn] bc_teacher`: scenario names among the run's, none its own teacher, and only
    /// where the actor sees the scenario one-hot and cloning is on.
    fn check_bc_teacher(&self) -> Result<(), ConfigError> {
        let t = &self.learn.bc_teacher;
        if t.is_empty() {
            return Ok(());
        }
        let invalid = |message: String| ConfigError::Invalid { key: "learn.bc_teacher", message };
        if !self.algo.onehot() || self.algo.on_policy() {
            return Err(invalid(format!(
                "a scenario's policy as the cloning teacher needs the universal off-policy \
                 actor (algo maupg), got algo {}",
                self.algo
            )));
        }
        if self.learn.bc_coef <= 0.0 {
            return Err(invalid(
                "has no effect with learn.bc_coef = 0: set bc_coef > 0 or drop bc_teacher".into(),
            ));
        }
        for (student, teacher) in t {
            for name in [student, teacher] {
                self.run_scenario(name).map_err(invalid)?;
            }
            if student == teacher {
                return Err(invalid(format!("`{student}` cannot be its own teacher")));
            }
        }
        Ok(())
    }

    /// `[learn.bc_coef_by_scenario]`: scenario names among the run's, for the universal
    /// off-policy actor (whose rows carry the one-hot that picks the weight) with cloning on.
    fn check_bc_coef_by_scenario(&self) -> Result<(), ConfigError> {
        let t = &self.learn.bc_coef_by_scenario;
        if t.is_empty() {
            return Ok(());
        }
        let invalid =
            |message: String| ConfigError::Invalid { key: "learn.bc_coef_by_scenario", message };
        if !self.algo.onehot() || self.algo.on_policy() {
            return Err(invalid(format!(
                "a cloning weight per scenario needs the universal off-policy actor (algo \
                 maupg), whose rows carry the scenario one-hot, got algo {}; a single-scenario \
                 run sets learn.bc_coef",
                self.algo
            )));
        }
        if self.learn.bc_coef <= 0.0 {
            return Err(invalid(
                "has no effect with learn.bc_coef = 0 (cloning is off): set bc_coef > 0 or \
                 drop bc_coef_by_scenario"
                    .into(),
            ));
        }
        for name in t.keys() {
            self.run_scenario(name).map_err(invalid)?;
        }
        Ok(())
    }

    /// `[learn.bc_policy]`: scenario names among the run's, none cloning a `bc_teacher` too,
    /// for an off-policy learner with cloning on. (Whether the checkpoint is there and fits
    /// is the launcher's check, before anything starts.)
    fn check_bc_policy(&self) -> Result<(), ConfigError> {
        let Some(p) = &self.learn.bc_policy else {
            return Ok(());
        };
        let invalid = |message: String| ConfigError::Invalid { key: "learn.bc_policy", message };
        if self.algo.on_policy() {
            return Err(invalid(format!(
                "a cloning teacher is for the off-policy MADDPG and MAUPG, got algo {}",
                self.algo
            )));
        }
        if self.learn.bc_coef <= 0.0 {
            return Err(invalid(
                "has no effect with learn.bc_coef = 0: set bc_coef > 0 or drop bc_policy".into(),
            ));
        }
        if p.scenarios.is_empty() {
            return Err(invalid("`scenarios` is empty: name the scenarios that clone it".into()));
        }
        let mut taught = Vec::new();
        for name in &p.scenarios {
            taught.push(self.run_scenario(name).map_err(invalid)?);
            if self.learn.bc_teacher.contains_key(name) {
                return Err(invalid(format!(
                    "`{name}` already has a teacher in learn.bc_teacher: one teacher per scenario"
                )));
            }
        }
        let ids = crate::scenario::parse_scenarios(&self.scenarios)
            .map_err(|e| invalid(e.to_string()))?;
        if !self.algo.onehot() && !ids.iter().all(|id| taught.contains(id)) {
            return Err(invalid(format!(
                "algo {} sees no scenario one-hot, so its rows cannot be told apart: name every \
                 scenario of the run (`{}`) or train maupg",
                self.algo, self.scenarios
            )));
        }
        Ok(())
    }

    /// The id of scenario `name`, which must be among the run's (the message otherwise).
    fn run_scenario(&self, name: &str) -> Result<usize, String> {
        let ids = crate::scenario::parse_scenarios(&self.scenarios).map_err(|e| e.to_string())?;
        let id = crate::scenario::scenario_id(name).map_err(|e| e.to_string())?;
        if !ids.contains(&id) {
            return Err(format!(
                "`{name}` is not among this run's scenarios (`{}`)",
                self.scenarios
            ));
        }
        Ok(id)
    }

    /// The resolved configuration as TOML (what the run directory keeps).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config serialises")
    }
}

#[cfg(test)]
mod train_tests {
    use super::*;

    #[test]
    fn budgets_parse() {
        assert_eq!(Budget::parse("90s").unwrap(), Budget::Seconds(90.0));
        assert_eq!(Budget::parse("10m").unwrap(), Budget::Seconds(600.0));
        assert_eq!(Budget::parse("5M").unwrap(), Budget::EnvSteps(5_000_000));
        assert_eq!(Budget::parse("200k").unwrap(), Budget::EnvSteps(200_000));
        assert_eq!(Budget::parse("1234").unwrap(), Budget::EnvSteps(1234));
        for bad in ["", "10x", "-5m", "0", "m"] {
            assert!(Budget::parse(bad).is_err(), "{bad}");
        }
        // Written back in the shortest exact form, which parses to the same budget.
        for (text, shown) in [
            ("60m", "1h"),
            ("90s", "90s"),
            ("1.5m", "90s"),
            ("0.5s", "0.5s"),
            ("600s", "10m"),
            ("2000k", "2M"),
            ("2.5k", "2500"),
            ("500k", "500k"),
        ] {
            let b = Budget::parse(text).unwrap();
            assert_eq!(b.to_string(), shown);
            assert_eq!(Budget::parse(shown).unwrap(), b);
        }
        // In a config file: typed when read; an unknown form is an error naming the key.
        let c: TrainConfig =
            toml::from_str("budget = \"5M\"\nalgo = \"mappo\"\nbehaviour = \"qlb\"").unwrap();
        assert_eq!(c.budget, Budget::EnvSteps(5_000_000));
        assert_eq!((c.algo, c.behaviour), (Algo::Mappo, Behaviour::Qlb));
        let text = toml::to_string(&c).unwrap();
        assert!(text.contains("budget = \"5M\"") && text.contains("algo = \"mappo\""), "{text}");
        for (bad, needle) in [
            ("budget = \"soon\"", "`soon`: expected a time"),
            ("algo = \"dqn\"", "unknown algorithm `dqn`"),
            ("behaviour = \"lazy\"", "unknown variant `lazy`"),
        ] {
            let err = toml::from_str::<TrainConfig>(bad).unwrap_err().to_string();
            assert!(err.contains(needle), "{bad}: {err}");
        }
    }

    #[test]
    fn updates_start_late_then_follow_the_replay_ratio() {
        let l = LearnConfig {
            batch_size: 100,
            learning_starts: 1000,
            replay_ratio: 2.0,
            ..LearnConfig::default()
        };
        assert!(!l.update_due(0, 5000, 999), "before learning_starts");
        assert!(l.update_due(0, 5000, 1000));
        // 2 samples per received step: 5000 steps allow 10000 samples = 100 batches.
        assert!(l.update_due(9900, 5000, 5000));
        assert!(!l.update_due(10_000, 5000, 5000));
    }

    #[test]
    fn a_long_off_policy_run_gets_a_teacher_stage_with_its_share_of_the_budget() {
        let run = |algo, budget: &str| TrainConfig {
            algo,
            budget: Budget::parse(budget).unwrap(),
            ..TrainConfig::default()
        };
        let plan = |c: &TrainConfig| c.teacher_plan(Placement::Distributed).unwrap();
        // auto: from a 30-minute (20M-env-step) run on, three quarters to the teacher.
        let p = plan(&run(Algo::Maupg, "1h")).unwrap();
        assert_eq!((p.teacher, p.student), (Budget::Seconds(2700.0), Budget::Seconds(900.0)));
        let p = plan(&run(Algo::Maddpg, "20M")).unwrap();
        assert_eq!(p.teacher, Budget::EnvSteps(15_000_000));
        assert_eq!(p.student, Budget::EnvSteps(5_000_000));
        for short in ["3m", "29m", "10M"] {
            assert_eq!(plan(&run(Algo::Maupg, short)), None, "{short}");
        }
        // The teacher's own budget: the student gets the run's.
        let mut c = run(Algo::Maupg, "2570000");
        c.teacher.budget = Some(Budget::EnvSteps(40_000_000));
        let p = plan(&c).unwrap();
        assert_eq!((p.teacher, p.student), (Budget::EnvSteps(40_000_000), c.budget));
        // No stage: on-policy, cloning off, a named teacher, `none`, scripted, multi-host.
        assert_eq!(plan(&run(Algo::Mappo, "1h")), None);
        let mut off = run(Algo::Maupg, "1h");
        off.learn.bc_coef = 0.0;
        assert_eq!(plan(&off), None);
        let mut named = run(Algo::Maupg, "1h");
        named.learn.bc_policy =
            Some(BcPolicy { checkpoint: "t".into(), scenarios: vec!["street".into()] });
        assert_eq!(plan(&named), None);
        let mut none = run(Algo::Maupg, "1h");
        none.teacher.algo = TeacherAlgo::None;
        assert_eq!(plan(&none), None);
        let mut qlb = run(Algo::Maupg, "1h");
        qlb.behaviour = Behaviour::Qlb;
        assert_eq!(plan(&qlb), None);
        assert_eq!(run(Algo::Maupg, "1h").teacher_plan(Placement::MultiHost).unwrap(), None);
        assert_eq!(run(Algo::Maupg, "1h").teacher_plan(Placement::Serial).unwrap(), None);
        // `mappo` always trains one, or says why it cannot.
        let mut short = run(Algo::Maupg, "3m");
        short.teacher.algo = TeacherAlgo::Mappo;
        assert_eq!(plan(&short).unwrap().teacher, Budget::Seconds(135.0));
        let err = short.teacher_plan(Placement::MultiHost).unwrap_err().to_string();
        assert!(err.contains("teacher.algo") && err.contains("--hosts"), "{err}");
        let err = short.teacher_plan(Placement::Serial).unwrap_err().to_string();
        assert!(err.contains("drop --serial"), "{err}");
        short.algo = Algo::Mappo;
        assert!(short
            .teacher_plan(Placement::Distributed)
            .unwrap_err()
            .to_string()
            .contains("on-policy"));
        // Bad values name their key.
        for (t, key) in [
            (TeacherConfig { share: 1.0, ..TeacherConfig::default() }, "teacher.share"),
            (TeacherConfig { bc_coef: 0.0, ..TeacherConfig::default() }, "teacher.bc_coef"),
            (TeacherConfig { pick_episodes: 0, ..TeacherConfig::default() }, "pick_episodes"),
        ] {
            let c = TrainConfig { teacher: t, ..TrainConfig::default() };
            assert!(c.validate().unwrap_err().to_string().contains(key), "{key}");
        }
        let text = "[teacher]\nalgo = \"mappo\"\nbudget = \"40M\"\n";
        let c: TrainConfig = toml::from_str(text).unwrap();
        assert_eq!(c.teacher.budget, Some(Budget::EnvSteps(40_000_000)));
        assert!(toml::from_str::<TrainConfig>("[teacher]\nalgo = \"ppo\"\n").is_err());
    }

    #[test]
    fn the_student_clones_its_teacher_on_the_picked_scenarios_and_qlb_elsewhere() {
        let plan =
            TeacherPlan { teacher: Budget::Seconds(2700.0), student: Budget::Seconds(900.0) };
        let c = TrainConfig { budget: Budget::Seconds(3600.0), ..TrainConfig::default() };
        let s = c.with_teacher("/runs/t".into(), &["street".into()], plan);
        assert_eq!(s.budget, plan.student);
        assert_eq!((s.teacher.algo, s.teacher.budget), (TeacherAlgo::Mappo, Some(plan.teacher)));
        let p = s.learn.bc_policy.as_ref().unwrap();
        assert_eq!(
            (p.checkpoint.to_str(), &p.scenarios[..]),
            (Some("/runs/t"), &["street".into()][..])
        );
        // Street at the teacher's weight, the other three towards QLB at the run's.
        assert_eq!(s.learn.bc_coef, 20.0);
        assert_eq!(s.learn.bc_scale("street"), 1.0);
        assert_eq!(s.learn.bc_scale("pie-in-the-face"), 0.5);
        s.validate().unwrap();
        // The plan is kept: planned again, the same budgets.
        assert_eq!(
            s.teacher_plan(Placement::Distributed).unwrap(),
            None,
            "it names its teacher now"
        );
        let none = c.with_teacher("/runs/t".into(), &[], plan);
        assert_eq!(none.teacher_plan(Placement::Distributed).unwrap(), Some(plan));
        assert_eq!((none.learn.bc_policy.is_none(), none.learn.bc_coef), (true, 10.0));
        // All four: one weight, no table.
        let all: Vec<String> =
            crate::scenario::SCENARIO_NAMES.iter().map(|n| n.to_string()).collect();
        let s = c.with_teacher("/runs/t".into(), &all, plan);
        assert!(s.learn.bc_coef_by_scenario.is_empty() && s.learn.bc_coef == 20.0);
        // The teacher: MAPPO's own defaults, the run's scenarios, seed and sim choices.
        let mut c = TrainConfig { seed: 7, scenarios: "street".into(), ..TrainConfig::default() };
        c.sim.max_steps = 123;
        c.sim_keys_set = vec!["max_steps".into()];
        let t = c.teacher_config(plan.teacher);
        assert_eq!((t.algo, t.seed, t.scenarios.as_str()), (Algo::Mappo, 7, "street"));
        assert_eq!((t.learn.bc_coef, t.sim.credit, t.sim.max_steps), (0.0, 0.0, 123));
        assert_eq!(t.teacher.algo, TeacherAlgo::None);
        t.validate().unwrap();
    }

    #[test]
    fn train_config_round_trips_and_rejects_unknown_keys() {
        let c = TrainConfig::default();
        let back: TrainConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back, c);
        assert!(toml::from_str::<TrainConfig>("[learn]\nlr_rate = 1.0\n").is_err());
    }

    #[test]
    fn n_step_discounts_and_is_for_off_policy_learners_only() {
        // Without cloning, which wants one-step rows.
        let l = LearnConfig { gamma: 0.9, n_step: 3, bc_coef: 0.0, ..LearnConfig::default() };
        assert!((l.bootstrap_discount() - 0.729).abs() < 1e-12);
        assert_eq!(LearnConfig::default().bootstrap_discount(), 0.95);
        for bad in [0, MAX_N_STEP + 1] {
            let err = LearnConfig { n_step: bad, ..l.clone() }.validate().unwrap_err();
            assert!(err.to_string().contains("learn.n_step"), "{err}");
        }
        let maupg = TrainConfig { learn: l.clone(), ..TrainConfig::default() };
        maupg.validate().unwrap();
        let mappo = TrainConfig { algo: Algo::Mappo, learn: l, ..TrainConfig::default() };
        let err = mappo.validate().unwrap_err().to_string();
        assert!(err.contains("learn.n_step") && err.contains("gae_lambda"), "{err}");
    }

    #[test]
    fn behaviour_cloning_is_annealed_validated_and_carried_in_the_rows() {
        let l = LearnConfig { bc_coef: 2.0, bc_anneal_steps: 1000, ..LearnConfig::default() };
        assert_eq!((l.bc_weight(0), l.bc_weight(500), l.bc_weight(5000)), (2.0, 1.0, 0.0));
        let held = LearnConfig { bc_anneal_steps: 0, ..l.clone() };
        assert_eq!(held.bc_weight(u64::MAX), 2.0, "held for the whole run");
        assert_eq!(LearnConfig::default().bc_weight(0), DEFAULT_BC_COEF, "MAUPG's default");
        assert_eq!(LearnConfig::reference().bc_weight(0), 0.0, "none in SPEC's reference");
        for bad in [-0.5, f64::NAN, f64::INFINITY] {
            let err = LearnConfig { bc_coef: bad, ..l.clone() }.validate().unwrap_err();
            assert!(err.to_string().contains("learn.bc_coef"), "{bad}: {err}");
        }
        let maupg = TrainConfig { learn: l.clone(), ..TrainConfig::default() };
        maupg.validate().unwrap();
        let rows = |c: &TrainConfig| crate::TrainSpec::from_config(c).unwrap().rows();
        assert!(rows(&maupg).teacher, "its rows carry QLB's actions");
        assert!(rows(&TrainConfig::default()).teacher, "cloning is MAUPG's default");
        let none = LearnConfig { bc_coef: 0.0, ..LearnConfig::default() };
        assert!(!rows(&TrainConfig { learn: none, ..TrainConfig::default() }).teacher);
        for bad in [
            TrainConfig { algo: Algo::Mappo, learn: l.clone(), ..TrainConfig::default() },
            TrainConfig { learn: LearnConfig { n_step: 3, ..l }, ..TrainConfig::default() },
        ] {
            let err = bad.validate().unwrap_err().to_string();
            assert!(err.contains("learn.bc_coef") && err.contains("n_step = 1"), "{err}");
        }
    }

    #[test]
    fn a_bc_teacher_is_another_of_the_run_s_scenarios_for_maupg_with_cloning() {
        let text = "[learn.bc_teacher]\nrandom-landmark = \"pie-in-the-face\"\n";
        let c: TrainConfig = toml::from_str(text).unwrap();
        c.validate().unwrap();
        assert_eq!(c.learn.bc_teacher["random-landmark"], "pie-in-the-face");
        let back: TrainConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back.learn, c.learn, "round trip");
        assert!(!TrainConfig::default().to_toml().contains("bc_teacher"), "absent when empty");
        let with = |algo, scenarios: &str, bc_coef, pairs: &[(&str, &str)]| TrainConfig {
            algo,
            scenarios: scenarios.into(),
            learn: LearnConfig {
                bc_coef,
                bc_teacher: pairs.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect(),
                ..LearnConfig::default()
            },
            ..TrainConfig::default()
        };
        let rl_pf = [("random-landmark", "pie-in-the-face")];
        with(Algo::Maupg, "random-landmark,pie-in-the-face", 10.0, &rl_pf).validate().unwrap();
        for (bad, says) in [
            (with(Algo::Maddpg, "all", 10.0, &rl_pf), "algo maddpg"),
            (with(Algo::Maupg, "all", 0.0, &rl_pf), "bc_coef = 0"),
            (with(Algo::Maupg, "random-landmark,street", 10.0, &rl_pf), "`pie-in-the-face` is not"),
            (
                with(Algo::Maupg, "all", 10.0, &[("random-landmark", "mall")]),
                "unknown scenario `mall`",
            ),
            (with(Algo::Maupg, "all", 10.0, &[("street", "street")]), "its own teacher"),
        ] {
            let err = bad.validate().unwrap_err().to_string();
            assert!(err.contains("learn.bc_teacher") && err.contains(says), "{says}: {err}");
        }
    }

    #[test]
    fn a_cloning_weight_per_scenario_scales_bc_coef_on_the_run_s_scenarios_for_maupg() {
        let text = "[learn]\nbc_coef = 10.0\n[learn.bc_coef_by_scenario]\n\
                    random-landmark = 20.0\npie-in-the-face = 5.0\n";
        let c: TrainConfig = toml::from_str(text).unwrap();
        c.validate().unwrap();
        let scales = ["random-landmark", "shopping-mall", "street", "pie-in-the-face"]
            .map(|s| c.learn.bc_scale(s));
        assert_eq!(scales, [2.0, 1.0, 1.0, 0.5], "coef_s / bc_coef, 1 where unnamed");
        let back: TrainConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back.learn, c.learn, "round trip");
        assert!(!TrainConfig::default().to_toml().contains("bc_coef_by_scenario"), "absent");
        assert_eq!(LearnConfig::default().bc_scale("street"), 1.0, "empty: bc_coef everywhere");
        let with = |algo, scenarios: &str, bc_coef, pairs: &[(&str, f64)]| TrainConfig {
            algo,
            scenarios: scenarios.into(),
            learn: LearnConfig {
                bc_coef,
                bc_coef_by_scenario: pairs.iter().map(|(a, c)| (a.to_string(), *c)).collect(),
                ..LearnConfig::default()
            },
            ..TrainConfig::default()
        };
        let rl = [("random-landmark", 20.0)];
        with(Algo::Maupg, "random-landmark,street", 10.0, &rl).validate().unwrap();
        with(Algo::Maupg, "all", 10.0, &[("street", 0.0)]).validate().unwrap();
        for (bad, says) in [
            (with(Algo::Maddpg, "random-landmark", 10.0, &rl), "algo maddpg"),
            (with(Algo::Mappo, "all", 0.0, &rl), "algo mappo"),
            (with(Algo::Maupg, "all", 0.0, &rl), "bc_coef = 0"),
            (with(Algo::Maupg, "street", 10.0, &rl), "`random-landmark` is not"),
            (with(Algo::Maupg, "all", 10.0, &[("mall", 5.0)]), "unknown scenario `mall`"),
            (with(Algo::Maupg, "all", 10.0, &[("street", -1.0)]), "`street` must be >= 0"),
            (with(Algo::Maupg, "all", 10.0, &[("street", f64::NAN)]), "must be >= 0"),
        ] {
            let err = bad.validate().unwrap_err().to_string();
            assert!(
                err.contains("learn.bc_coef_by_scenario") && err.contains(says),
                "{says}: {err}"
            );
        }
    }

    #[test]
    fn a_bc_policy_names_the_run_s_scenarios_for_an_off_policy_learner_with_cloning() {
        let text = "[learn.bc_policy]\ncheckpoint = \"runs/mappo\"\nscenarios = [\"street\"]\n";
        let c: TrainConfig = toml::from_str(text).unwrap();
        c.validate().unwrap();
        let p = c.learn.bc_policy.as_ref().unwrap();
        assert_eq!(
            (p.checkpoint.to_str(), &p.scenarios[..]),
            (Some("runs/mappo"), &["street".to_string()][..])
        );
        let back: TrainConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back.learn, c.learn, "round trip");
        assert!(!TrainConfig::default().to_toml().contains("bc_policy"), "absent when unset");
        assert!(toml::from_str::<TrainConfig>("[learn.bc_policy]\ncheckpoint = \"x\"\n").is_err());
        let with = |algo, scenarios: &str, bc_coef, names: &[&str], teacher: &[(&str, &str)]| {
            TrainConfig {
                algo,
                scenarios: scenarios.into(),
                learn: LearnConfig {
                    bc_coef,
                    bc_policy: Some(BcPolicy {
                        checkpoint: "runs/mappo".into(),
                        scenarios: names.iter().map(|s| s.to_string()).collect(),
                    }),
                    bc_teacher: teacher
                        .iter()
                        .map(|(a, b)| (a.to_string(), b.to_string()))
                        .collect(),
                    ..LearnConfig::default()
                },
                ..TrainConfig::default()
            }
        };
        with(Algo::Maddpg, "street", 10.0, &["street"], &[]).validate().unwrap();
        let rl_pf = [("random-landmark", "pie-in-the-face")];
        with(Algo::Maupg, "all", 10.0, &["street"], &rl_pf).validate().unwrap();
        for (bad, says) in [
            (with(Algo::Mappo, "all", 0.0, &["street"], &[]), "algo mappo"),
            (with(Algo::Maupg, "all", 0.0, &["street"], &[]), "bc_coef = 0"),
            (with(Algo::Maupg, "all", 10.0, &[], &[]), "is empty"),
            (with(Algo::Maddpg, "random-landmark", 10.0, &["street"], &[]), "`street` is not"),
            (with(Algo::Maupg, "all", 10.0, &["mall"], &[]), "unknown scenario `mall`"),
            (with(Algo::Maupg, "all", 10.0, &["random-landmark"], &rl_pf), "one teacher per"),
            (with(Algo::Maddpg, "street,shopping-mall", 10.0, &["street"], &[]), "every scenario"),
            (
                with(Algo::Maddpg, "street,shopping-mall", 10.0, &["street", "street"], &[]),
                "every scenario",
            ),
        ] {
            let err = bad.validate().unwrap_err().to_string();
            assert!(err.contains("learn.bc_policy") && err.contains(says), "{says}: {err}");
        }
    }

    #[test]
    fn decomposed_critics_are_for_one_step_off_policy_learners() {
        let l = LearnConfig { decomposed_critics: true, ..LearnConfig::default() };
        let maupg = TrainConfig { learn: l.clone(), ..TrainConfig::default() };
        maupg.validate().unwrap();
        let rows = |c: &TrainConfig| crate::TrainSpec::from_config(c).unwrap().rows();
        assert!(rows(&maupg).individual, "its rows carry the individual reward");
        assert!(!rows(&TrainConfig::default()).individual);
        for bad in [
            TrainConfig { algo: Algo::Mappo, learn: l.clone(), ..TrainConfig::default() },
            TrainConfig { learn: LearnConfig { n_step: 3, ..l }, ..TrainConfig::default() },
        ] {
            let err = bad.validate().unwrap_err().to_string();
            assert!(err.contains("learn.decomposed_critics"), "{err}");
        }
    }

    #[test]
    fn demonstrators_are_a_rounded_share_of_the_envs_annealed_to_none() {
        let l = LearnConfig::default();
        assert_eq!(l.demo_envs(0, 8), 0, "none by default");
        let l = LearnConfig { demo_fraction: 0.25, ..LearnConfig::default() };
        assert_eq!((l.demo_envs(0, 8), l.demo_envs(u64::MAX, 8)), (2, 2), "held");
        assert_eq!(LearnConfig { demo_fraction: 1.0, ..l.clone() }.demo_envs(7, 8), 8);
        let l = LearnConfig { demo_fraction: 0.5, demo_anneal_steps: 1000, ..l };
        assert_eq!(l.demo_envs(0, 8), 4);
        assert_eq!(l.demo_envs(500, 8), 2);
        assert_eq!(l.demo_envs(1000, 8), 0);
        assert_eq!(l.demo_envs(u64::MAX, 8), 0);
        for bad in [-0.1, 1.5, f64::NAN] {
            let err = LearnConfig { demo_fraction: bad, ..LearnConfig::default() }.validate();
            assert!(err.unwrap_err().to_string().contains("learn.demo_fraction"));
        }
        let demo = LearnConfig { demo_fraction: 0.25, ..LearnConfig::default() };
        TrainConfig { learn: demo.clone(), ..TrainConfig::default() }.validate().unwrap();
        let demo = LearnConfig { bc_coef: 0.0, ..demo };
        let mappo = TrainConfig { algo: Algo::Mappo, learn: demo, ..TrainConfig::default() };
        let err = mappo.validate().unwrap_err().to_string();
        assert!(err.contains("learn.demo_fraction") && err.contains("mappo"), "{err}");
    }

    #[test]
    fn the_exploration_noise_anneals_linearly_then_holds() {
        let l = LearnConfig::default();
        assert_eq!(l.explore_noise(0), 1.0);
        assert_eq!(l.explore_noise(u64::MAX), 1.0, "no schedule by default");
        let l = LearnConfig {
            explore_anneal_steps: 1000,
            explore_noise_end: 0.2,
            ..LearnConfig::default()
        };
        assert_eq!(l.explore_noise(0), 1.0);
        assert!((l.explore_noise(500) - 0.6).abs() < 1e-12);
        assert!((l.explore_noise(1000) - 0.2).abs() < 1e-12);
        assert!((l.explore_noise(5000) - 0.2).abs() < 1e-12);
        LearnConfig { explore_noise_end: 0.0, ..l.clone() }.validate().unwrap();
        let bad = LearnConfig { explore_noise_end: -0.1, ..l };
        assert!(bad.validate().unwrap_err().to_string().contains("explore_noise_end"));
    }
}

#[cfg(test)]
mod committed_configs {
    use super::*;

    fn load(name: &str) -> TrainConfig {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs").join(name);
        let c = TrainConfig::load(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        c.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
        c
    }

    #[test]
    fn mappo_defaults_to_spec_s_reward_unless_the_file_sets_it() {
        let mut c = TrainConfig { algo: Algo::Mappo, ..TrainConfig::default() };
        c.apply_algo_defaults();
        assert_eq!((c.sim.credit, c.sim.soft_cover, c.sim.alpha), (0.0, 0.0, Some(MAPPO_ALPHA)));
        assert_eq!((c.sim.ring_inner, c.learn.bc_coef), (SPEC_RING_INNER, 0.0));
        c.validate().unwrap();
        let mut m = TrainConfig::default();
        m.apply_algo_defaults();
        assert_eq!((m.sim.credit, m.sim.soft_cover), (1.0, 0.02), "MAUPG keeps its defaults");
        assert_eq!((m.sim.ring_inner, m.learn.bc_coef), (DEFAULT_RING_INNER, DEFAULT_BC_COEF));
        assert_eq!(m.sim.alpha, None);
        let dir = tempfile::Builder::new().prefix("bg-cfg-").tempdir().unwrap().keep();
        let p = dir.join("c.toml");
        std::fs::write(&p, "algo = \"mappo\"\n[sim]\ncredit = 0.5\nalpha = 3.0\n").unwrap();
        let mut f = TrainConfig::load(&p).unwrap();
        f.apply_algo_defaults();
        assert_eq!((f.sim.credit, f.sim.soft_cover), (0.5, 0.0), "the file's credit stays");
        assert_eq!(f.sim.alpha, Some(3.0));
        // Per-scenario team weights are the file's too: MAPPO's alpha stays off them.
        std::fs::write(&p, "algo = \"mappo\"\n[sim.weights]\nstreet = { alpha = 5.0 }\n").unwrap();
        let mut f = TrainConfig::load(&p).unwrap();
        f.apply_algo_defaults();
        assert_eq!(f.sim.alpha, None);
        assert_eq!(f.sim.reward_weights("street", (2.5, 2.0)), (5.0, 2.0));
        // A MAPPO file that asks for cloning keeps it, and is refused by name.
        std::fs::write(&p, "algo = \"mappo\"\n[learn]\nbc_coef = 1.0\n").unwrap();
        let mut f = TrainConfig::load(&p).unwrap();
        f.apply_algo_defaults();
        assert_eq!(f.learn.bc_coef, 1.0);
        assert!(f.validate().unwrap_err().to_string().contains("learn.bc_coef"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn every_committed_config_loads() {
        for name in ["reference.toml", "paper.toml", "fast.toml"] {
            load(name);
        }
    }

    #[test]
    fn the_paper_config_is_the_defaults() {
        // the winning settings are the defaults and the paper's config.
        let c = load("paper.toml");
        assert_eq!(c.learn, TrainConfig::default().learn);
        assert_eq!(c.sim, TrainConfig::default().sim);
        assert_eq!(c.to_toml(), TrainConfig::default().to_toml());
    }

    #[test]
    fn the_reference_config_is_spec_s_reference() {
        let c = load("reference.toml");
        let spec = LearnConfig {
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
        };
        assert_eq!(LearnConfig::reference(), spec);
        assert_eq!(c.learn, spec);
        // SPEC's reward: the shared team term and the flat ring term, random layouts.
        let sim = SimConfig {
            credit: 0.0,
            soft_cover: 0.0,
            ring_shaping: RingShaping::Flat,
            ring_inner: 0.2,
            layouts: 0,
            alpha: None,
            beta: None,
            weights: BTreeMap::new(),
            ..SimConfig::default()
        };
        assert_eq!(c.sim, sim);
        // Trained on its own, whatever the budget: no teacher stage.
        assert_eq!(c.teacher.algo, TeacherAlgo::None);
        let long = TrainConfig { budget: Budget::Seconds(3600.0), ..c };
        assert_eq!(long.teacher_plan(Placement::Distributed).unwrap(), None);
    }
}
