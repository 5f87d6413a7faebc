//! Provides the TOML materials of Mitsuba's rough BSDFs (`roughconductor`,
//! `roughdielectric`, `roughplastic`) with Mitsuba's parameter names and defaults
//! (docs/scene-format.md).

use glam::Vec3;

use super::table::Table;
use crate::scene::bsdf::{Bsdf, MicrofacetDistribution, MicrofacetType, RoughPlastic};
use crate::scene::SceneError;

/// The rough material types, for the list of known types.
pub(super) const TYPES: &str = "roughconductor, roughdielectric, roughplastic";

/// The BSDF of a rough `kind` read from `t`, or `None` when `kind` is not one of them.
pub(super) fn parse(t: &mut Table<'_>, kind: &str) -> Result<Option<Bsdf>, SceneError> {
    let bsdf = match kind {
        "roughconductor" => Bsdf::RoughConductor {
            distribution: distribution(t, true)?,
            eta: t.vec3_or("eta", Vec3::ZERO)?,
            k: t.vec3_or("k", Vec3::ONE)?,
            specular_reflectance: t.vec3_or("specular_reflectance", Vec3::ONE)?,
        },
        "roughdielectric" => Bsdf::RoughDielectric {
            distribution: distribution(t, true)?,
            // Mitsuba's defaults: bk7 inside, air outside.
            eta: relative_ior(t, "bk7")?,
            specular_reflectance: t.vec3_or("specular_reflectance", Vec3::ONE)?,
            specular_transmittance: t.vec3_or("specular_transmittance", Vec3::ONE)?,
        },
        "roughplastic" => {
            let d = distribution(t, false)?;
            // Mitsuba's defaults: polypropylene inside, air outside.
            let eta = relative_ior(t, "polypropylene")?;
            let diffuse = t.vec3_or("diffuse_reflectance", Vec3::splat(0.5))?;
            let specular = t.vec3_or("specular_reflectance", Vec3::ONE)?;
            let nonlinear = t.bool("nonlinear")?.unwrap_or(false);
            for (key, c) in [
                ("diffuse_reflectance", diffuse),
                ("specular_reflectance", specular),
            ] {
                if c.min_element() < 0.0 {
                    return Err(t.err(key, "must be non-negative"));
                }
            }
            Bsdf::RoughPlastic(Box::new(RoughPlastic::new(
                d.kind,
                d.alpha_u,
                d.sample_visible,
                eta,
                diffuse,
                specular,
                nonlinear,
            )))
        }
        _ => return Ok(None),
    };
    Ok(Some(bsdf))
}

/// `distribution` ("beckmann"), `alpha` (0.1) or both `alpha_u` and `alpha_v` (when
/// `anisotropic` is allowed), `sample_visible` (true), as Mitsuba's `MicrofacetDistribution`.
fn distribution(
    t: &mut Table<'_>,
    anisotropic: bool,
) -> Result<MicrofacetDistribution, SceneError> {
    let kind = match t.str("distribution")? {
        None => MicrofacetType::Beckmann,
        Some(name) => MicrofacetType::parse(name).ok_or_else(|| {
            t.err(
                "distribution",
                format!("unknown distribution `{name}` (known: beckmann, ggx)"),
            )
        })?,
    };
    let alpha = t.f32("alpha")?;
    let (alpha_u, alpha_v) = (t.f32("alpha_u")?, t.f32("alpha_v")?);
    let (au, av) = match (alpha, alpha_u, alpha_v) {
        (Some(a), None, None) => (a, a),
        (None, None, None) => (0.1, 0.1),
        (Some(_), _, _) => {
            return Err(t.err("alpha", "give either `alpha` or `alpha_u` and `alpha_v`"))
        }
        (None, Some(_), Some(_)) if !anisotropic => {
            return Err(t.err(
                "alpha_u",
                "roughplastic is isotropic (as Mitsuba's): give `alpha`",
            ))
        }
        (None, Some(u), Some(v)) => (u, v),
        (None, _, _) => {
            return Err(t.err("alpha_u", "give both `alpha_u` and `alpha_v`"));
        }
    };
    for (key, a) in [("alpha", au), ("alpha", av)] {
        if a.is_nan() || a <= 0.0 {
            return Err(t.err(
                key,
                "must be positive (use the smooth material for a mirror)",
            ));
        }
    }
    let visible = t.bool("sample_visible")?.unwrap_or(true);
    Ok(MicrofacetDistribution::new(kind, au, av, visible))
}

/// `int_ior / ext_ior` (a number or one of Mitsuba's names, defaults `int_default` and
/// air), which must not be 1: Mitsuba requires the indices to differ.
fn relative_ior(t: &mut Table<'_>, int_default: &str) -> Result<f32, SceneError> {
    let eta = super::relative_ior(t, int_default)?;
    if eta == 1.0 {
        return Err(t.err("int_ior", "must differ from `ext_ior`"));
    }
    Ok(eta)
}

#[cfg(test)]
mod tests {
    use super::super::load;
    use crate::scene::bsdf::{Bsdf, MicrofacetType};
    use glam::Vec3;

    const CUBE: &str = "[[mesh]]\nshape = \"cube\"\nmaterial = \"m\"\n";

    fn load_text(text: &str) -> Result<crate::scene::Scene, String> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.toml");
        std::fs::write(&p, text).unwrap();
        load(&p).map_err(|e| e.to_string())
    }

    fn material(body: &str) -> Bsdf {
        let scene = load_text(&format!("{CUBE}[[material]]\nname = \"m\"\n{body}"))
            .unwrap_or_else(|e| panic!("{body}: {e}"));
        let m = scene
            .materials
            .iter()
            .find(|m| m.name == "m")
            .expect("material m");
        m.bsdf.clone()
    }

    /// The three rough types read Mitsuba's parameter names, with Mitsuba's defaults.
    #[test]
    fn rough_materials_read_mitsuba_names_and_defaults() {
        let Bsdf::RoughConductor {
            distribution: d,
            eta,
            k,
            specular_reflectance,
        } = material("type = \"roughconductor\"\n")
        else {
            panic!("not a roughconductor")
        };
        assert_eq!(
            (d.kind, d.alpha_u, d.alpha_v),
            (MicrofacetType::Beckmann, 0.1, 0.1)
        );
        assert!(d.sample_visible);
        assert_eq!(
            (eta, k, specular_reflectance),
            (Vec3::ZERO, Vec3::ONE, Vec3::ONE)
        );
        let Bsdf::RoughConductor {
            distribution: d,
            eta,
            ..
        } = material(
            "type = \"roughconductor\"\ndistribution = \"GGX\"\nalpha_u = 0.1\nalpha_v = 0.4\n\
             sample_visible = false\neta = [0.2, 0.4, 1.4]\n",
        )
        else {
            panic!("not a roughconductor")
        };
        assert_eq!(
            (d.kind, d.alpha_u, d.alpha_v),
            (MicrofacetType::Ggx, 0.1, 0.4)
        );
        assert!(!d.sample_visible);
        assert_eq!(eta, Vec3::new(0.2, 0.4, 1.4));
        let Bsdf::RoughDielectric {
            eta,
            specular_transmittance,
            ..
        } = material("type = \"roughdielectric\"\nint_ior = 1.33\nspecular_transmittance = 0.5\n")
        else {
            panic!("not a roughdielectric")
        };
        assert!((eta - 1.33 / 1.000_277).abs() < 1e-6);
        assert_eq!(specular_transmittance, Vec3::splat(0.5));
        let Bsdf::RoughPlastic(p) = material(
            "type = \"roughplastic\"\nalpha = 0.3\ndiffuse_reflectance = [0.2, 0.5, 0.8]\n\
             nonlinear = true\n",
        ) else {
            panic!("not a roughplastic")
        };
        assert!((p.eta - 1.49 / 1.000_277).abs() < 1e-6);
        assert_eq!(p.distribution.alpha_u, 0.3);
        assert!(p.nonlinear);
        assert_eq!(p.diffuse_reflectance, Vec3::new(0.2, 0.5, 0.8));
    }

    /// Bad parameters are one-line errors naming the file and the key.
    #[test]
    fn bad_rough_parameters_are_errors_naming_the_key() {
        for (body, key) in [
            (
                "type = \"roughconductor\"\ndistribution = \"phong\"\n",
                "distribution",
            ),
            (
                "type = \"roughconductor\"\nalpha = 0.1\nalpha_u = 0.2\n",
                "alpha",
            ),
            ("type = \"roughconductor\"\nalpha_u = 0.2\n", "alpha_u"),
            ("type = \"roughconductor\"\nalpha = 0\n", "alpha"),
            ("type = \"roughconductor\"\nmaterial = \"Au\"\n", "material"),
            (
                "type = \"roughdielectric\"\nint_ior = 1.0\next_ior = 1.0\n",
                "int_ior",
            ),
            ("type = \"roughdielectric\"\next_ior = -1\n", "ext_ior"),
            (
                "type = \"roughplastic\"\nalpha_u = 0.1\nalpha_v = 0.2\n",
                "alpha_u",
            ),
            (
                "type = \"roughplastic\"\ndiffuse_reflectance = -1\n",
                "diffuse_reflectance",
            ),
            ("type = \"roughconductor\"\nk = -1\n", "type"),
        ] {
            let e = load_text(&format!("{CUBE}[[material]]\nname = \"m\"\n{body}"))
                .err()
                .unwrap_or_else(|| panic!("accepted: {body}"));
            assert!(e.contains("s.toml"), "{e}");
            assert!(e.contains(&format!("material[0].{key}")), "{body}: {e}");
            assert_eq!(e.lines().count(), 1, "{e}");
        }
    }
}
