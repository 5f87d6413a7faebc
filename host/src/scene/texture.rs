//! Provides textures: values that vary over a surface, evaluated at a hit's texture
//! coordinates, and their binding to a material's parameters.
//!
//! A [`Texture`] is evaluated to a colour ([`Texture::eval`]) or a scalar
//! ([`Texture::eval_1`]) at a surface point's `uv`. A material parameter is either the
//! constant stored in its [`Bsdf`] or a texture bound to it by a [`TextureBinding`] in
//! [`Material::textures`] (see [`Material::bind_texture`]); the engine evaluates the bindings at
//! each hit ([`Material::at`]) into a BSDF with constants. Shared textures are one
//! [`TextureRef`] (`Arc`); a bitmap's decoded image is shared through [`BitmapCache`]. New kinds
//! (mesh attributes) are new [`Texture`] variants;
//! new parameters (roughness) are new [`Slot`]s handled by [`Bsdf::set_param`].

use std::sync::Arc;

use glam::{Affine2, Vec2, Vec3};

use super::bsdf::Bsdf;
use super::Material;

pub mod bitmap;

pub use bitmap::{Bitmap, BitmapCache, BitmapImage, Filter, Wrap};

/// A shared texture: one allocation however many materials use it.
pub type TextureRef = Arc<Texture>;

/// A texture: a colour as a function of the surface's texture coordinates.
#[derive(Debug, Clone, PartialEq)]
pub enum Texture {
    /// The same colour everywhere.
    Constant(Vec3),
    /// Mitsuba's `checkerboard` (`src/textures/checkerboard.cpp`): with `(s, t) = to_uv *
    /// uv`, `color0` where `frac(s) > 0.5` equals `frac(t) > 0.5`, else `color1`; squares of
    /// side 0.5 in uv. Mitsuba's defaults: `color0 = 0.4`, `color1 = 0.2`, `to_uv` identity.
    Checkerboard {
        /// The colour of the squares at `(0.25, 0.25)` and `(0.75, 0.75)`.
        color0: TextureRef,
        /// The colour of the other squares.
        color1: TextureRef,
        /// The 2D affine map applied to the surface's uv first (Mitsuba's `to_uv`).
        to_uv: Affine2,
    },
    /// Mitsuba's `bitmap` (`src/textures/bitmap.cpp`): an image file, see [`bitmap`].
    Bitmap(Bitmap),
}

impl Texture {
    /// Mitsuba's default checkerboard: 0.4 and 0.2 grey, identity `to_uv`.
    pub fn checkerboard_default() -> Texture {
        Texture::Checkerboard {
            color0: Arc::new(Texture::Constant(Vec3::splat(0.4))),
            color1: Arc::new(Texture::Constant(Vec3::splat(0.2))),
            to_uv: Affine2::IDENTITY,
        }
    }

    /// The colour at texture coordinates `uv` (Mitsuba's `eval`).
    pub fn eval(&self, uv: Vec2) -> Vec3 {
        match self {
            Texture::Constant(c) => *c,
            Texture::Checkerboard {
                color0,
                color1,
                to_uv,
            } => {
                if checker_parity(*to_uv, uv) {
                    color0.eval(uv)
                } else {
                    color1.eval(uv)
                }
            }
            Texture::Bitmap(b) => b.eval(uv),
        }
    }

    /// The scalar at `uv` (Mitsuba's `eval_1`, used for scalar parameters such as a mask's
    /// opacity): a constant's channel mean, a bitmap's grey value or luminance. Mitsuba 3.9.1's checkerboard picks `color0` where
    /// the two parities DIFFER in `eval_1` (the opposite of its `eval`); this follows it.
    pub fn eval_1(&self, uv: Vec2) -> f32 {
        match self {
            Texture::Constant(c) => (c.x + c.y + c.z) / 3.0,
            Texture::Checkerboard {
                color0,
                color1,
                to_uv,
            } => {
                if checker_parity(*to_uv, uv) {
                    color1.eval_1(uv)
                } else {
                    color0.eval_1(uv)
                }
            }
            Texture::Bitmap(b) => b.eval_1(uv),
        }
    }

    /// The mean over the texture and the channels (Mitsuba's `mean`: plastic's sampling
    /// weight uses it).
    pub fn mean(&self) -> f32 {
        match self {
            Texture::Constant(c) => (c.x + c.y + c.z) / 3.0,
            Texture::Checkerboard { color0, color1, .. } => 0.5 * (color0.mean() + color1.mean()),
            Texture::Bitmap(b) => b.image.mean,
        }
    }

    /// Why the texture is unusable (a non-finite or negative colour, a non-finite `to_uv`).
    pub fn validate(&self) -> Option<String> {
        match self {
            Texture::Constant(c) => (!c.is_finite() || c.min_element() < 0.0)
                .then(|| "texture colours must be finite and non-negative".to_string()),
            Texture::Checkerboard {
                color0,
                color1,
                to_uv,
            } => (!to_uv.is_finite())
                .then(|| "`to_uv` must be finite".to_string())
                .or_else(|| color0.validate())
                .or_else(|| color1.validate()),
            // The texels were checked when the image was made.
            Texture::Bitmap(b) => {
                (!b.to_uv.is_finite()).then(|| "`to_uv` must be finite".to_string())
            }
        }
    }
}

/// Whether the checkerboard shows `color0` at `uv`: `frac(s) > 0.5 == frac(t) > 0.5` for
/// `(s, t) = to_uv * uv`.
fn checker_parity(to_uv: Affine2, uv: Vec2) -> bool {
    let p = to_uv.transform_point2(uv);
    let m = p - p.floor();
    (m.x > 0.5) == (m.y > 0.5)
}

/// A material parameter a texture can drive, named as Mitsuba names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// `diffuse_reflectance` (Lambert / Oren–Nayar albedo, Phong `kd`, plastic's base).
    DiffuseReflectance,
    /// `specular_reflectance` (conductors, mirror, dielectric reflection, plastic's
    /// coating, Phong `ks`).
    SpecularReflectance,
    /// `specular_transmittance` (the dielectrics' transmission).
    SpecularTransmittance,
    /// `opacity` of a mask (a scalar: [`Texture::eval_1`]).
    Opacity,
}

impl Slot {
    /// Mitsuba's parameter name.
    pub fn name(self) -> &'static str {
        match self {
            Slot::DiffuseReflectance => "diffuse_reflectance",
            Slot::SpecularReflectance => "specular_reflectance",
            Slot::SpecularTransmittance => "specular_transmittance",
            Slot::Opacity => "opacity",
        }
    }
}

/// A texture driving one parameter of a material.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureBinding {
    /// The parameter.
    pub slot: Slot,
    /// The texture (shared).
    pub texture: TextureRef,
}

impl Bsdf {
    /// Sets parameter `slot` to `value` (a scalar slot takes `value.x`); false if the BSDF
    /// has no such parameter. A plain [`Bsdf::Dielectric`] given a reflectance or
    /// transmittance becomes a [`Bsdf::TintedDielectric`]; a mask passes colour slots to its
    /// nested BSDF.
    pub fn set_param(&mut self, slot: Slot, value: Vec3) -> bool {
        use Slot::*;
        if let Bsdf::Dielectric { eta } = *self {
            if matches!(slot, SpecularReflectance | SpecularTransmittance) {
                *self = Bsdf::TintedDielectric {
                    eta,
                    reflectance: Vec3::ONE,
                    transmittance: Vec3::ONE,
                };
            }
        }
        let target = match (self, slot) {
            (Bsdf::Mask { opacity, .. }, Opacity) => {
                *opacity = value.x;
                return true;
            }
            (Bsdf::Mask { nested, .. }, _) => return nested.set_param(slot, value),
            (Bsdf::Lambert { albedo }, DiffuseReflectance)
            | (Bsdf::OrenNayar { albedo, .. }, DiffuseReflectance)
            | (Bsdf::Phong { kd: albedo, .. }, DiffuseReflectance)
            | (
                Bsdf::Plastic {
                    diffuse: albedo, ..
                },
                DiffuseReflectance,
            ) => albedo,
            (Bsdf::Mirror { reflectance }, SpecularReflectance)
            | (
                Bsdf::Conductor {
                    specular: reflectance,
                    ..
                },
                SpecularReflectance,
            )
            | (
                Bsdf::SmoothConductor {
                    specular: reflectance,
                    ..
                },
                SpecularReflectance,
            )
            | (Bsdf::TintedDielectric { reflectance, .. }, SpecularReflectance)
            | (Bsdf::ThinDielectric { reflectance, .. }, SpecularReflectance)
            | (
                Bsdf::Plastic {
                    specular: reflectance,
                    ..
                },
                SpecularReflectance,
            )
            | (
                Bsdf::Phong {
                    ks: reflectance, ..
                },
                SpecularReflectance,
            ) => reflectance,
            (Bsdf::TintedDielectric { transmittance, .. }, SpecularTransmittance)
            | (Bsdf::ThinDielectric { transmittance, .. }, SpecularTransmittance) => transmittance,
            _ => return false,
        };
        *target = value;
        true
    }

    /// Whether the BSDF has parameter `slot` (see [`Bsdf::set_param`]).
    pub fn has_param(&self, slot: Slot) -> bool {
        self.clone().set_param(slot, Vec3::ONE)
    }
}

impl Material {
    /// Binds `texture` to parameter `slot`, replacing an earlier binding of that slot (and
    /// updating plastic's specular sampling weight to the textures' means, as Mitsuba's);
    /// an error naming the parameter if the BSDF has none such.
    pub fn bind_texture(&mut self, slot: Slot, texture: TextureRef) -> Result<(), String> {
        if !self.bsdf.has_param(slot) {
            return Err(format!(
                "material `{}`: its BSDF has no parameter `{}` for a texture",
                self.name,
                slot.name()
            ));
        }
        if let Some(e) = texture.validate() {
            return Err(format!("material `{}`: `{}`: {e}", self.name, slot.name()));
        }
        self.textures.retain(|b| b.slot != slot);
        self.textures.push(TextureBinding { slot, texture });
        self.update_sampling_weights();
        Ok(())
    }

    /// Recomputes plastic's specular sampling weight from its colours or their textures.
    fn update_sampling_weights(&mut self) {
        let mean_of = |slot: Slot, c: Vec3, textures: &[TextureBinding]| {
            textures
                .iter()
                .find(|b| b.slot == slot)
                .map_or_else(|| super::bsdf::colour_mean(c), |b| b.texture.mean())
        };
        let mut b = &mut self.bsdf;
        while let Bsdf::Mask { nested, .. } = b {
            b = nested;
        }
        if let Bsdf::Plastic {
            diffuse,
            specular,
            specular_weight,
            ..
        } = b
        {
            *specular_weight = super::bsdf::plastic_specular_weight(
                mean_of(Slot::DiffuseReflectance, *diffuse, &self.textures),
                mean_of(Slot::SpecularReflectance, *specular, &self.textures),
            );
        }
    }

    /// The material at a surface point of texture coordinates `uv`: its BSDF with every bound
    /// texture evaluated there (no name, no bindings; the rest copied). Allocates only for a
    /// mask's nested BSDF.
    pub fn at(&self, uv: Vec2) -> Material {
        let mut bsdf = self.bsdf.clone();
        for b in &self.textures {
            let v = if b.slot == Slot::Opacity {
                Vec3::splat(b.texture.eval_1(uv))
            } else {
                b.texture.eval(uv)
            };
            bsdf.set_param(b.slot, v);
        }
        Material {
            name: String::new(),
            bsdf,
            emission: self.emission,
            ambient: self.ambient,
            two_sided: self.two_sided,
            textures: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(v: [f32; 3]) -> TextureRef {
        Arc::new(Texture::Constant(Vec3::from(v)))
    }

    /// The checkerboard against Mitsuba 3.9.1 (exact): `eval` at uvs in all four squares,
    /// beyond [0, 1) and negative, `eval_1`'s opposite parity, Mitsuba's defaults under a
    /// `to_uv` scale of (4, 2), and the mean. From `mi.load_dict({'type': 'checkerboard',
    /// 'color0': {'type': 'rgb', 'value': [0.9, 0.1, 0.1]}, 'color1': ...}).eval(si)` with
    /// `si.uv` set (`/work/mi-venv/bin/python`, `scalar_rgb`).
    #[test]
    fn checkerboard_matches_mitsuba() {
        let (red, blue) = ([0.9, 0.1, 0.1], [0.1, 0.1, 0.9]);
        let t = Texture::Checkerboard {
            color0: c(red),
            color1: c(blue),
            to_uv: Affine2::IDENTITY,
        };
        for (uv, want) in [
            ((0.25, 0.25), red),
            ((0.75, 0.25), blue),
            ((0.25, 0.75), blue),
            ((0.75, 0.75), red),
            ((1.3, 0.1), red),
            ((-0.2, 0.4), blue),
        ] {
            assert_eq!(t.eval(Vec2::new(uv.0, uv.1)), Vec3::from(want), "{uv:?}");
        }
        // eval_1 of scalar colours 0.9 / 0.1: Mitsuba gives 0.1 at (0.25, 0.25), 0.9 at
        // (0.75, 0.25).
        let s = Texture::Checkerboard {
            color0: c([0.9; 3]),
            color1: c([0.1; 3]),
            to_uv: Affine2::IDENTITY,
        };
        assert!((s.eval_1(Vec2::new(0.25, 0.25)) - 0.1).abs() < 1e-7);
        assert!((s.eval_1(Vec2::new(0.75, 0.25)) - 0.9).abs() < 1e-7);
        let Texture::Checkerboard { color0, color1, .. } = Texture::checkerboard_default() else {
            unreachable!()
        };
        let d = Texture::Checkerboard {
            color0,
            color1,
            to_uv: Affine2::from_scale(Vec2::new(4.0, 2.0)),
        };
        for (uv, want) in [((0.1, 0.1), 0.4), ((0.2, 0.1), 0.2), ((0.1, 0.3), 0.2)] {
            assert_eq!(d.eval(Vec2::new(uv.0, uv.1)), Vec3::splat(want), "{uv:?}");
        }
        assert!((d.mean() - 0.3).abs() < 1e-7);
        assert!((t.mean() - (1.1 / 3.0)).abs() < 1e-6);
    }

    /// A bound texture drives its parameter at each uv (one shared `Arc` for two materials),
    /// a binding to a parameter the BSDF lacks is an error naming it, plastic's sampling
    /// weight follows the texture's mean, and a glass given a tint becomes the tinted one.
    #[test]
    fn bound_textures_drive_their_parameters() {
        let checker: TextureRef = Arc::new(Texture::checkerboard_default());
        let mut a = Material::lambert("a", Vec3::splat(0.8));
        let mut b = Material::new("b", Bsdf::plastic(Vec3::splat(0.5), Vec3::ONE, 1.5, false));
        a.bind_texture(Slot::DiffuseReflectance, checker.clone())
            .unwrap();
        b.bind_texture(Slot::DiffuseReflectance, checker.clone())
            .unwrap();
        assert_eq!(Arc::strong_count(&checker), 3);
        let at = |m: &Material, u: f32, v: f32| m.at(Vec2::new(u, v)).bsdf;
        assert_eq!(
            at(&a, 0.25, 0.25),
            Bsdf::Lambert {
                albedo: Vec3::splat(0.4)
            }
        );
        assert_eq!(
            at(&a, 0.75, 0.25),
            Bsdf::Lambert {
                albedo: Vec3::splat(0.2)
            }
        );
        let Bsdf::Plastic {
            specular_weight, ..
        } = b.bsdf
        else {
            unreachable!()
        };
        // mean(diffuse) = 0.3 now: sw = 1 / 1.3.
        assert!((specular_weight - 1.0 / 1.3).abs() < 1e-6);
        let e = a.bind_texture(Slot::Opacity, checker.clone()).unwrap_err();
        assert!(e.contains("`a`") && e.contains("`opacity`"), "{e}");
        let mut glass = Material::new("g", Bsdf::Dielectric { eta: 1.5 });
        glass
            .bind_texture(Slot::SpecularTransmittance, checker.clone())
            .unwrap();
        assert_eq!(
            at(&glass, 0.25, 0.25),
            Bsdf::TintedDielectric {
                eta: 1.5,
                reflectance: Vec3::ONE,
                transmittance: Vec3::splat(0.4)
            }
        );
        let mut mask = Material::new(
            "m",
            Bsdf::Mask {
                opacity: 1.0,
                nested: Box::new(Bsdf::Lambert { albedo: Vec3::ONE }),
            },
        );
        mask.bind_texture(Slot::Opacity, checker.clone()).unwrap();
        mask.bind_texture(Slot::DiffuseReflectance, checker)
            .unwrap();
        let Bsdf::Mask { opacity, nested } = at(&mask, 0.25, 0.25) else {
            unreachable!()
        };
        // eval_1's parity: color1 (0.2) at (0.25, 0.25); eval's: color0 (0.4).
        assert!((opacity - 0.2).abs() < 1e-7);
        assert_eq!(
            *nested,
            Bsdf::Lambert {
                albedo: Vec3::splat(0.4)
            }
        );
    }
}
