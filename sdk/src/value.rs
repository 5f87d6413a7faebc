//! Provides the text form of parameter values: parsing `--set` text as the type of a
//! parameter's default, the one boolean spelling every `true/false` switch accepts, and the
//! names and display of [`Value`]s.

use crate::abi::Value;

/// Parses a switch: `true`, `1`, `yes`, `on` are true; `false`, `0`, `no`, `off` are false;
/// anything else is `None`.
#[must_use]
pub fn parse_bool(text: &str) -> Option<bool> {
    match text {
        "true" | "1" | "yes" | "on" => Some(true),
        "false" | "0" | "no" | "off" => Some(false),
        _ => None,
    }
}

impl Value {
    /// The type name used in docs and error messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::Float(_) => "float",
            Value::Int(_) => "int",
            Value::Bool(_) => "bool",
            Value::Text(_) => "string",
        }
    }

    /// Parses `text` as a value of this value's type (a float may be `inf` or `-inf`, as a
    /// default may be and as [`Value`]'s display writes it, but not NaN; a bool is spelt as
    /// [`parse_bool`] accepts). The error says what was expected, e.g. `expected an integer`.
    pub fn parse_like(&self, text: &str) -> Result<Value, String> {
        let expected = |what: &str| format!("expected {what}");
        Ok(match self {
            Value::Float(_) => Value::Float(
                text.parse::<f64>()
                    .ok()
                    .filter(|v| !v.is_nan())
                    .ok_or_else(|| expected("a number (or inf; not NaN)"))?,
            ),
            Value::Int(_) => Value::Int(text.parse().map_err(|_| expected("an integer"))?),
            Value::Bool(_) => {
                Value::Bool(parse_bool(text).ok_or_else(|| expected("true or false"))?)
            }
            Value::Text(_) => Value::Text(text.into()),
        })
    }
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Float(v) => write!(f, "{v}"),
            Value::Int(v) => write!(f, "{v}"),
            Value::Bool(v) => write!(f, "{v}"),
            Value::Text(v) => write!(f, "{v}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bools_have_four_spellings_each_way() {
        for t in ["true", "1", "yes", "on"] {
            assert_eq!(parse_bool(t), Some(true), "{t}");
        }
        for t in ["false", "0", "no", "off"] {
            assert_eq!(parse_bool(t), Some(false), "{t}");
        }
        for t in ["", "maybe", "TRUE", "2"] {
            assert_eq!(parse_bool(t), None, "{t}");
        }
    }

    #[test]
    fn parse_like_takes_the_type_of_the_default() {
        assert_eq!(Value::Float(1.0).parse_like("0.25"), Ok(Value::Float(0.25)));
        assert_eq!(Value::Int(3).parse_like("-7"), Ok(Value::Int(-7)));
        assert_eq!(Value::Bool(true).parse_like("off"), Ok(Value::Bool(false)));
        assert_eq!(
            Value::Text("a".into()).parse_like("b"),
            Ok(Value::Text("b".into()))
        );
        // `inf` reads back as it displays (a default may be infinite); NaN is no value.
        assert_eq!(
            Value::Float(1.0).parse_like("inf"),
            Ok(Value::Float(f64::INFINITY))
        );
        assert_eq!(
            Value::Float(1.0).parse_like(&Value::Float(f64::NEG_INFINITY).to_string()),
            Ok(Value::Float(f64::NEG_INFINITY))
        );
        assert_eq!(
            Value::Float(1.0).parse_like("NaN"),
            Err("expected a number (or inf; not NaN)".to_string())
        );
        assert_eq!(
            Value::Int(1).parse_like("1.5"),
            Err("expected an integer".to_string())
        );
        assert_eq!(
            Value::Bool(true).parse_like("maybe"),
            Err("expected true or false".to_string())
        );
    }
}
