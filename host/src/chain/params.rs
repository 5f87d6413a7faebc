//! Provides parameter routing: which stage parameter a `--set` key names, its text parsed as
//! that parameter's type, and the one-line errors for a key that is unknown, ambiguous or
//! given twice. Render, ab and bench all route through [`route_sets`].
//!
//! A key is `stage.param` (`raygen.jitter`), `plugin-name.param` (`stock-raygen.jitter`), or a
//! bare `param` that exactly one stage of a chain declares. Host keys (`integrator`,
//! `effects.*`, `engine.*`) are split off by the caller before routing.

use tessera_sdk::abi::{ParamValue, Value};

use super::{ChainError, LoadedChain};

/// Where one `--set` entry goes: a parameter of a stage of one of the routed chains, and its
/// parsed value.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    /// Index of the chain in the list given to [`route_sets`].
    pub chain: usize,
    /// Index of the stage in the chain (0 RayGeneration, 1 Trace, 2 Shade).
    pub stage: usize,
    /// Index of the parameter in the stage's schema.
    pub param: usize,
    /// The value.
    pub value: Value,
}

impl Assignment {
    /// Writes the value into `values`, one chain's parameters by stage (schema order).
    pub fn apply(&self, values: &mut [Vec<ParamValue>]) {
        if let Some(v) = values
            .get_mut(self.stage)
            .and_then(|s| s.get_mut(self.param))
        {
            v.value = self.value.clone();
        }
    }
}

/// Parses `text` as a value of the type of `default`; the error names the key and the value.
pub fn parse_value(key: &str, text: &str, default: &Value) -> Result<Value, ChainError> {
    default
        .parse_like(text)
        .map_err(|expected| ChainError::Invalid(format!("--set {key}={text}: {expected}")))
}

/// Every key the stages of `chains` accept (`stage.param`), after `extra`, for error messages.
pub fn accepted_keys(chains: &[&LoadedChain], extra: &[&str]) -> String {
    let mut keys: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    for chain in chains {
        for (plugin, slot) in &chain.stages {
            for spec in plugin.manifest.params.iter() {
                let key = format!("{}.{}", slot.cli_name(), spec.name);
                if !keys.contains(&key) {
                    keys.push(key);
                }
            }
        }
    }
    keys.join(", ")
}

/// Refuses a key given twice in `sets` (host keys included): one line naming it.
pub fn check_repeats(sets: &[(String, String)]) -> Result<(), ChainError> {
    for (i, (key, _)) in sets.iter().enumerate() {
        if sets[..i].iter().any(|(k, _)| k == key) {
            return Err(ChainError::Invalid(format!(
                "--set {key}: given twice; give each key once"
            )));
        }
    }
    Ok(())
}

/// The stage and parameter of `chain` that `key` names: `Ok(None)` if no stage declares it,
/// an error if several stages do.
fn route_key(chain: &LoadedChain, key: &str) -> Result<Option<(usize, usize)>, ChainError> {
    let (prefix, param) = match key.split_once('.') {
        Some((a, b)) => (Some(a), b),
        None => (None, key),
    };
    let targets: Vec<(usize, usize)> = chain
        .stages
        .iter()
        .enumerate()
        .filter(|(_, (p, slot))| {
            prefix.is_none_or(|pre| pre == slot.cli_name() || pre == p.manifest.name.as_str())
        })
        .filter_map(|(i, (p, _))| {
            p.manifest
                .params
                .iter()
                .position(|s| s.name.as_str() == param)
                .map(|j| (i, j))
        })
        .collect();
    match targets.as_slice() {
        [] => Ok(None),
        [t] => Ok(Some(*t)),
        _ => Err(ChainError::Invalid(format!(
            "--set {key}: ambiguous, several stages declare `{param}`; prefix it with \
             raygen., trace. or shade."
        ))),
    }
}

/// Routes `sets` (key, text) to the stages of `chains`: each chain takes the keys it declares,
/// and every key must be declared by at least one chain. `host_keys` are keys the caller
/// handles itself (listed in errors only). A key given twice, or two spellings of one stage
/// parameter (`jitter` and `raygen.jitter`), is an error.
pub fn route_sets(
    chains: &[&LoadedChain],
    sets: &[(String, String)],
    host_keys: &[&str],
) -> Result<Vec<Assignment>, ChainError> {
    check_repeats(sets)?;
    let mut routed: Vec<(&str, Assignment)> = Vec::new();
    for (key, text) in sets {
        let mut found = false;
        for (c, chain) in chains.iter().enumerate() {
            let Some((stage, param)) = route_key(chain, key)? else {
                continue;
            };
            found = true;
            if let Some((earlier, _)) = routed
                .iter()
                .find(|(_, a)| (a.chain, a.stage, a.param) == (c, stage, param))
            {
                let (plugin, slot) = &chain.stages[stage];
                return Err(ChainError::Invalid(format!(
                    "--set {key}: sets {}.{} again (as --set {earlier} did); give it once",
                    slot.cli_name(),
                    plugin.manifest.params[param].name
                )));
            }
            let default = &chain.stages[stage].0.manifest.params[param].default;
            let value = parse_value(key, text, default)?;
            routed.push((
                key,
                Assignment {
                    chain: c,
                    stage,
                    param,
                    value,
                },
            ));
        }
        if !found {
            let labels: Vec<&str> = chains.iter().map(|c| c.label.as_str()).collect();
            return Err(ChainError::Invalid(format!(
                "--set {key}: unknown key, no such key in the host or the {} {} (accepted: {})",
                labels.join(" and "),
                if labels.len() == 1 { "chain" } else { "chains" },
                accepted_keys(chains, host_keys)
            )));
        }
    }
    Ok(routed.into_iter().map(|(_, a)| a).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sets(keys: &[&str]) -> Vec<(String, String)> {
        keys.iter()
            .map(|k| (k.to_string(), "1".to_string()))
            .collect()
    }

    #[test]
    fn a_key_given_twice_is_refused_naming_it() {
        assert!(check_repeats(&sets(&["a", "raygen.b", "c"])).is_ok());
        let e = check_repeats(&sets(&["a", "integrator", "a"])).unwrap_err();
        assert_eq!(e.to_string(), "--set a: given twice; give each key once");
    }

    #[test]
    fn values_take_the_type_of_the_default_and_name_the_key() {
        assert_eq!(
            parse_value("n", "3", &Value::Int(0)).unwrap(),
            Value::Int(3)
        );
        let e = parse_value("raygen.jitter", "maybe", &Value::Bool(true)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--set raygen.jitter=maybe: expected true or false"
        );
    }
}
