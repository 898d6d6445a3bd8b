//! A run's configuration in layers. What a file, a sweep point or a flag says is a
//! [`ConfigLayer`]: a TOML table in which every key is optional. [`ConfigLayer::resolve`] is
//! the one step that turns it into the typed [`TrainConfig`]: the layer over the defaults of
//! the run's algorithm ([`TrainConfig::defaults_for`]). No other code asks which keys a file
//! set, but the teacher stage, whose MAPPO team takes its student's `[sim]` choices
//! ([`TrainConfig::teacher_config`]).

use super::*;

/// One layer of a run's configuration as written: every key optional. Checked against the
/// schema when made, so an unknown key or a value of the wrong type fails there, naming it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ConfigLayer {
    table: toml::Table,
}

impl ConfigLayer {
    /// Read a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Read { path: p.clone(), source })?;
        Self::parse(&text, &p)
    }

    /// Parse a TOML document (`path` names it in errors).
    pub fn parse(text: &str, path: &str) -> Result<Self, ConfigError> {
        let parse =
            |e: toml::de::Error| ConfigError::Parse { path: path.into(), message: e.to_string() };
        // The schema, with the parser's line and key in its message.
        toml::from_str::<TrainConfig>(text).map_err(parse)?;
        Ok(Self { table: toml::from_str(text).map_err(parse)? })
    }

    /// The algorithm this layer names, if it names one.
    pub fn algo(&self) -> Option<Algo> {
        self.table.get("algo").and_then(|v| v.as_str()).and_then(|s| Algo::parse(s).ok())
    }

    /// This layer with `algo` set over whatever it said (`train --algo`).
    pub fn with_algo(mut self, algo: Algo) -> Self {
        self.table.insert("algo".into(), algo.name().into());
        self
    }

    /// This layer with the key at `path` (`["teacher", "algo"]`) set to `value` over whatever it
    /// said (a command-line flag).
    pub fn with(mut self, path: &[&str], value: impl Serialize) -> Self {
        let value = toml::Value::try_from(value).expect("a flag's value serialises");
        let (last, sections) = path.split_last().expect("a key");
        let mut t = &mut self.table;
        for k in sections {
            let entry = t.entry(k.to_string()).or_insert_with(|| toml::Table::new().into());
            t = entry.as_table_mut().expect("a section of the schema is a table");
        }
        t.insert(last.to_string(), value);
        self
    }

    /// What this layer says at `path`, if anything.
    fn at(&self, path: &[String]) -> Option<&toml::Value> {
        let (first, rest) = path.split_first()?;
        rest.iter().try_fold(self.table.get(first)?, |v, k| v.get(k))
    }

    /// Does this layer set the key at `path` (`["sim", "credit"]`)?
    pub fn sets(&self, path: &[&str]) -> bool {
        let mut t = &self.table;
        for (i, k) in path.iter().enumerate() {
            match t.get(*k) {
                Some(toml::Value::Table(inner)) if i + 1 < path.len() => t = inner,
                Some(_) => return i + 1 == path.len(),
                None => return false,
            }
        }
        false
    }

    /// Does this layer set a team weight of its own for some scenario (`[sim.weights]
    /// NAME.alpha`)? Those ask for that weight: an algorithm's global `alpha` default would
    /// apply over them.
    fn sets_scenario_alpha(&self) -> bool {
        let weights = self.table.get("sim").and_then(|s| s.get("weights"));
        weights
            .and_then(|w| w.as_table())
            .is_some_and(|w| w.values().any(|v| v.get("alpha").is_some()))
    }

    /// The typed configuration: this layer over the defaults of its algorithm (`algo`, or the
    /// default algorithm's).
    pub fn resolve(&self) -> Result<TrainConfig, ConfigError> {
        let algo = self.algo().unwrap_or(TrainConfig::default().algo);
        let mut base = table_of(&TrainConfig::defaults_for(algo));
        if self.sets_scenario_alpha() && !self.sets(&["sim", "alpha"]) {
            if let Some(toml::Value::Table(sim)) = base.get_mut("sim") {
                sim.remove("alpha");
            }
        }
        merge(&mut base, &self.table);
        let parse = |e: toml::de::Error| ConfigError::Parse {
            path: "the resolved configuration".into(),
            message: e.to_string(),
        };
        let cfg: TrainConfig = toml::Value::Table(base).try_into().map_err(parse)?;
        // A MAPPO or IPPO run has no teacher stage: a `[teacher]` here (a file shared with
        // off-policy runs) is not part of it, but it must still be valid and not ask for one.
        if let (true, Some(t)) = (cfg.algo.on_policy(), self.table.get("teacher")) {
            let t: TeacherConfig = t.clone().try_into().map_err(parse)?;
            t.validate()?;
            if t.algo == TeacherAlgo::Mappo {
                return Err(ConfigError::Invalid {
                    key: "teacher.algo",
                    message: format!(
                        "\"mappo\": no teacher stage here: algo {} is on-policy and clones \
                         nothing; set [teacher] algo = \"none\"",
                        cfg.algo
                    ),
                });
            }
        }
        Ok(cfg)
    }
}

impl ConfigLayer {
    /// `cfg`, resolved from this layer, as a run of `to`: every key this layer leaves to
    /// `cfg.algo`'s default takes `to`'s default instead; everything else is `cfg`'s,
    /// including what was set on it since it was resolved.
    pub fn switch(&self, cfg: &TrainConfig, to: Algo) -> TrainConfig {
        let theirs = table_of(&TrainConfig::defaults_for(to));
        let ours = table_of(&TrainConfig::defaults_for(cfg.algo));
        let mut out = table_of(cfg);
        self.switch_table(&mut out, &ours, &theirs, &mut Vec::new());
        out.insert("algo".into(), to.name().into());
        toml::Value::Table(out).try_into().expect("a configuration of known keys reads back")
    }

    fn switch_table(
        &self,
        out: &mut toml::Table,
        ours: &toml::Table,
        theirs: &toml::Table,
        path: &mut Vec<String>,
    ) {
        let keep = |layer: &Self, path: &[String]| {
            let p: Vec<&str> = path.iter().map(String::as_str).collect();
            layer.sets(&p) || (p == ["sim", "alpha"] && layer.sets_scenario_alpha())
        };
        for (k, v) in theirs {
            path.push(k.clone());
            match (v, ours.get(k), out.get_mut(k)) {
                (
                    toml::Value::Table(t),
                    Some(toml::Value::Table(o)),
                    Some(toml::Value::Table(x)),
                ) => self.switch_table(x, o, t, path),
                // A section `cfg`'s family has not (`[teacher]` of a MAPPO run, switched to
                // MAUPG): `to`'s defaults under what this layer says there.
                (toml::Value::Table(t), _, None) => {
                    let mut t = t.clone();
                    if let Some(toml::Value::Table(mine)) = self.at(path) {
                        merge(&mut t, mine);
                    }
                    out.insert(k.clone(), t.into());
                }
                _ if ours.get(k) != Some(v) && !keep(self, path) => {
                    out.insert(k.clone(), v.clone());
                }
                _ => {}
            }
            path.pop();
        }
        for k in ours.keys().filter(|k| !theirs.contains_key(*k)) {
            path.push(k.clone());
            if !keep(self, path) {
                out.remove(k);
            }
            path.pop();
        }
    }
}

/// `cfg` as a TOML table (what `config.toml` holds).
pub(super) fn table_of<T: Serialize>(cfg: &T) -> toml::Table {
    match toml::Value::try_from(cfg).expect("a configuration serialises") {
        toml::Value::Table(t) => t,
        other => unreachable!("a configuration serialises to a table, not {other:?}"),
    }
}

/// `top` over `base`, table by table: a key `top` sets replaces `base`'s; a table merges.
fn merge(base: &mut toml::Table, top: &toml::Table) {
    for (k, v) in top {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => merge(b, t),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_layer_resolves_over_its_algorithm_s_defaults_and_says_what_it_sets() {
        let l = ConfigLayer::parse("seed = 3\n[sim]\ncredit = 0.5\n[sim.street]\n", "t").unwrap();
        assert!(l.sets(&["sim", "credit"]) && l.sets(&["seed"]));
        assert!(!l.sets(&["sim", "alpha"]) && !l.sets(&["learn", "bc_coef"]));
        assert!(!l.sets(&["sim", "credit", "x"]) && !l.sets(&[]));
        assert_eq!(l.algo(), None);
        let maupg = l.resolve().unwrap();
        assert_eq!((maupg.algo, maupg.seed, maupg.sim.credit), (Algo::Maupg, 3, 0.5));
        assert_eq!(maupg.learn.bc_coef, DEFAULT_BC_COEF);
        let mappo = l.clone().with_algo(Algo::Mappo).resolve().unwrap();
        assert_eq!((mappo.algo, mappo.sim.credit, mappo.sim.soft_cover), (Algo::Mappo, 0.5, 0.0));
        assert_eq!((mappo.learn.bc_coef, mappo.sim.alpha), (0.0, Some(MAPPO_ALPHA)));
        // The empty layer is the algorithm's defaults; a resolved file resolves to itself.
        for algo in [Algo::Maupg, Algo::Maddpg, Algo::Mappo, Algo::Ippo] {
            let d = ConfigLayer::default().with_algo(algo).resolve().unwrap();
            assert_eq!(d, TrainConfig::defaults_for(algo));
            let again = ConfigLayer::parse(&d.to_toml(), "config.toml").unwrap();
            assert_eq!(again.resolve().unwrap(), d, "{algo}");
        }
    }

    #[test]
    fn a_configuration_switches_algorithm_keeping_what_its_layer_and_code_set() {
        let layer = ConfigLayer::parse("[sim]\nsoft_cover = 0.5\nalpha = 2.0\n", "t").unwrap();
        let mut maupg = layer.resolve().unwrap();
        maupg.seed = 9;
        let mappo = layer.switch(&maupg, Algo::Mappo);
        assert_eq!((mappo.algo, mappo.seed), (Algo::Mappo, 9));
        assert_eq!((mappo.sim.soft_cover, mappo.sim.alpha), (0.5, Some(2.0)), "the layer's");
        assert_eq!((mappo.sim.credit, mappo.sim.ring_inner), (0.0, SPEC_RING_INNER));
        assert_eq!(mappo.learn.bc_coef, 0.0);
        // And back: the keys MAPPO's defaults chose return to MAUPG's.
        let back = layer.switch(&mappo, Algo::Maupg);
        assert_eq!(back, maupg);
        // With nothing set, a switch is the other algorithm's defaults.
        let d = ConfigLayer::default().switch(&TrainConfig::default(), Algo::Ippo);
        assert_eq!(d, TrainConfig::defaults_for(Algo::Ippo));
        // Scenario team weights of the layer's keep MAPPO's global alpha off them.
        let w = ConfigLayer::parse("[sim.weights]\nstreet = { alpha = 5.0 }\n", "t").unwrap();
        assert_eq!(w.switch(&w.resolve().unwrap(), Algo::Mappo).sim.alpha, None);
    }

    #[test]
    fn a_bad_layer_is_refused_naming_the_key() {
        let err = ConfigLayer::parse("[sim]\ncredt = 1.0\n", "f.toml").unwrap_err().to_string();
        assert!(err.contains("f.toml") && err.contains("credt"), "{err}");
        let err = ConfigLayer::parse("seed = \"x\"\n", "f.toml").unwrap_err().to_string();
        assert!(err.contains("seed"), "{err}");
    }
}
