//! Provides [`Table`], a TOML table of a scene file whose keys are tracked as they are read,
//! so that a key nobody read is reported as an error naming the key and the file.

use glam::Vec3;
use toml::Value;

use crate::scene::SceneError;

/// A TOML table whose keys are tracked, so unknown ones can be reported.
pub(super) struct Table<'a> {
    /// The file, as shown in messages.
    pub(super) file: &'a str,
    /// Dotted path of the table, empty for the root.
    path: String,
    /// The table's entries.
    pub(super) table: &'a toml::Table,
    /// Keys read so far.
    used: Vec<&'static str>,
}

impl<'a> Table<'a> {
    pub(super) fn new(file: &'a str, path: String, table: &'a toml::Table) -> Self {
        Table {
            file,
            path,
            table,
            used: Vec::new(),
        }
    }

    fn key(&self, k: &str) -> String {
        if self.path.is_empty() {
            k.to_string()
        } else {
            format!("{}.{k}", self.path)
        }
    }

    /// "FILE: `KEY`", the start of a message about key `k`.
    pub(super) fn located(&self, k: &str) -> String {
        format!("{}: `{}`", self.file, self.key(k))
    }

    pub(super) fn err(&self, k: &str, msg: impl std::fmt::Display) -> SceneError {
        SceneError::Invalid(format!("{}: {msg}", self.located(k)))
    }

    pub(super) fn get(&mut self, k: &'static str) -> Option<&'a Value> {
        self.used.push(k);
        self.table.get(k)
    }

    pub(super) fn f32(&mut self, k: &'static str) -> Result<Option<f32>, SceneError> {
        match self.get(k) {
            None => Ok(None),
            Some(v) => {
                let f = match v {
                    Value::Float(f) => *f,
                    Value::Integer(i) => *i as f64,
                    _ => return Err(self.err(k, "expected a number")),
                };
                if !f.is_finite() || f.abs() > 1e30 {
                    return Err(self.err(k, "expected a finite number"));
                }
                Ok(Some(f as f32))
            }
        }
    }

    pub(super) fn f32_or(&mut self, k: &'static str, d: f32) -> Result<f32, SceneError> {
        Ok(self.f32(k)?.unwrap_or(d))
    }

    /// An integer of `0..=u32::MAX`.
    pub(super) fn u32(&mut self, k: &'static str) -> Result<Option<u32>, SceneError> {
        self.u32_in(k, 0..=u32::MAX)
    }

    /// An integer in `range`; anything else (a float, a string, a number outside it) is an
    /// error stating the range ("expected an integer 0..=1000", or "expected an integer >= 1"
    /// when the range is only bounded by `u32`).
    pub(super) fn u32_in(
        &mut self,
        k: &'static str,
        range: std::ops::RangeInclusive<u32>,
    ) -> Result<Option<u32>, SceneError> {
        let Some(v) = self.get(k) else {
            return Ok(None);
        };
        v.as_integer()
            .and_then(|i| u32::try_from(i).ok())
            .filter(|i| range.contains(i))
            .map(Some)
            .ok_or_else(|| self.err(k, expected_integer(&range)))
    }

    pub(super) fn bool(&mut self, k: &'static str) -> Result<Option<bool>, SceneError> {
        match self.get(k) {
            None => Ok(None),
            Some(Value::Boolean(b)) => Ok(Some(*b)),
            Some(_) => Err(self.err(k, "expected true or false")),
        }
    }

    pub(super) fn str(&mut self, k: &'static str) -> Result<Option<&'a str>, SceneError> {
        match self.get(k) {
            None => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.as_str())),
            Some(_) => Err(self.err(k, "expected a string")),
        }
    }

    /// A 3-vector; a single number is splatted (`color = 0.8`). A number that is not finite
    /// (`inf`, `nan`, beyond 1e30) is an error saying so.
    pub(super) fn vec3(&mut self, k: &'static str) -> Result<Option<Vec3>, SceneError> {
        let Some(v) = self.get(k) else {
            return Ok(None);
        };
        match v {
            Value::Array(a) if a.len() == 3 => {
                let mut c = [0.0f32; 3];
                for (slot, v) in c.iter_mut().zip(a) {
                    *slot = match number(v) {
                        Some(Ok(f)) => f,
                        Some(Err(f)) => {
                            return Err(self.err(
                                k,
                                format!("expected three finite numbers {FINITE}, found {f:e}"),
                            ))
                        }
                        None => return Err(self.err(k, "expected three finite numbers")),
                    };
                }
                Ok(Some(Vec3::from_array(c)))
            }
            other => match number(other) {
                Some(Ok(f)) => Ok(Some(Vec3::splat(f))),
                Some(Err(f)) => {
                    Err(self.err(k, format!("expected a finite number {FINITE}, found {f:e}")))
                }
                None => Err(self.err(k, "expected [x, y, z] or a number")),
            },
        }
    }

    pub(super) fn vec3_or(&mut self, k: &'static str, d: Vec3) -> Result<Vec3, SceneError> {
        Ok(self.vec3(k)?.unwrap_or(d))
    }

    pub(super) fn sub(&mut self, k: &'static str) -> Result<Option<Table<'a>>, SceneError> {
        match self.get(k) {
            None => Ok(None),
            Some(Value::Table(t)) => Ok(Some(Table::new(self.file, self.key(k), t))),
            Some(_) => Err(self.err(k, "expected a table")),
        }
    }

    pub(super) fn array_of_tables(
        &mut self,
        k: &'static str,
    ) -> Result<Vec<Table<'a>>, SceneError> {
        match self.get(k) {
            None => Ok(Vec::new()),
            Some(Value::Array(a)) => a
                .iter()
                .enumerate()
                .map(|(i, v)| match v {
                    Value::Table(t) => {
                        Ok(Table::new(self.file, format!("{}[{i}]", self.key(k)), t))
                    }
                    _ => Err(self.err(k, "expected an array of tables ([[...]])")),
                })
                .collect(),
            Some(_) => Err(self.err(k, "expected an array of tables ([[...]])")),
        }
    }

    /// Errors on the first key nobody read.
    pub(super) fn finish(self) -> Result<(), SceneError> {
        let mut keys: Vec<&String> = self.table.keys().collect();
        keys.sort();
        for k in keys {
            if !self.used.contains(&k.as_str()) {
                let mut accepted = self.used.clone();
                accepted.sort();
                accepted.dedup();
                return Err(SceneError::Invalid(format!(
                    "{}: unknown key `{}` (accepted here: {})",
                    self.file,
                    self.key(k),
                    accepted.join(", ")
                )));
            }
        }
        Ok(())
    }
}

/// "expected an integer LO..=HI", or "expected an integer >= LO" for a range that only `u32`
/// bounds above (the type's limit is no rule of the key).
fn expected_integer(range: &std::ops::RangeInclusive<u32>) -> String {
    match (*range.start(), *range.end()) {
        (lo, u32::MAX) if lo > 0 => format!("expected an integer >= {lo}"),
        (lo, hi) => format!("expected an integer {lo}..={hi}"),
    }
}

/// The bound of a finite number in messages (`number` keeps `f32` arithmetic finite).
const FINITE: &str = "(|x| <= 1e30)";

/// A TOML number as `f32`: `Some(Ok)` when finite and within 1e30, `Some(Err(value))` for a
/// number that is not, `None` for anything that is no number.
fn number(v: &Value) -> Option<Result<f32, f64>> {
    let f = match v {
        Value::Float(f) => *f,
        Value::Integer(i) => *i as f64,
        _ => return None,
    };
    Some(if f.is_finite() && f.abs() <= 1e30 {
        Ok(f as f32)
    } else {
        Err(f)
    })
}
