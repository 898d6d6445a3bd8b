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
    }
}
