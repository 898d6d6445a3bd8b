//! What a run trains: the algorithm and the scenarios, read once from its configuration, and
//! the network layout and transition rows they imply. Actors and the learner both derive
//! their layout here, so they cannot disagree about it.

use crate::scenario::N_SCENARIOS;
use crate::{
    Critic, LearnConfig, NetLayout, PpoConfig, RowLayout, SimConfig, TrainConfig, UnknownName,
    ACT_DIM, N_GUARDS, OBS_DIM,
};

/// Which algorithm. In config files and on the command line by its name ([`Algo::NAMES`]);
/// parsed once, when the file or flag is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Algo {
    /// Scenario-specific MADDPG: observations without the one-hot.
    Maddpg,
    /// MAUPG: observations carry the scenario one-hot.
    Maupg,
    /// Universal MAPPO: a shared actor on observation + one-hot + guard index, and a
    /// centralised value function.
    Mappo,
    /// Universal IPPO: MAPPO with a value function on the guard's own observation.
    Ippo,
}

impl Algo {
    /// Every algorithm, as on the command line.
    pub const NAMES: [&'static str; 4] = ["maupg", "maddpg", "mappo", "ippo"];

    /// Name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Maddpg => "maddpg",
            Algo::Maupg => "maupg",
            Algo::Mappo => "mappo",
            Algo::Ippo => "ippo",
        }
    }

    /// Parse a name of [`Algo::NAMES`].
    pub fn parse(s: &str) -> Result<Self, UnknownName> {
        match s {
            "maddpg" => Ok(Algo::Maddpg),
            "maupg" => Ok(Algo::Maupg),
            "mappo" => Ok(Algo::Mappo),
            "ippo" => Ok(Algo::Ippo),
            _ => Err(UnknownName::new("algorithm", s, &Self::NAMES)),
        }
    }

    /// Does the policy see the scenario one-hot?
    pub fn onehot(self) -> bool {
        self != Algo::Maddpg
    }

    /// On-policy (MAPPO, IPPO): rows carry log-probabilities, the learner keeps a rollout.
    pub fn on_policy(self) -> bool {
        matches!(self, Algo::Mappo | Algo::Ippo)
    }

    /// What the second network estimates.
    pub fn critic(self) -> Critic {
        match self {
            Algo::Maddpg | Algo::Maupg => Critic::Q,
            Algo::Mappo => Critic::CentralV,
            Algo::Ippo => Critic::LocalV,
        }
    }
}

/// What to train.
#[derive(Debug, Clone)]
pub struct TrainSpec {
    /// Algorithm.
    pub algo: Algo,
    /// Scenario ids.
    pub scenarios: Vec<usize>,
    /// Environments per scenario.
    pub envs_per_actor: usize,
    /// Run seed (networks, replay sampling, episode seeds).
    pub seed: u64,
    /// Hyper-parameters.
    pub learn: LearnConfig,
    /// MAPPO / IPPO hyper-parameters.
    pub ppo: PpoConfig,
    /// Simulator parameters.
    pub sim: SimConfig,
}

impl TrainSpec {
    /// The spec a run configuration describes.
    pub fn from_config(cfg: &TrainConfig) -> Self {
        Self {
            algo: cfg.algo,
            scenarios: cfg.scenarios.ids().to_vec(),
            envs_per_actor: cfg.envs_per_actor,
            seed: cfg.seed,
            learn: cfg.learn.clone(),
            ppo: cfg.ppo().clone(),
            sim: cfg.sim.clone(),
        }
    }

    /// The network layout this spec trains.
    pub fn layout(&self) -> NetLayout {
        let obs_dim = OBS_DIM + if self.algo.onehot() { N_SCENARIOS } else { 0 };
        NetLayout {
            agents: N_GUARDS,
            obs_dim,
            act_dim: ACT_DIM,
            hidden: self.learn.hidden,
            // MAPPO's actor and value function are always shared by the guards.
            shared: self.learn.shared_networks || self.algo.on_policy(),
            critic: self.algo.critic(),
        }
    }

    /// The transition rows its actors write.
    pub fn rows(&self) -> RowLayout {
        RowLayout::new(&self.layout(), self.algo.on_policy())
            .with_individual(self.learn.decomposed_critics && !self.algo.on_policy())
            .with_teacher(self.learn.bc_coef > 0.0 && !self.algo.on_policy())
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl TryFrom<String> for Algo {
    type Error = UnknownName;
    fn try_from(s: String) -> Result<Self, UnknownName> {
        Algo::parse(&s)
    }
}

impl From<Algo> for String {
    fn from(a: Algo) -> String {
        a.name().into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_algorithm_parses_from_its_name_and_implies_its_layout() {
        for name in Algo::NAMES {
            let algo = Algo::parse(name).unwrap();
            assert_eq!(algo.name(), name);
            let cfg = TrainConfig::defaults_for(algo);
            let spec = TrainSpec::from_config(&cfg);
            let l = spec.layout();
            assert_eq!(l.obs_dim, if name == "maddpg" { OBS_DIM } else { OBS_DIM + N_SCENARIOS });
            assert_eq!(l.shared, algo.on_policy(), "{name}: shared only by default for PPO");
            assert_eq!(spec.rows().on_policy, algo.on_policy());
        }
        let err = Algo::parse("dqn").unwrap_err().to_string();
        assert!(err.contains("`dqn`") && err.contains("maupg, maddpg, mappo, ippo"), "{err}");
        let bad = TrainConfig::from_toml_str("scenarios = \"street,mall\"\n", "t.toml");
        let err = bad.unwrap_err().to_string();
        assert!(err.contains("unknown scenario `mall`") && err.contains("t.toml"), "{err}");
    }
}
