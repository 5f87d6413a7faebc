//! Provides the host keys: the `--set` keys (and scene `[render.set]` keys) the host handles
//! itself rather than a stage: `integrator`, `engine.*` and `effects.*`. Each is declared once
//! here with its type, default, range and doc; `--set` checking, `tessera plugins` and the
//! table in docs/host-keys.md all come from [`HOST_KEYS`].

use crate::scene::{EffectOverrides, Integrator, MAX_DEPTH};

use super::effects;
use super::{EngineSettings, LightSelection, SamplerKind};

/// What values a host key takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KeyType {
    /// One of these names.
    Choice(&'static [&'static str]),
    /// An integer in `min..=max`.
    Int {
        /// Smallest value.
        min: u32,
        /// Largest value.
        max: u32,
    },
    /// A number `>= min` (`inf` allowed).
    Float {
        /// Smallest value.
        min: f32,
        /// What the number is, for messages: `steradians`, `a factor`.
        what: &'static str,
    },
    /// `true` or `false`.
    Bool,
}

impl KeyType {
    /// The accepted values, for messages and the docs: `whitted|path`, `0..=1000`, `>= 1`,
    /// `true|false`.
    pub fn range(&self) -> String {
        match self {
            KeyType::Choice(names) => names.join(", "),
            KeyType::Int { min, max } => format!("{min}..={max}"),
            KeyType::Float { min, .. } => format!(">= {min}"),
            KeyType::Bool => "true|false".into(),
        }
    }

    /// The type's name in `tessera plugins`.
    pub fn name(&self) -> &'static str {
        match self {
            KeyType::Choice(_) => "choice",
            KeyType::Int { .. } => "int",
            KeyType::Float { .. } => "float",
            KeyType::Bool => "bool",
        }
    }
}

/// What a host key sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Target {
    Integrator,
    MaxDepth,
    RrDepth,
    Sampler,
    Lights,
    SolidAngleMin,
    AreaSpreadMax,
    HideEmitters,
    LastVertexNee,
    /// `effects.NAME`.
    Effect,
}

/// One host key.
#[derive(Debug, Clone, Copy)]
pub struct HostKey {
    /// The key, e.g. `engine.max_depth`.
    pub name: &'static str,
    /// Its values.
    pub ty: KeyType,
    /// The default, as the docs state it.
    pub default: &'static str,
    /// What it does.
    pub doc: &'static str,
    target: Target,
}

const fn key(
    name: &'static str,
    ty: KeyType,
    default: &'static str,
    doc: &'static str,
    target: Target,
) -> HostKey {
    HostKey {
        name,
        ty,
        default,
        doc,
        target,
    }
}

const DEPTH: KeyType = KeyType::Int {
    min: 0,
    max: MAX_DEPTH,
};

const fn effect(name: &'static str, doc: &'static str) -> HostKey {
    key(name, KeyType::Bool, "the scene's", doc, Target::Effect)
}

/// Every host key, in the order the stats and a checkpoint's identity list the engine ones.
pub const HOST_KEYS: &[HostKey] = &[
    key(
        "integrator",
        KeyType::Choice(Integrator::NAMES),
        "the scene's `[render] integrator` (`path`)",
        "`whitted`: ray traced as RenderGin did (direct light, shadows, mirror and refraction \
         chains); `path`: path traced; `direct`: Mitsuba 3's `direct` (one light and one BSDF \
         sample per primary hit, MIS-combined; a Mitsuba scene sets other counts)",
        Target::Integrator,
    ),
    key(
        "engine.max_depth",
        DEPTH,
        "the scene's `[render] max_depth` (5)",
        "bounces after the primary hit (0: direct light only)",
        Target::MaxDepth,
    ),
    key(
        "engine.rr_depth",
        DEPTH,
        "`4` (Mitsuba's `rr_depth` 5, which counts the camera vertex)",
        "path vertex after whose bounce Russian roulette may end paths",
        Target::RrDepth,
    ),
    key(
        "engine.sampler",
        KeyType::Choice(&SamplerKind::NAMES),
        "`sobol`",
        "the sequence of the bounce, light and roulette numbers",
        Target::Sampler,
    ),
    key(
        "engine.lights",
        KeyType::Choice(&LightSelection::NAMES),
        "`one` (`all` in scenes from Mitsuba's XML, `Scene::sum_all_lights`)",
        "`one`: light `frame % L` per frame, weighted by L (RenderGin, thesis 6.2); `all`: \
         every light at every vertex",
        Target::Lights,
    ),
    key(
        "engine.solid_angle_min",
        KeyType::Float {
            min: tessera_sdk::spherical::MIN_SOLID_ANGLE,
            what: "steradians",
        },
        "`0.0003`, the smallest solid angle sampled stably",
        "triangle lights subtending fewer steradians are sampled by area (`inf`: always by area)",
        Target::SolidAngleMin,
    ),
    key(
        "engine.area_spread_max",
        KeyType::Float {
            min: 1.0,
            what: "a factor",
        },
        "`4`",
        "triangle lights whose area pdf varies by at most this factor are sampled by area (1: \
         never by this rule, `inf`: always)",
        Target::AreaSpreadMax,
    ),
    key(
        "engine.hide_emitters",
        KeyType::Bool,
        "`false` (a Mitsuba scene's `hide_emitters`)",
        "camera rays pass through area emitters and see no environment or background (Mitsuba's \
         `hide_emitters`)",
        Target::HideEmitters,
    ),
    key(
        "engine.last_vertex_nee",
        KeyType::Bool,
        "`true` (`false` in a Mitsuba scene)",
        "next-event estimation at the path's last vertex too (tessera's depth: `max_depth` \
         bounces, each vertex lit); `false` is Mitsuba's `max_depth`, whose last segment only \
         collects the emission its BSDF sample hits",
        Target::LastVertexNee,
    ),
    effect(
        "effects.shadows",
        "shadow rays (off: every light is unoccluded)",
    ),
    effect("effects.glossy", "glossy lobes (off: their diffuse part)"),
    effect(
        "effects.mirror",
        "mirror reflection (off: Lambert of its reflectance)",
    ),
    effect("effects.refraction", "refraction (off: opaque)"),
    effect(
        "effects.environment",
        "the environment map (off: a background of its mean radiance)",
    ),
    effect("effects.area_lights", "area light sampling"),
    effect("effects.indirect", "indirect light (path integrator)"),
];

/// The names of the host keys.
pub fn names() -> Vec<&'static str> {
    HOST_KEYS.iter().map(|k| k.name).collect()
}

/// The host key `name`, if it is one.
pub fn find(name: &str) -> Option<&'static HostKey> {
    HOST_KEYS.iter().find(|k| k.name == name)
}

/// Whether `name` is a host key or in a host key's namespace (`effects.*`).
fn in_host_namespace(name: &str) -> bool {
    find(name).is_some() || name.starts_with("effects.")
}

impl HostKey {
    /// Applies `value` to `settings` or `overrides`; the error is the cause ("expected ...").
    pub fn apply(
        &self,
        value: &str,
        settings: &mut EngineSettings,
        overrides: &mut EffectOverrides,
    ) -> Result<(), String> {
        let expected = || match self.ty {
            KeyType::Choice(_) => format!("unknown value (known: {})", self.ty.range()),
            KeyType::Int { .. } => format!("expected an integer {}", self.ty.range()),
            KeyType::Float { min, what } => format!("expected {what} >= {min} (`inf` allowed)"),
            KeyType::Bool => "expected true or false".into(),
        };
        let int = || {
            let KeyType::Int { min, max } = self.ty else {
                return None;
            };
            value
                .parse::<u32>()
                .ok()
                .filter(|n| (min..=max).contains(n))
        };
        let float = || {
            let KeyType::Float { min, .. } = self.ty else {
                return None;
            };
            value.parse::<f32>().ok().filter(|&x| x >= min)
        };
        match self.target {
            Target::Integrator => {
                settings.integrator = Integrator::parse(value).ok_or_else(expected)?
            }
            Target::Sampler => settings.sampler = SamplerKind::parse(value).ok_or_else(expected)?,
            Target::Lights => {
                settings.lights = LightSelection::parse(value).ok_or_else(expected)?
            }
            Target::MaxDepth => settings.max_depth = int().ok_or_else(expected)?,
            Target::RrDepth => settings.rr_depth = int().ok_or_else(expected)?,
            Target::SolidAngleMin => settings.solid_angle_min = float().ok_or_else(expected)?,
            Target::AreaSpreadMax => settings.area_spread_max = float().ok_or_else(expected)?,
            Target::HideEmitters => {
                settings.hide_emitters =
                    tessera_sdk::value::parse_bool(value).ok_or_else(expected)?
            }
            Target::LastVertexNee => {
                settings.last_vertex_nee =
                    tessera_sdk::value::parse_bool(value).ok_or_else(expected)?
            }
            Target::Effect => {
                tessera_sdk::value::parse_bool(value).ok_or_else(expected)?;
                effects::parse_override(self.name, value, overrides)?;
            }
        }
        Ok(())
    }

    /// The key's value in `settings` for the stats and a checkpoint's identity (engine keys
    /// only: the effects are listed as a whole). Depths are numbers, the rest text.
    pub fn value(&self, settings: &EngineSettings) -> Option<serde_json::Value> {
        use serde_json::json;
        Some(match self.target {
            Target::Integrator => match settings.integrator {
                Integrator::Direct {
                    emitter_samples,
                    bsdf_samples,
                } => json!(format!(
                    "direct(emitter_samples={emitter_samples}, bsdf_samples={bsdf_samples})"
                )),
                other => json!(other.name()),
            },
            Target::MaxDepth => json!(settings.max_depth),
            Target::RrDepth => json!(settings.rr_depth),
            Target::Sampler => json!(settings.sampler.name()),
            Target::Lights => json!(settings.lights.name()),
            Target::SolidAngleMin => json!(settings.solid_angle_min.to_string()),
            Target::AreaSpreadMax => json!(settings.area_spread_max.to_string()),
            Target::HideEmitters => json!(settings.hide_emitters),
            Target::LastVertexNee => json!(settings.last_vertex_nee),
            Target::Effect => return None,
        })
    }
}

/// The engine keys' values in `settings`, in [`HOST_KEYS`] order: what the stats' `params`
/// and a checkpoint's identity record.
pub fn values(settings: &EngineSettings) -> Vec<(&'static str, serde_json::Value)> {
    HOST_KEYS
        .iter()
        .filter_map(|k| Some((k.name, k.value(settings)?)))
        .collect()
}

/// Splits the host keys off `sets` and applies them, in order, to `settings` and `overrides`;
/// returns the other (stage) keys. An unknown key in a host namespace (`effects.glow`, or a
/// bad value) is a one-line error naming `--set KEY=VALUE`.
pub fn apply_host_keys(
    sets: &[(String, String)],
    settings: &mut EngineSettings,
    overrides: &mut EffectOverrides,
) -> Result<Vec<(String, String)>, String> {
    let mut rest = Vec::new();
    for (k, v) in sets {
        if !in_host_namespace(k) {
            rest.push((k.clone(), v.clone()));
            continue;
        }
        match find(k) {
            Some(key) => key
                .apply(v, settings, overrides)
                .map_err(|e| format!("--set {k}={v}: {e}"))?,
            // An unknown effect: the effects parser names the known ones.
            None => {
                effects::parse_override(k, v, overrides)?;
            }
        }
    }
    Ok(rest)
}

/// The Markdown table of the host keys (docs/host-keys.md is this, with a heading).
pub fn markdown() -> String {
    let mut s = String::from(
        "# Host keys\n\n\
         Generated from `host/src/engine/keys.rs` (`tessera plugins --host-keys-markdown`); a \
         test fails when this file is stale.\n\n\
         These `--set` keys (and scene `[render.set]` keys) are the host's own, not a stage's. \
         Every other key goes to the chain's stages (`tessera plugins`).\n\n\
         | key | type | values | default | what it does |\n|---|---|---|---|---|\n",
    );
    for k in HOST_KEYS {
        s.push_str(&format!(
            "| `{}` | {} | `{}` | {} | {} |\n",
            k.name,
            k.ty.name(),
            k.ty.range(),
            k.default,
            k.doc
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> EngineSettings {
        EngineSettings::default()
    }

    #[test]
    fn every_key_applies_a_valid_value_and_refuses_an_invalid_one() {
        for k in HOST_KEYS {
            let (good, bad): (&str, &str) = match k.ty {
                KeyType::Choice(names) => (names[0], "nonsense"),
                KeyType::Int { .. } => ("3", "1001"),
                KeyType::Float { .. } => ("inf", "0.5e-30"),
                KeyType::Bool => ("false", "maybe"),
            };
            let (mut s, mut o) = (settings(), EffectOverrides::default());
            assert!(k.apply(good, &mut s, &mut o).is_ok(), "{} = {good}", k.name);
            let e = k.apply(bad, &mut s, &mut o).unwrap_err();
            assert!(
                e.starts_with("expected") || e.starts_with("unknown value (known: "),
                "{} = {bad}: {e}",
                k.name
            );
        }
    }

    #[test]
    fn host_keys_are_split_off_and_the_rest_kept_in_order() {
        let sets: Vec<(String, String)> = [
            ("n_eps", "20"),
            ("engine.max_depth", "7"),
            ("effects.shadows", "false"),
            ("integrator", "whitted"),
            ("raygen.jitter", "false"),
        ]
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
        let (mut s, mut o) = (settings(), EffectOverrides::default());
        let rest = apply_host_keys(&sets, &mut s, &mut o).unwrap();
        assert_eq!(rest, vec![sets[0].clone(), sets[4].clone()]);
        assert_eq!(s.max_depth, 7);
        assert_eq!(s.integrator, Integrator::Whitted);
        assert_eq!(o.shadows, Some(false));
        let bad = [("effects.glow".to_string(), "true".to_string())];
        let e = apply_host_keys(&bad, &mut s, &mut o).unwrap_err();
        assert!(e.contains("unknown effect"), "{e}");
        let bad = [("engine.max_depth".to_string(), "99999999999".to_string())];
        let e = apply_host_keys(&bad, &mut s, &mut o).unwrap_err();
        assert_eq!(
            e,
            format!("--set engine.max_depth=99999999999: expected an integer 0..={MAX_DEPTH}")
        );
    }

    /// `integrator=direct` is Mitsuba's `direct` with one sample of each strategy, recorded
    /// with its counts; `engine.hide_emitters` sets the flag, and with `whitted` the settings
    /// are refused with a message naming both.
    #[test]
    fn direct_and_hide_emitters_apply_and_are_recorded() {
        let (mut s, mut o) = (settings(), EffectOverrides::default());
        let sets: Vec<(String, String)> = [("integrator", "direct"), ("engine.hide_emitters", "1")]
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        assert!(apply_host_keys(&sets, &mut s, &mut o).unwrap().is_empty());
        assert_eq!(
            s.integrator,
            Integrator::Direct {
                emitter_samples: 1,
                bsdf_samples: 1
            }
        );
        assert!(s.hide_emitters);
        let v = values(&s);
        assert!(v.contains(&(
            "integrator",
            serde_json::json!("direct(emitter_samples=1, bsdf_samples=1)")
        )));
        assert!(v.contains(&("engine.hide_emitters", serde_json::json!(true))));
        assert!(s.check().is_ok());
        s.integrator = Integrator::Whitted;
        let e = s.check().unwrap_err();
        assert!(e.contains("hide_emitters") && e.contains("whitted"), "{e}");
    }

    /// docs/host-keys.md is the generated table; `TESSERA_BLESS=1` rewrites it.
    #[test]
    fn the_host_keys_doc_is_current() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/host-keys.md");
        let want = markdown();
        if std::env::var_os("TESSERA_BLESS").is_some() {
            std::fs::write(&path, &want).unwrap();
        }
        let have = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            have == want,
            "docs/host-keys.md is stale: run `TESSERA_BLESS=1 cargo test -p tessera --lib \
             engine::keys` or `tessera plugins --host-keys-markdown > docs/host-keys.md`"
        );
    }
}
