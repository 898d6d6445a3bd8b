//! `[sim]`: the simulator, the threat model's cover and the training reward's terms.

use super::*;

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
