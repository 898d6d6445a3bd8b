//! Scenario names and ids: what a config's `scenarios` means, the index of each scenario's
//! bit in the observation one-hot, and what a checkpoint records. The simulator's registry
//! (`bodyguard_actor::scenario::REGISTRY`) builds the scenarios in this order, and a test
//! there holds it to these names.

/// Every scenario's name, in one-hot (id) order.
pub const SCENARIO_NAMES: [&str; 4] =
    ["random-landmark", "shopping-mall", "street", "pie-in-the-face"];

/// Length of the scenario one-hot.
pub const N_SCENARIOS: usize = SCENARIO_NAMES.len();

/// A scenario name that is not registered.
#[derive(Debug, Clone, thiserror::Error)]
#[error("unknown scenario `{name}`; valid scenarios: {}", valid_names().join(", "))]
pub struct UnknownScenario {
    /// What was asked for.
    pub name: String,
}

/// All scenario names, in id order.
pub fn valid_names() -> Vec<&'static str> {
    SCENARIO_NAMES.to_vec()
}

/// The id (one-hot index) of a scenario by name.
pub fn scenario_id(name: &str) -> Result<usize, UnknownScenario> {
    SCENARIO_NAMES
        .iter()
        .position(|&n| n == name)
        .ok_or_else(|| UnknownScenario { name: name.to_string() })
}

/// Write scenario `id`'s one-hot into the tail of an observation row: the row is
/// [`crate::OBS_DIM`] plain features, then [`N_SCENARIOS`] one-hot entries when the policy
/// takes them (MAUPG, MAPPO). A row without the tail is left as it is.
pub fn write_onehot(row: &mut [f32], id: usize) {
    if let Some(tail) = row.get_mut(crate::OBS_DIM..).filter(|t| !t.is_empty()) {
        debug_assert_eq!(tail.len(), N_SCENARIOS, "observation row of {} floats", row.len());
        tail.fill(0.0);
        tail[id] = 1.0;
    }
}

/// A run's scenarios, parsed once when the file or flag is read: ids into [`SCENARIO_NAMES`]
/// in the order given. Written (config files, `--scenarios`, `config.toml`) as `all` or a
/// comma-separated list of names.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Scenarios {
    ids: Vec<usize>,
    /// Written `all`.
    all: bool,
}

impl Scenarios {
    /// Every scenario (`all`).
    pub fn all() -> Self {
        Self { ids: (0..N_SCENARIOS).collect(), all: true }
    }

    /// Scenario `id` alone.
    pub fn one(id: usize) -> Self {
        assert!(id < N_SCENARIOS, "no scenario with id {id}");
        Self { ids: vec![id], all: false }
    }

    /// `all` or a comma-separated list of names.
    pub fn parse(spec: &str) -> Result<Self, UnknownScenario> {
        Ok(Self { ids: parse_scenarios(spec)?, all: spec.trim() == "all" })
    }

    /// The ids, in the order given.
    pub fn ids(&self) -> &[usize] {
        &self.ids
    }

    /// Does the run train on scenario `id`?
    pub fn contains(&self, id: usize) -> bool {
        self.ids.contains(&id)
    }
}

impl Default for Scenarios {
    fn default() -> Self {
        Self::all()
    }
}

impl std::fmt::Display for Scenarios {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.all {
            return f.write_str("all");
        }
        let names: Vec<&str> = self.ids.iter().map(|&i| SCENARIO_NAMES[i]).collect();
        f.write_str(&names.join(","))
    }
}

impl std::str::FromStr for Scenarios {
    type Err = UnknownScenario;
    fn from_str(s: &str) -> Result<Self, UnknownScenario> {
        Self::parse(s)
    }
}

impl TryFrom<String> for Scenarios {
    type Error = UnknownScenario;
    fn try_from(s: String) -> Result<Self, UnknownScenario> {
        Self::parse(&s)
    }
}

impl From<Scenarios> for String {
    fn from(s: Scenarios) -> String {
        s.to_string()
    }
}

/// Parse `all` or a comma-separated list of names into ids (in the order given).
pub fn parse_scenarios(spec: &str) -> Result<Vec<usize>, UnknownScenario> {
    if spec.trim() == "all" {
        return Ok((0..N_SCENARIOS).collect());
    }
    spec.split(',').map(|s| scenario_id(s.trim())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_resolve_to_their_ids_and_unknown_ones_list_the_valid_ones() {
        for (id, n) in SCENARIO_NAMES.iter().enumerate() {
            assert_eq!(scenario_id(n).unwrap(), id);
        }
        let err = scenario_id("mall").unwrap_err().to_string();
        assert!(err.contains("`mall`"), "{err}");
        for n in SCENARIO_NAMES {
            assert!(err.contains(n), "{err}");
        }
        assert_eq!(parse_scenarios("all").unwrap(), vec![0, 1, 2, 3]);
        assert_eq!(parse_scenarios("street, shopping-mall").unwrap(), vec![2, 1]);
        assert!(parse_scenarios("street,nope").is_err());
        // Typed once: written back as given (names trimmed), `all` as `all`.
        let s = Scenarios::parse("street, shopping-mall").unwrap();
        assert_eq!((s.ids(), s.to_string().as_str()), (&[2, 1][..], "street,shopping-mall"));
        assert_eq!(Scenarios::parse("all").unwrap(), Scenarios::all());
        assert_eq!(Scenarios::all().to_string(), "all");
        let every = Scenarios::parse(&SCENARIO_NAMES.join(",")).unwrap();
        assert_eq!(
            (every.ids(), every.to_string()),
            (Scenarios::all().ids(), SCENARIO_NAMES.join(","))
        );
        assert_eq!(Scenarios::one(3).to_string(), SCENARIO_NAMES[3]);
        assert!(Scenarios::parse("").is_err() && Scenarios::parse("all,street").is_err());
    }

    #[test]
    fn the_one_hot_overwrites_the_tail_and_a_plain_row_is_left_alone() {
        let mut row = vec![0.5f32; crate::OBS_DIM + N_SCENARIOS];
        write_onehot(&mut row, 2);
        assert!(row[..crate::OBS_DIM].iter().all(|&x| x == 0.5));
        assert_eq!(&row[crate::OBS_DIM..], &[0.0, 0.0, 1.0, 0.0]);
        write_onehot(&mut row, 0);
        assert_eq!(&row[crate::OBS_DIM..], &[1.0, 0.0, 0.0, 0.0]);
        let mut plain = vec![0.5f32; crate::OBS_DIM];
        write_onehot(&mut plain, 3);
        assert!(plain.iter().all(|&x| x == 0.5));
    }
}
