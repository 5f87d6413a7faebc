//! Provides the named materials of the thesis test set (thesis section 9),
//! which a scene file or a mesh may name instead of giving parameters.

use glam::Vec3;

use super::Bsdf;

/// Named presets with the thesis's parameters (thesis section 9):
///
/// * `"phong"`: `Bsdf::phong(kd (0.5,0.2,0.7), ks (1,1,1), 64, 0)`; since
///   `kd + ks` peaks at 1.7 both are scaled by `1/1.7`.
/// * `"gold"`: Conductor, specular ("Glanzfarbe") 0.8, eta (0.16,0.4,1.6),
///   k (4.4,2.5,1.9), Blinn exponent 500.
/// * `"oren-nayar"` (also `"oren_nayar"`, `"orennayar"`): albedo
///   (0.8,0.4,0.4), sigma 80 degrees.
/// * `"glass"` / `"fresnel"`: Dielectric eta 1.4.
/// * `"mirror"`: reflectance (1,1,1).
/// * `"lambert"` / `"grey"` (also `"gray"`): albedo 0.8.
///
/// Names are matched case-insensitively; unknown names give `None`.
/// The preset names [`preset`] knows (without aliases).
pub const PRESETS: &[&str] = &[
    "lambert",
    "grey",
    "phong",
    "gold",
    "oren-nayar",
    "fresnel",
    "glass",
    "mirror",
];

/// A material of the thesis test set by name (see the list above).
pub fn preset(name: &str) -> Option<Bsdf> {
    let bsdf = match name.trim().to_ascii_lowercase().as_str() {
        "phong" => Bsdf::phong(Vec3::new(0.5, 0.2, 0.7), Vec3::ONE, 64.0, 0.0),
        "gold" => Bsdf::Conductor {
            specular: Vec3::splat(0.8),
            eta: Vec3::new(0.16, 0.4, 1.6),
            k: Vec3::new(4.4, 2.5, 1.9),
            exponent: 500.0,
        },
        "oren-nayar" | "oren_nayar" | "orennayar" => Bsdf::OrenNayar {
            albedo: Vec3::new(0.8, 0.4, 0.4),
            sigma: 80.0_f32.to_radians(),
        },
        "glass" | "fresnel" => Bsdf::Dielectric { eta: 1.4 },
        "mirror" => Bsdf::Mirror {
            reflectance: Vec3::ONE,
        },
        "lambert" | "grey" | "gray" => Bsdf::Lambert {
            albedo: Vec3::splat(0.8),
        },
        _ => return None,
    };
    Some(bsdf)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gold() -> Bsdf {
        preset("gold").expect("gold preset")
    }

    #[test]
    fn presets_and_predicates() {
        assert_eq!(
            preset("gold"),
            Some(Bsdf::Conductor {
                specular: Vec3::splat(0.8),
                eta: Vec3::new(0.16, 0.4, 1.6),
                k: Vec3::new(4.4, 2.5, 1.9),
                exponent: 500.0
            })
        );
        assert_eq!(preset("glass"), Some(Bsdf::Dielectric { eta: 1.4 }));
        assert_eq!(preset("fresnel"), preset("glass"));
        assert_eq!(preset("grey"), preset("lambert"));
        assert_eq!(
            preset("Mirror"),
            Some(Bsdf::Mirror {
                reflectance: Vec3::ONE
            })
        );
        let Some(Bsdf::OrenNayar { albedo, sigma }) = preset("oren-nayar") else {
            panic!("oren-nayar preset");
        };
        assert_eq!(albedo, Vec3::new(0.8, 0.4, 0.4));
        assert!((sigma - 80.0_f32.to_radians()).abs() < 1e-6);
        assert!(preset("unobtainium").is_none());

        let pure = |n: &str| preset(n).map(|b| b.is_pure_delta());
        assert_eq!(pure("mirror"), Some(true));
        assert_eq!(pure("glass"), Some(true));
        assert_eq!(pure("gold"), Some(false));
        assert_eq!(pure("phong"), Some(false));
        let glossy = |n: &str| preset(n).map(|b| b.is_glossy());
        assert_eq!(glossy("phong"), Some(true));
        assert_eq!(glossy("gold"), Some(true));
        assert_eq!(glossy("lambert"), Some(false));
        assert_eq!(glossy("mirror"), Some(false));
        assert!(!Bsdf::phong(Vec3::ONE, Vec3::ZERO, 10.0, 0.0).is_glossy());
        assert!(preset("glass").is_some_and(|b| b.transmits()));
        assert!(Bsdf::phong(Vec3::ONE, Vec3::ZERO, 10.0, 0.1).transmits());
        assert!(!preset("phong").is_some_and(|b| b.transmits()));
        assert!(Bsdf::phong(Vec3::ONE, Vec3::ZERO, 10.0, 1.0).is_pure_delta());

        // AOV colours.
        let gold_albedo = gold().albedo();
        assert!(
            gold_albedo.x > gold_albedo.z,
            "gold is yellow: {gold_albedo:?}"
        );
        assert_eq!(
            preset("lambert").map(|b| b.albedo()),
            Some(Vec3::splat(0.8))
        );
        assert_eq!(preset("glass").map(|b| b.albedo()), Some(Vec3::ONE));
    }
}
