//! The top level of a run's configuration file: `TrainConfig` and its `Budget`.

use super::*;

/// A training run's configuration, resolved and typed: what `bodyguard train` runs and the run
/// directory's `config.toml` holds. Its file form, key by key, is [`TrainFile`]; a file is read
/// through [`ConfigLayer::resolve`], and command-line flags override it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "TrainFile", into = "TrainFile")]
pub struct TrainConfig {
    /// The algorithm ([`TrainFile::algo`]); its family is [`TrainConfig::family`]'s.
    pub algo: Algo,
    /// The scenarios it trains on.
    pub scenarios: Scenarios,
    /// Actor processes.
    pub actors: usize,
    /// Environments each actor steps together (K).
    pub envs_per_actor: usize,
    /// Learner updates between weight broadcasts.
    pub publish_every: u64,
    /// Who chooses the actors' actions.
    pub behaviour: Behaviour,
    /// Wall time or env steps.
    pub budget: Budget,
    /// Run seed.
    pub seed: u64,
    /// Seconds between checkpoints.
    pub checkpoint_every_s: f64,
    /// Episodes per scenario and controller in the final evaluation table.
    pub eval_episodes: u64,
    /// Seconds between time-to-QLB evaluations (0: off).
    pub time_to_qlb_every_s: f64,
    /// Episodes per scenario of each time-to-QLB evaluation.
    pub time_to_qlb_episodes: u64,
    /// `[learn]`: the networks (every algorithm) and the replay learner (MADDPG, MAUPG).
    pub learn: LearnConfig,
    /// `[sim]`: simulator and reward.
    pub sim: SimConfig,
    /// What only the algorithm's family has: `[ppo]` for MAPPO and IPPO; the teacher stage
    /// for MADDPG and MAUPG.
    pub family: Family,
}

/// The settings of one family of algorithms: a resolved configuration holds its algorithm's
/// family's alone ([`Family::of`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Family {
    /// MADDPG and MAUPG: the teacher stage (`[teacher]`), whose universal MAPPO team trains by
    /// `[ppo]`.
    OffPolicy {
        /// `[teacher]`.
        teacher: TeacherConfig,
        /// `[ppo]`: the teacher's.
        teacher_ppo: PpoConfig,
    },
    /// MAPPO and IPPO: their update (`[ppo]`). They train no teacher.
    OnPolicy {
        /// `[ppo]`.
        ppo: PpoConfig,
    },
}

impl Family {
    /// The defaults of `algo`'s family.
    pub fn of(algo: Algo) -> Self {
        if algo.on_policy() {
            Family::OnPolicy { ppo: PpoConfig::default() }
        } else {
            Family::OffPolicy {
                teacher: TeacherConfig::default(),
                teacher_ppo: PpoConfig::default(),
            }
        }
    }

    /// The family of on-policy algorithms?
    pub fn on_policy(&self) -> bool {
        matches!(self, Family::OnPolicy { .. })
    }
}

impl TrainConfig {
    /// `[ppo]`: the run's own update (MAPPO, IPPO) or its teacher's (MADDPG, MAUPG).
    pub fn ppo(&self) -> &PpoConfig {
        match &self.family {
            Family::OffPolicy { teacher_ppo: p, .. } | Family::OnPolicy { ppo: p } => p,
        }
    }

    /// `[ppo]`, to change.
    pub fn ppo_mut(&mut self) -> &mut PpoConfig {
        match &mut self.family {
            Family::OffPolicy { teacher_ppo: p, .. } | Family::OnPolicy { ppo: p } => p,
        }
    }

    /// `[teacher]`: MADDPG and MAUPG have one, MAPPO and IPPO none.
    pub fn teacher(&self) -> Option<&TeacherConfig> {
        match &self.family {
            Family::OffPolicy { teacher, .. } => Some(teacher),
            Family::OnPolicy { .. } => None,
        }
    }

    /// `[teacher]`, to change.
    pub fn teacher_mut(&mut self) -> Option<&mut TeacherConfig> {
        match &mut self.family {
            Family::OffPolicy { teacher, .. } => Some(teacher),
            Family::OnPolicy { .. } => None,
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            algo: Algo::Maupg,
            scenarios: Scenarios::all(),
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
            sim: SimConfig::default(),
            family: Family::of(Algo::Maupg),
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
    /// Read a TOML file: its layer over its algorithm's defaults ([`ConfigLayer::resolve`]).
    /// A run directory's `config.toml`, which sets every key, reads back as it was written.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        ConfigLayer::load(path)?.resolve()
    }

    /// Parse a TOML document (`path` names it in errors), over its algorithm's defaults.
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, ConfigError> {
        ConfigLayer::parse(text, path)?.resolve()
    }

    /// The defaults of a run of `algo`, under every layer. MAPPO and IPPO train on SPEC's
    /// shared team term (`credit = 0`, `soft_cover = 0`, which their centralised value is
    /// made for) weighted `alpha = 20` in every scenario (SPEC's 2-4 let the ring penalty win:
    /// the team settles in the ring and stops screening; the MAPPO screens in
    /// docs/experiments), with SPEC's ring (`ring_inner = 0.2`) and no behaviour cloning
    /// (`bc_coef = 0`: an on-policy update needs the policy's own actions); MADDPG and MAUPG
    /// keep [`TrainConfig::default`]'s (`credit = 1`, `soft_cover = 0.02`, `ring_inner =
    /// 0.15`, `bc_coef = 10`, the scenarios' own alpha, chosen for them by the lever screens
    /// and runs).
    pub fn defaults_for(algo: Algo) -> TrainConfig {
        let mut c = TrainConfig { algo, family: Family::of(algo), ..TrainConfig::default() };
        if algo.on_policy() {
            c.sim.credit = 0.0;
            c.sim.soft_cover = 0.0;
            c.sim.alpha = Some(MAPPO_ALPHA);
            c.sim.ring_inner = SPEC_RING_INNER;
            c.learn.bc_coef = 0.0;
        }
        c
    }

    /// The budgets of the teacher stage (`[teacher]`), where the run has one: `None` for
    /// `algo = "none"`, an on-policy run (which has no `[teacher]`), a run that names its
    /// teacher in `[learn.bc_policy]`, and, under `auto`, a run that does not clone (`bc_coef =
    /// 0`), a scripted `behaviour`, a serial or multi-host run (`placement`) or a teacher
    /// budget below the auto minimum. With `algo = "mappo"`, a run that cannot train one
    /// (scripted, serial, multi-host) is an error naming why.
    pub fn teacher_plan(&self, placement: Placement) -> Result<Option<TeacherPlan>, ConfigError> {
        let Some(t) = self.teacher() else { return Ok(None) };
        let auto = match t.algo {
            TeacherAlgo::None => return Ok(None),
            TeacherAlgo::Auto => true,
            TeacherAlgo::Mappo => false,
        };
        if self.learn.bc_policy.is_some() {
            return Ok(None);
        }
        let cannot = if self.behaviour != Behaviour::Policy {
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
    /// (where `layer`, what this run was resolved from, left a `[sim]` key to this run's
    /// algorithm's default, MAPPO's default), trained on `budget`.
    pub fn teacher_config(&self, layer: &ConfigLayer, budget: Budget) -> TrainConfig {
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
            sim: layer.switch(self, Algo::Mappo).sim,
            family: Family::OnPolicy { ppo: self.ppo().clone() },
            ..TrainConfig::defaults_for(Algo::Mappo)
        };
        t.learn.precision = self.learn.precision;
        t
    }

    /// This run with `plan` written in absolute budgets: `budget` the student's, `[teacher]
    /// budget` the teacher's (so that planned again, or resumed, it gives the same plan).
    pub fn with_plan(&self, plan: TeacherPlan) -> TrainConfig {
        let mut c = self.clone();
        c.budget = plan.student;
        if let Some(t) = c.teacher_mut() {
            t.algo = TeacherAlgo::Mappo;
            t.budget = Some(plan.teacher);
        }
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
        c.learn.bc_coef = c.teacher().map_or(qlb_coef, |t| t.bc_coef);
        {
            for &id in c.scenarios.ids() {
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
        self.ppo().validate()?;
        if let Some(t) = self.teacher() {
            t.validate()?;
        }
        if self.algo.on_policy() != self.family.on_policy() {
            return Err(ConfigError::Invalid {
                key: "algo",
                message: format!(
                    "algo {} holds the settings of the other family of algorithms (built as \
                     TrainConfig::defaults_for of another algorithm, then changed?)",
                    self.algo
                ),
            });
        }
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
        if !self.algo.onehot() && !self.scenarios.ids().iter().all(|id| taught.contains(id)) {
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
        let id = crate::scenario::scenario_id(name).map_err(|e| e.to_string())?;
        if !self.scenarios.contains(id) {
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
            ..TrainConfig::defaults_for(algo)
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
        c.teacher_mut().unwrap().budget = Some(Budget::EnvSteps(40_000_000));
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
        none.teacher_mut().unwrap().algo = TeacherAlgo::None;
        assert_eq!(plan(&none), None);
        let mut qlb = run(Algo::Maupg, "1h");
        qlb.behaviour = Behaviour::Qlb;
        assert_eq!(plan(&qlb), None);
        assert_eq!(run(Algo::Maupg, "1h").teacher_plan(Placement::MultiHost).unwrap(), None);
        assert_eq!(run(Algo::Maupg, "1h").teacher_plan(Placement::Serial).unwrap(), None);
        // `mappo` always trains one, or says why it cannot.
        let mut short = run(Algo::Maupg, "3m");
        short.teacher_mut().unwrap().algo = TeacherAlgo::Mappo;
        assert_eq!(plan(&short).unwrap().teacher, Budget::Seconds(135.0));
        let err = short.teacher_plan(Placement::MultiHost).unwrap_err().to_string();
        assert!(err.contains("teacher.algo") && err.contains("--hosts"), "{err}");
        let err = short.teacher_plan(Placement::Serial).unwrap_err().to_string();
        assert!(err.contains("drop --serial"), "{err}");
        // MAPPO has no teacher stage, and a layer that asks it for one is refused.
        assert!(TrainConfig::defaults_for(Algo::Mappo).teacher().is_none());
        let ask =
            ConfigLayer::parse("algo = \"mappo\"\n[teacher]\nalgo = \"mappo\"\n", "t").unwrap();
        let err = ask.resolve().unwrap_err().to_string();
        assert!(err.contains("teacher.algo") && err.contains("on-policy"), "{err}");
        let auto = ConfigLayer::parse("algo = \"ippo\"\n[teacher]\nshare = 0.5\n", "t").unwrap();
        assert_eq!(
            auto.resolve().unwrap(),
            TrainConfig::defaults_for(Algo::Ippo),
            "not part of it"
        );
        let bad = ConfigLayer::parse("algo = \"mappo\"\n[teacher]\nshare = 2.0\n", "t").unwrap();
        assert!(bad.resolve().unwrap_err().to_string().contains("teacher.share"));
        // Bad values name their key.
        for (t, key) in [
            (TeacherConfig { share: 1.0, ..TeacherConfig::default() }, "teacher.share"),
            (TeacherConfig { bc_coef: 0.0, ..TeacherConfig::default() }, "teacher.bc_coef"),
            (TeacherConfig { pick_episodes: 0, ..TeacherConfig::default() }, "pick_episodes"),
        ] {
            let c = TrainConfig {
                family: Family::OffPolicy { teacher: t, teacher_ppo: PpoConfig::default() },
                ..TrainConfig::default()
            };
            assert!(c.validate().unwrap_err().to_string().contains(key), "{key}");
        }
        let text = "[teacher]\nalgo = \"mappo\"\nbudget = \"40M\"\n";
        let c: TrainConfig = toml::from_str(text).unwrap();
        assert_eq!(c.teacher().unwrap().budget, Some(Budget::EnvSteps(40_000_000)));
        assert!(toml::from_str::<TrainConfig>("[teacher]\nalgo = \"ppo\"\n").is_err());
    }

    #[test]
    fn the_student_clones_its_teacher_on_the_picked_scenarios_and_qlb_elsewhere() {
        let plan =
            TeacherPlan { teacher: Budget::Seconds(2700.0), student: Budget::Seconds(900.0) };
        let c = TrainConfig { budget: Budget::Seconds(3600.0), ..TrainConfig::default() };
        let s = c.with_teacher("/runs/t".into(), &["street".into()], plan);
        assert_eq!(s.budget, plan.student);
        let st = s.teacher().unwrap();
        assert_eq!((st.algo, st.budget), (TeacherAlgo::Mappo, Some(plan.teacher)));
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
        let layer = ConfigLayer::parse("[sim]\nmax_steps = 123\nsoft_cover = 0.5\n", "t").unwrap();
        let mut c = TrainConfig {
            seed: 7,
            scenarios: "street".parse().unwrap(),
            ..layer.resolve().unwrap()
        };
        c.sim.beta = Some(3.0);
        let t = c.teacher_config(&layer, plan.teacher);
        assert_eq!((t.algo, t.seed, t.scenarios.to_string()), (Algo::Mappo, 7, "street".into()));
        assert_eq!((t.learn.bc_coef, t.sim.credit, t.sim.max_steps), (0.0, 0.0, 123));
        assert_eq!((t.sim.soft_cover, t.sim.beta), (0.5, Some(3.0)), "the run's own [sim] choices");
        assert_eq!((t.sim.alpha, t.sim.ring_inner), (Some(MAPPO_ALPHA), SPEC_RING_INNER));
        assert!(t.teacher().is_none(), "MAPPO trains no teacher of its own");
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
        let mappo =
            TrainConfig { algo: Algo::Mappo, learn: l, ..TrainConfig::defaults_for(Algo::Mappo) };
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
        let rows = |c: &TrainConfig| crate::TrainSpec::from_config(c).rows();
        assert!(rows(&maupg).teacher, "its rows carry QLB's actions");
        assert!(rows(&TrainConfig::default()).teacher, "cloning is MAUPG's default");
        let none = LearnConfig { bc_coef: 0.0, ..LearnConfig::default() };
        assert!(!rows(&TrainConfig { learn: none, ..TrainConfig::default() }).teacher);
        for bad in [
            TrainConfig {
                algo: Algo::Mappo,
                learn: l.clone(),
                ..TrainConfig::defaults_for(Algo::Mappo)
            },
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
            scenarios: scenarios.parse().unwrap(),
            learn: LearnConfig {
                bc_coef,
                bc_teacher: pairs.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect(),
                ..LearnConfig::default()
            },
            ..TrainConfig::defaults_for(algo)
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
            scenarios: scenarios.parse().unwrap(),
            learn: LearnConfig {
                bc_coef,
                bc_coef_by_scenario: pairs.iter().map(|(a, c)| (a.to_string(), *c)).collect(),
                ..LearnConfig::default()
            },
            ..TrainConfig::defaults_for(algo)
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
                scenarios: scenarios.parse().unwrap(),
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
                ..TrainConfig::defaults_for(algo)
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
        let rows = |c: &TrainConfig| crate::TrainSpec::from_config(c).rows();
        assert!(rows(&maupg).individual, "its rows carry the individual reward");
        assert!(!rows(&TrainConfig::default()).individual);
        for bad in [
            TrainConfig {
                algo: Algo::Mappo,
                learn: l.clone(),
                ..TrainConfig::defaults_for(Algo::Mappo)
            },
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
        let mappo = TrainConfig {
            algo: Algo::Mappo,
            learn: demo,
            ..TrainConfig::defaults_for(Algo::Mappo)
        };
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
        let c = TrainConfig::defaults_for(Algo::Mappo);
        assert_eq!((c.sim.credit, c.sim.soft_cover, c.sim.alpha), (0.0, 0.0, Some(MAPPO_ALPHA)));
        assert_eq!((c.sim.ring_inner, c.learn.bc_coef), (SPEC_RING_INNER, 0.0));
        c.validate().unwrap();
        let m = TrainConfig::defaults_for(Algo::Maupg);
        assert_eq!(m, TrainConfig::default());
        assert_eq!((m.sim.credit, m.sim.soft_cover), (1.0, 0.02), "MAUPG keeps its defaults");
        assert_eq!((m.sim.ring_inner, m.learn.bc_coef), (DEFAULT_RING_INNER, DEFAULT_BC_COEF));
        assert_eq!(m.sim.alpha, None);
        let dir = tempfile::Builder::new().prefix("bg-cfg-").tempdir().unwrap().keep();
        let p = dir.join("c.toml");
        std::fs::write(&p, "algo = \"mappo\"\n[sim]\ncredit = 0.5\nalpha = 3.0\n").unwrap();
        let f = TrainConfig::load(&p).unwrap();
        assert_eq!((f.sim.credit, f.sim.soft_cover), (0.5, 0.0), "the file's credit stays");
        assert_eq!(f.sim.alpha, Some(3.0));
        // Per-scenario team weights are the file's too: MAPPO's alpha stays off them.
        std::fs::write(&p, "algo = \"mappo\"\n[sim.weights]\nstreet = { alpha = 5.0 }\n").unwrap();
        let f = TrainConfig::load(&p).unwrap();
        assert_eq!(f.sim.alpha, None);
        assert_eq!(f.sim.reward_weights("street", (2.5, 2.0)), (5.0, 2.0));
        // A MAPPO file that asks for cloning keeps it, and is refused by name.
        std::fs::write(&p, "algo = \"mappo\"\n[learn]\nbc_coef = 1.0\n").unwrap();
        let f = TrainConfig::load(&p).unwrap();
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
        assert_eq!(c.teacher().unwrap().algo, TeacherAlgo::None);
        let long = TrainConfig { budget: Budget::Seconds(3600.0), ..c };
        assert_eq!(long.teacher_plan(Placement::Distributed).unwrap(), None);
    }
}
