//! Tests of the engine's handling of Mitsuba's materials: one-sided surfaces, `twosided`
//! symmetry, textures evaluated at the hit's uv, and bit-identical images for scenes without
//! them whichever kernel runs.

use std::sync::Arc;

use glam::{Vec2, Vec3};

use super::path::{select, KernelFlags};
use super::{Engine, EngineSettings, KernelFn};
use crate::scene::texture::{Slot, Texture};
use crate::scene::{builtin, Bsdf, CameraDesc, Integrator, Light, Material, Scene};

/// Per-pixel radiance summed over `frames` frames of pixel-centre rays, with `kernel`.
fn render_with(engine: &Engine, kernel: KernelFn, w: u32, h: u32, frames: u32) -> Vec<Vec3> {
    let cam = engine.scene.camera.info(w, h).unwrap();
    let mut sum = vec![Vec3::ZERO; (w * h) as usize];
    for f in 0..frames {
        for y in 0..h {
            for x in 0..w {
                let (o, d) = cam.primary_ray(x as f32 + 0.5, y as f32 + 0.5);
                let hit = engine.accel().closest(o, d, f32::INFINITY);
                let pixel = y * w + x;
                let (l, _) = kernel(engine, pixel, f, engine.light_for_frame(f), d, hit);
                sum[pixel as usize] += l;
            }
        }
    }
    sum
}

fn settings(integrator: Integrator, max_depth: u32) -> EngineSettings {
    EngineSettings {
        seed: 7,
        max_depth,
        rr_depth: 3,
        integrator,
        ..EngineSettings::default()
    }
}

/// A unit quad in the z = 0 plane facing +z (uvs (0,0)..(1,1)), material `m`, a point light
/// and the camera on side `side` (+1 or -1) of it, background black.
fn quad_scene(m: Material, side: f32) -> Scene {
    let mut scene = Scene::empty("quad");
    let id = scene.add_material(m);
    let mut quad = builtin::quad([-1.0, -1.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]);
    quad.uvs = Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
    scene.add_mesh_grouped(&quad, id).unwrap();
    scene.lights.push(Light::Point {
        position: Vec3::new(0.3, 0.2, 2.0 * side),
        intensity: Vec3::splat(4.0),
    });
    scene.background = Vec3::ZERO;
    scene.camera = CameraDesc {
        position: Vec3::new(0.0, 0.0, 3.0 * side),
        look_at: Vec3::ZERO,
        up: Vec3::Y,
        fov_deg: 30.0,
        sensor: None,
    };
    scene.finish_lights();
    scene
}

/// A one-sided diffuse surface seen from its back is exactly black (Mitsuba's BSDFs are
/// one-sided) while its front is lit, for both integrators; the same material two-sided is
/// lit from the back too, with the same image as from the front (within 1e-5 relative: the
/// scene is mirror-symmetric), so `twosided` mirrors the BSDF to the back.
#[test]
fn one_sided_back_is_black_and_two_sided_is_symmetric() {
    for integrator in [Integrator::Path, Integrator::Whitted] {
        for bsdf in [
            Bsdf::Lambert {
                albedo: Vec3::splat(0.7),
            },
            Bsdf::plastic(Vec3::splat(0.5), Vec3::ONE, 1.5, false),
        ] {
            let mut one = Material::new("one", bsdf.clone());
            one.two_sided = false;
            let two = Material::new("two", bsdf);
            let img = |m: &Material, side: f32| {
                let e = Engine::new(quad_scene(m.clone(), side), settings(integrator, 2));
                render_with(&e, e.kernel, 8, 8, 2)
            };
            let sum = |v: &[Vec3]| v.iter().map(|l| l.x + l.y + l.z).sum::<f32>();
            let front = img(&one, 1.0);
            assert!(sum(&front) > 0.1, "{integrator:?} front {}", sum(&front));
            let back = img(&one, -1.0);
            assert_eq!(
                sum(&back),
                0.0,
                "{integrator:?}: the back of a one-sided surface"
            );
            let e = Engine::new(quad_scene(one.clone(), 1.0), settings(integrator, 2));
            assert!(e.flags.one_sided && e.flags.ext());
            let (f2, b2) = (img(&two, 1.0), img(&two, -1.0));
            // Seen from behind the image is mirrored in x.
            for y in 0..8 {
                for x in 0..8 {
                    let (a, b) = (f2[y * 8 + x], b2[y * 8 + (7 - x)]);
                    assert!(
                        (a - b).abs().max_element() <= 1e-5 * a.max_element().max(1e-3),
                        "{integrator:?} ({x}, {y}): {a} vs {b}"
                    );
                }
            }
            // The front of the one-sided surface is the two-sided one's.
            // (The two-sided Lambert runs the specialised kernel: rounding differs.)
            assert!(front
                .iter()
                .zip(&f2)
                .all(|(a, b)| (*a - *b).abs().max_element() <= 1e-5 * a.max_element().max(1e-3)));
        }
    }
}

/// A checkerboard on a lit quad: with direct light only every pixel is the Lambert radiance
/// of color0 or color1 at its point (relative 1e-4) according to the checkerboard at the
/// hit's interpolated uv, and both colours appear.
#[test]
fn checkerboard_texture_is_evaluated_at_the_hit_uv() {
    let tex = Arc::new(Texture::Checkerboard {
        color0: Arc::new(Texture::Constant(Vec3::new(0.9, 0.1, 0.1))),
        color1: Arc::new(Texture::Constant(Vec3::new(0.1, 0.1, 0.9))),
        to_uv: glam::Affine2::from_scale(Vec2::splat(2.0)),
    });
    let mut m = Material::lambert("checker", Vec3::splat(0.5));
    m.bind_texture(Slot::DiffuseReflectance, tex.clone())
        .unwrap();
    let engine = Engine::new(quad_scene(m, 1.0), settings(Integrator::Path, 0));
    assert!(engine.flags.textures && engine.flags.ext());
    let (w, h) = (12u32, 12u32);
    let img = render_with(&engine, engine.kernel, w, h, 1);
    let cam = engine.scene.camera.info(w, h).unwrap();
    let (mut reds, mut blues) = (0, 0);
    for y in 0..h {
        for x in 0..w {
            let (o, d) = cam.primary_ray(x as f32 + 0.5, y as f32 + 0.5);
            let hit = engine.accel().closest(o, d, f32::INFINITY).unwrap();
            let s = engine.surface_at(d, &hit);
            let uv = engine.uv_at(&s);
            assert!(
                (uv - Vec2::new((s.position.x + 1.0) / 2.0, (s.position.y + 1.0) / 2.0))
                    .abs()
                    .max_element()
                    < 1e-5,
                "uv {uv} at {}",
                s.position
            );
            let albedo = tex.eval(uv);
            let l = Vec3::new(0.3, 0.2, 2.0) - s.position;
            let e = 4.0 * l.normalize().z / l.length_squared();
            let want = albedo * std::f32::consts::FRAC_1_PI * e;
            let got = img[(y * w + x) as usize];
            assert!(
                (got - want).abs().max_element() <= 1e-4 * want.max_element(),
                "({x}, {y}): {got} vs {want}"
            );
            if albedo.x > 0.5 {
                reds += 1;
            } else {
                blues += 1;
            }
        }
    }
    assert!(reds > 20 && blues > 20, "{reds} {blues}");
}

/// Scenes with neither textures nor one-sided materials derive neither flag and run the
/// kernels they ran before; and the kernels with the extras compiled in (flags forced on)
/// render them bit-identically, sample by sample: the extras change nothing where unused.
/// The default scene and the thesis's materials scene, both integrators, 3 frames.
#[test]
fn scenes_without_the_extras_render_bit_identically_with_them_forced_on() {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/scenes/materials.toml"
    );
    let scenes = [
        builtin::default_scene(),
        crate::scene::load(dir).expect("the materials scene"),
    ];
    for scene in scenes {
        for integrator in [Integrator::Path, Integrator::Whitted] {
            let engine = Engine::new(scene.clone(), settings(integrator, 3));
            assert!(!engine.flags.textures && !engine.flags.one_sided && !engine.flags.ext());
            let forced = select(KernelFlags {
                textures: true,
                one_sided: true,
                general: true,
                ..engine.flags
            });
            let plain = select(KernelFlags {
                general: true,
                ..engine.flags
            });
            let (w, h) = (20, 15);
            let a = render_with(&engine, plain, w, h, 3);
            let b = render_with(&engine, forced, w, h, 3);
            let bits = |v: &[Vec3]| -> Vec<[u32; 3]> {
                v.iter().map(|l| l.to_array().map(f32::to_bits)).collect()
            };
            assert_eq!(bits(&a), bits(&b), "{} {integrator:?}", scene.name);
            assert!(a.iter().any(|l| l.max_element() > 0.0));
        }
    }
}

/// Null counts as a bounce (Mitsuba's `path`): a camera looking at a lit diffuse quad through
/// a null quad sees it only with `max_depth >= 1`; with it the image equals the one without the
/// null quad (relative 1e-4: the general kernel's rounding and the extra ray offsets).
#[test]
fn null_passes_light_through_and_counts_as_a_bounce() {
    let base = quad_scene(Material::lambert("grey", Vec3::splat(0.6)), 1.0);
    let mut with_null = base.clone();
    let null = with_null.add_material(Material::new("null", Bsdf::Null));
    with_null
        .add_mesh_grouped(
            // Between the light (z = 2) and the camera (z = 3): shadow rays stay unblocked.
            &builtin::quad([-2.0, -2.0, 2.5], [4.0, 0.0, 0.0], [0.0, 4.0, 0.0]),
            null,
        )
        .unwrap();
    with_null.finish_lights();
    let img = |s: &Scene, depth| {
        let e = Engine::new(s.clone(), settings(Integrator::Path, depth));
        render_with(&e, e.kernel, 8, 8, 1)
    };
    let cut = img(&with_null, 0);
    assert!(cut.iter().all(|l| *l == Vec3::ZERO));
    let (a, b) = (img(&base, 0), img(&with_null, 1));
    for (a, b) in a.iter().zip(&b) {
        assert!(
            (*a - *b).abs().max_element() <= 1e-4 * a.max_element().max(1e-3),
            "{a} vs {b}"
        );
    }
}

/// The surface facts the stages read give a textured material's albedo at the hit (the
/// checkerboard's colour there), a constant material's as before.
#[test]
fn surface_info_albedo_follows_the_texture() {
    let tex = Arc::new(Texture::checkerboard_default());
    let mut m = Material::lambert("checker", Vec3::splat(0.5));
    m.bind_texture(Slot::DiffuseReflectance, tex.clone())
        .unwrap();
    let engine = Engine::new(quad_scene(m, 1.0), settings(Integrator::Path, 0));
    let mut rays = tessera_sdk::abi::RayPack::NULL;
    let mut seen = Vec::new();
    for (i, (x, y)) in [(-0.5f32, -0.5f32), (0.5, -0.5), (0.3, 0.7), (-0.7, 0.2)]
        .iter()
        .enumerate()
    {
        let o = Vec3::new(*x, *y, 3.0);
        rays.set(0, o, -Vec3::Z);
        let mut hits = tessera_sdk::abi::HitPack::default();
        engine.trace_pack(&rays, &mut hits, 1);
        let info = engine.surface_info(&rays, &hits, 0).expect("the quad");
        let uv = Vec2::new((x + 1.0) / 2.0, (y + 1.0) / 2.0);
        let want = tex.eval(uv);
        assert!(
            (Vec3::from(info.albedo) - want).abs().max_element() < 1e-6,
            "{i}: {:?} vs {want}",
            info.albedo
        );
        seen.push(want.x);
    }
    assert!(seen.contains(&0.4) && seen.contains(&0.2), "{seen:?}");
}

/// Switching `mirror` and `refraction` off gives Mitsuba's BSDFs the documented fallbacks, and
/// a texture stays bound only where the fallback has its parameter; with both on nothing
/// changes. The scene calls for `mirror` (conductor, plastic) and `refraction` (thin slab,
/// mask).
#[test]
fn switched_off_effects_reduce_the_smooth_bsdfs() {
    use crate::engine::effects::{reduce_scene, Effects};
    let mut scene = quad_scene(Material::lambert("grey", Vec3::splat(0.5)), 1.0);
    let (eta, k) = crate::scene::bsdf::named::conductor("Cu").unwrap();
    let cu = Bsdf::SmoothConductor {
        specular: Vec3::ONE,
        eta,
        k,
    };
    let mut plastic = Material::new("p", Bsdf::plastic(Vec3::splat(0.3), Vec3::ONE, 1.5, false));
    let tex = Arc::new(Texture::checkerboard_default());
    plastic
        .bind_texture(Slot::DiffuseReflectance, tex.clone())
        .unwrap();
    plastic
        .bind_texture(Slot::SpecularReflectance, tex)
        .unwrap();
    scene.materials.push(Material::new("cu", cu.clone()));
    scene.materials.push(plastic);
    let thin = Bsdf::ThinDielectric {
        eta: 1.5,
        reflectance: Vec3::ONE,
        transmittance: Vec3::ONE,
    };
    scene.materials.push(Material::new("thin", thin));
    let leaf = Bsdf::Mask {
        opacity: 0.5,
        nested: Box::new(Bsdf::Lambert {
            albedo: Vec3::splat(0.2),
        }),
    };
    scene.materials.push(Material::new("leaf", leaf));
    scene.materials.push(Material::new("null", Bsdf::Null));
    let on = Effects::derive(&scene);
    assert!(on.mirror && on.refraction);
    let mut same = scene.clone();
    reduce_scene(&mut same, &on);
    assert_eq!(same.materials, scene.materials);
    let off = Effects {
        mirror: false,
        refraction: false,
        ..on
    };
    reduce_scene(&mut scene, &off);
    let bsdf = |i: usize| scene.materials[i].bsdf.clone();
    assert_eq!(
        bsdf(1),
        Bsdf::Lambert {
            albedo: cu.albedo()
        }
    );
    assert_eq!(
        bsdf(2),
        Bsdf::Lambert {
            albedo: Vec3::splat(0.3)
        }
    );
    assert_eq!(scene.materials[2].textures.len(), 1);
    assert_eq!(
        scene.materials[2].textures[0].slot,
        Slot::DiffuseReflectance
    );
    assert_eq!(
        bsdf(3),
        Bsdf::Lambert {
            albedo: Vec3::splat(0.8)
        }
    );
    assert_eq!(
        bsdf(4),
        Bsdf::Lambert {
            albedo: Vec3::splat(0.2)
        }
    );
    assert_eq!(bsdf(5), Bsdf::Null);
}

/// Side by side with Mitsuba 3.9.1: a sphere filling the view in a white furnace (escaping
/// rays see radiance 1), rendered by the path tracer, has the image mean of Mitsuba's render
/// within 1% per channel for plastic (linear and nonlinear) and gold; tessera's sphere is an
/// icosphere (level 4, smooth normals), Mitsuba's analytic. Mitsuba's means from
///
/// ```text
/// mi.render(mi.load_dict({'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 5},
///   'sensor': {'type': 'perspective', 'fov': 20, 'to_world': look_at([0, 0, 2.5], [0, 0, 0],
///     [0, 1, 0]), 'film': {'type': 'hdrfilm', 'width': 32, 'height': 32,
///     'rfilter': {'type': 'box'}}, 'sampler': {'type': 'independent', 'sample_count': 256}},
///   'env': {'type': 'constant'}, 'sphere': {'type': 'sphere', 'bsdf': BSDF}})).mean
/// ```
/// with BSDF `{'type': 'plastic', 'diffuse_reflectance': rgb [0.8, 0.3, 0.1]}`, `{'type':
/// 'plastic', 'nonlinear': True, 'int_ior': 1.9, 'diffuse_reflectance': rgb [0.2, 0.6, 0.9]}`
/// and `{'type': 'conductor', 'material': 'Au'}` (`/work/mi-venv/bin/python`, `scalar_rgb`).
#[test]
fn white_furnace_spheres_match_mitsuba_renders() {
    let air = crate::scene::bsdf::named::dielectric_ior("air").unwrap();
    let poly = crate::scene::bsdf::named::dielectric_ior("polypropylene").unwrap();
    let (eta, k) = crate::scene::bsdf::named::conductor("Au").unwrap();
    let cases = [
        (
            Bsdf::plastic(Vec3::new(0.8, 0.3, 0.1), Vec3::ONE, poly / air, false),
            Vec3::new(0.808_943, 0.327_940_1, 0.135_539),
        ),
        (
            Bsdf::plastic(Vec3::new(0.2, 0.6, 0.9), Vec3::ONE, 1.9 / air, true),
            Vec3::new(0.147_665_04, 0.333_574_12, 0.711_256_8),
        ),
        (
            Bsdf::SmoothConductor {
                specular: Vec3::ONE,
                eta,
                k,
            },
            Vec3::new(0.966_590_9, 0.801_874_9, 0.324_810_95),
        ),
    ];
    for (bsdf, want) in cases {
        let mut scene = Scene::empty("furnace");
        let mut m = Material::new("m", bsdf.clone());
        m.two_sided = false;
        let id = scene.add_material(m);
        scene
            .add_mesh_grouped(&builtin::icosphere(Vec3::ZERO, 1.0, 4, true), id)
            .unwrap();
        scene.headlight = false;
        scene.background = Vec3::ONE;
        scene.camera = CameraDesc {
            position: Vec3::new(0.0, 0.0, 2.5),
            look_at: Vec3::ZERO,
            up: Vec3::Y,
            fov_deg: 20.0,
            sensor: None,
        };
        scene.finish_lights();
        let engine = Engine::new(scene, settings(Integrator::Path, 4));
        let frames = 128;
        let img = render_with(&engine, engine.kernel, 32, 32, frames);
        let mean = img.iter().fold(Vec3::ZERO, |a, l| a + *l) / (img.len() as f32 * frames as f32);
        assert!(
            ((mean - want) / want).abs().max_element() < 0.01,
            "{bsdf:?}: {mean} vs Mitsuba's {want}"
        );
    }
}
