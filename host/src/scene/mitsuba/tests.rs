//! Tests of the Mitsuba loader on our own scenes (tests/scenes/mitsuba): what each element
//! becomes, the TOML twin, the camera against Mitsuba's rays, the errors, and a fuzz test.

use std::path::{Path, PathBuf};

use glam::Vec3;

use super::super::{load_with, Bsdf, Light, Scene};

/// tests/scenes/mitsuba/`name`.
fn scene_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/scenes/mitsuba")
        .join(name)
}

fn load(name: &str, defines: &[(&str, &str)]) -> Result<Scene, String> {
    let d: Vec<(String, String)> = defines
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    load_with(&scene_path(name).display().to_string(), &d).map_err(|e| e.to_string())
}

/// The XML twin of a TOML scene gives the same scene: triangles, normals, uvs, each
/// triangle's material, the camera (within 1e-5: the fov goes through a tangent), the light,
/// resolution, frames, depth, background and headlight.
#[test]
fn the_xml_twin_of_a_toml_scene_is_the_same_scene() {
    let x = load("twin.xml", &[]).unwrap();
    let t = load("twin.toml", &[]).unwrap();
    assert_eq!(x.triangles, t.triangles);
    assert_eq!(x.normals, t.normals);
    // Mitsuba flips an OBJ's v (`flip_tex_coords`, on by default): Scene::uvs hold the uv
    // Mitsuba's textures see.
    let flipped: Vec<[glam::Vec2; 3]> = t
        .uvs
        .iter()
        .map(|tri| tri.map(|uv| glam::Vec2::new(uv.x, 1.0 - uv.y)))
        .collect();
    assert_eq!(x.uvs, flipped);
    assert_eq!(x.triangles.len(), 2);
    for (a, b) in x.tri_material.iter().zip(&t.tri_material) {
        let (ma, mb) = (&x.materials[*a as usize], &t.materials[*b as usize]);
        assert_eq!(
            (&ma.bsdf, ma.emission, ma.two_sided),
            (&mb.bsdf, mb.emission, mb.two_sided)
        );
    }
    // Mitsuba's lookat makes up orthogonal to the view; the rays are the same.
    let (a, b) = (
        x.camera.info(32, 24).unwrap(),
        t.camera.info(32, 24).unwrap(),
    );
    for (p, q) in [
        (a.position, b.position),
        (a.top_left, b.top_left),
        (a.step_x, b.step_x),
        (a.step_y, b.step_y),
    ] {
        assert!(
            (Vec3::from(p) - Vec3::from(q)).length() < 1e-5,
            "{p:?} vs {q:?}"
        );
    }
    assert_eq!(x.lights, t.lights);
    assert_eq!(
        (
            x.resolution,
            x.frames,
            x.max_depth,
            x.background,
            x.headlight
        ),
        (
            t.resolution,
            t.frames,
            t.max_depth,
            t.background,
            t.headlight
        )
    );
    let nee = |s: &Scene| {
        s.render_set
            .iter()
            .rfind(|(k, _)| k == "engine.last_vertex_nee")
            .map(|(_, v)| v.clone())
    };
    assert_eq!(nee(&x), Some("false".to_string()));
    assert_eq!(nee(&x), nee(&t));
    assert!(x.warnings.is_empty(), "{:?}", x.warnings);
}

/// Primary rays of our copy of Mitsuba's floating_sphere sensor (default 50 mm focal
/// length, a +z-up lookat) start and point where Mitsuba's do, within 1e-5. The values
/// were printed by Mitsuba 3.9.1:
/// `/work/mi-venv/bin/python -c "import mitsuba as mi; mi.set_variant('scalar_rgb');
/// c = mi.load_file('tests/scenes/mitsuba/camera.xml').sensors()[0];
/// print(c.sample_ray(0, 0.5, mi.Point2f(u, v), mi.Point2f(0.5))[0].d)"`.
#[test]
#[allow(clippy::excessive_precision)] // The values as Mitsuba printed them.
fn camera_rays_match_mitsuba() {
    let s = load("camera.xml", &[]).unwrap();
    assert_eq!(s.resolution, (48, 32));
    assert_eq!(s.frames, 32);
    let info = s.camera.info(48, 32).unwrap();
    // (film u, v), Mitsuba's origin (on the near plane) and direction.
    let cases = [
        (
            (0.5, 0.5),
            [-2.9802322e-10, -4.99004984, 0.99900496],
            [-2.9802322e-08, 0.9950372, -0.0995037],
        ),
        (
            (0.0, 0.0),
            [-0.0036, -4.98981094, 1.00139308],
            [-0.33040035, 0.93514144, 0.12785137],
        ),
        (
            (1.0, 0.25),
            [0.0036, -4.98993015, 1.00019896],
            [0.33658087, 0.94147074, 0.01860615],
        ),
        (
            (0.3, 0.9),
            [-0.00144, -4.99024057, 0.99709451],
            [-0.14002378, 0.94898444, -0.28252792],
        ),
    ];
    for ((u, v), want_o, want_d) in cases {
        let (o, d) = info.primary_ray(u * 48.0, v * 32.0);
        let d = d.normalize();
        assert!(
            (d - Vec3::from(want_d)).length() < 1e-5,
            "({u}, {v}): {d} vs {want_d:?}"
        );
        assert!(
            (o - Vec3::from(want_o)).length() < 1e-5,
            "({u}, {v}): {o} vs {want_o:?}"
        );
    }
}

/// Every supported shape, transform, include, default and emitter of shapes.xml becomes
/// what it should: triangle counts per shape, the bounds of each, the materials and lights.
#[test]
fn every_supported_element_loads_as_documented() {
    let s = load("shapes.xml", &[]).unwrap();
    assert_eq!(s.resolution, (32, 24));
    assert_eq!(s.frames, 4);
    assert_eq!(s.max_depth, super::super::MAX_DEPTH);
    assert!(
        s.render_set
            .contains(&("engine.rr_depth".to_string(), "2".to_string())),
        "{:?}",
        s.render_set
    );
    assert!(s
        .render_set
        .contains(&("engine.lights".to_string(), "all".to_string())));
    // fov 45 along the smaller axis (the height of 32 x 24): the vertical fov.
    assert!((s.camera.fov_deg - 45.0).abs() < 1e-4);
    // Meshes in order: rectangle, sphere, cube, cylinder, disk, ply, two instances.
    let count = |m: u32| s.tri_mesh.iter().filter(|&&x| x == m).count();
    let (nu, nv) = super::super::shapes::SPHERE_QUADS;
    let seg = super::super::shapes::SEGMENTS as usize;
    let counts: Vec<usize> = (0..8).map(count).collect();
    assert_eq!(
        counts,
        vec![2, (nu * (2 * nv - 2)) as usize, 12, 2 * seg, seg, 4, 2, 2]
    );
    let bounds = |m: u32| {
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = -lo;
        for (t, _) in s.triangles.iter().zip(&s.tri_mesh).filter(|(_, &x)| x == m) {
            for v in t {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
        }
        (lo, hi)
    };
    let close = |a: Vec3, b: [f32; 3]| (a - Vec3::from(b)).length() < 1e-4;
    let (lo, hi) = bounds(0);
    assert!(close(lo, [-5.0, -5.0, 0.0]) && close(hi, [5.0, 5.0, 0.0]));
    let (lo, hi) = bounds(1);
    assert!(
        close(lo, [-2.0, -0.5, 0.5]) && close(hi, [-1.0, 0.5, 1.5]),
        "{lo} {hi}"
    );
    // The cube: scaled to 0.3, turned 45 degrees about z, lifted to z = 0.3.
    let (lo, hi) = bounds(2);
    let r = 0.3 * std::f32::consts::SQRT_2;
    assert!(
        close(lo, [1.5 - r, -r, 0.0]) && close(hi, [1.5 + r, r, 0.6]),
        "{lo} {hi}"
    );
    let (lo, hi) = bounds(3);
    assert!(
        close(lo, [-0.25, 0.75, 0.0]) && close(hi, [0.25, 1.25, 1.0]),
        "{lo} {hi}"
    );
    // The disk: mirrored in z by its matrix, at z = 3, facing down (-z) as Mitsuba's does.
    let (lo, hi) = bounds(4);
    assert!(
        close(lo, [-0.5, -0.5, 3.0]) && close(hi, [0.5, 0.5, 3.0]),
        "{lo} {hi}"
    );
    let disk = s.tri_mesh.iter().position(|&m| m == 4).unwrap();
    assert!(super::super::face_normal(&s.triangles[disk]).z < -0.999);
    assert!(s.normals[disk].iter().all(|n| n.z < -0.999));
    // The ply, with face normals: its corner normals are the face normal.
    let ply = s.tri_mesh.iter().position(|&m| m == 5).unwrap();
    assert_eq!(
        s.tri_material[ply], s.tri_material[0],
        "the named ref to `grey`"
    );
    let f = super::super::face_normal(&s.triangles[ply]);
    assert!(s.normals[ply].iter().all(|n| (*n - f).length() < 1e-6));
    let (lo, hi) = bounds(6);
    // The group's quad, turned into the z = 0 plane, placed by each instance.
    assert!(
        close(lo, [-1.2, -1.2, 0.5]) && close(hi, [-0.8, -0.8, 0.5]),
        "{lo} {hi}"
    );
    let (lo, _) = bounds(7);
    assert!(close(lo, [0.8, -1.2, 0.5]), "{lo}");
    // Materials: grey (a uniform spectrum), the sphere's glass (bk7 in vacuum), the cube's
    // spectrum, the cylinder's perfect mirror, the disk's emitter.
    let mat = |m: u32| {
        let t = s.tri_mesh.iter().position(|&x| x == m).unwrap();
        &s.materials[s.tri_material[t] as usize]
    };
    assert_eq!(
        mat(0).bsdf,
        Bsdf::Lambert {
            albedo: Vec3::splat(0.5)
        }
    );
    assert!(matches!(mat(1).bsdf, Bsdf::Dielectric { eta } if (eta - 1.5046).abs() < 1e-6));
    match mat(2).bsdf {
        Bsdf::Lambert { albedo } => {
            assert!((albedo - Vec3::new(0.854798, 0.687539, 0.265015)).length() < 2e-3)
        }
        ref b => panic!("{b:?}"),
    }
    assert_eq!(
        mat(3).bsdf,
        Bsdf::SmoothConductor {
            specular: Vec3::ONE,
            eta: Vec3::ZERO,
            k: Vec3::ONE
        }
    );
    assert!(
        !mat(0).two_sided && !mat(3).two_sided,
        "Mitsuba's bsdfs are one-sided"
    );
    assert_eq!(mat(4).emission, Vec3::splat(4.0));
    // Lights: the directional light (a uniform emitter spectrum is Mitsuba's purple-ish
    // xyz_to_srgb(1, 1, 1)), then the disk's area light and the constant emitter's
    // environment.
    assert!(matches!(
        &s.lights[0],
        Light::Directional { direction, irradiance }
            if *direction == Vec3::NEG_Z
                && (*irradiance - Vec3::new(1.204794, 0.948292, 0.908916)).length() < 1e-5
    ));
    assert!(matches!(&s.lights[1], Light::Area { emission, .. } if *emission == Vec3::splat(4.0)));
    assert!(matches!(&s.lights[2], Light::Environment));
    assert_eq!(s.lights.len(), 3);
    let env = s.environment.as_ref().expect("the constant emitter");
    assert_eq!(env.average(), Vec3::splat(0.1));
    assert_eq!(s.background, Vec3::ZERO);
    assert!(!s.headlight);
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
}

/// `-D` overrides a `<default>`, including the integrator type, as Mitsuba's tests use it.
#[test]
fn defines_override_defaults() {
    let s = load("shapes.xml", &[("spp", "9"), ("fov", "30")]).unwrap();
    assert_eq!(s.frames, 9);
    assert!((s.camera.fov_deg - 30.0).abs() < 1e-4);
    let s = load("shapes.xml", &[("integrator", "ptracer")]).unwrap();
    assert!(
        s.warnings.iter().any(|w| w.contains("`ptracer`")),
        "{:?}",
        s.warnings
    );
    // `direct` takes no max_depth: the parameter is reported, with the accepted ones.
    let e = load("shapes.xml", &[("integrator", "direct")]).unwrap_err();
    assert!(
        e.contains("unknown parameter `max_depth` of integrator `direct` (accepted: "),
        "{e}"
    );
    // `direct`: Mitsuba's sample counts (1 and 1 by default).
    let dir = tempfile::tempdir().unwrap();
    let glass = dir.path().join("glass.xml");
    std::fs::write(
        &glass,
        scene_with(
            "<integrator type=\"direct\"/><shape type=\"sphere\"><bsdf type=\"dielectric\"/></shape>",
        ),
    )
    .unwrap();
    let s = load_with(&glass.display().to_string(), &[]).unwrap();
    assert_eq!(
        s.integrator,
        super::super::Integrator::Direct {
            emitter_samples: 1,
            bsdf_samples: 1
        }
    );
    let twin = std::fs::read_to_string(scene_path("twin.xml")).unwrap();
    let p = dir.path().join("direct.xml");
    std::fs::create_dir(dir.path().join("meshes")).unwrap();
    std::fs::copy(
        scene_path("meshes/quad.obj"),
        dir.path().join("meshes/quad.obj"),
    )
    .unwrap();
    let direct = twin.replace(
        "<integrator type=\"path\">",
        "<integrator type=\"direct\"><integer name=\"emitter_samples\" value=\"2\"/>",
    );
    std::fs::write(
        &p,
        direct.replace("<integer name=\"max_depth\" value=\"5\"/>", ""),
    )
    .unwrap();
    let s = load_with(&p.display().to_string(), &[]).unwrap();
    assert_eq!(
        s.integrator,
        super::super::Integrator::Direct {
            emitter_samples: 2,
            bsdf_samples: 1
        }
    );
    let e = load("shapes.xml", &[("integrator", "bdpt")]).unwrap_err();
    assert!(e.contains("unsupported integrator type `bdpt` at "), "{e}");
    let e = load_with(
        &scene_path("twin.toml").display().to_string(),
        &[("spp".into(), "2".into())],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("-D spp=... defines a parameter of a Mitsuba scene"),
        "{e}"
    );
}

/// A serialized mesh (written by the test) loads by its shape_index, with its uvs flipped
/// to tessera's convention.
#[test]
fn serialized_shapes_load_by_index() {
    let dir = tempfile::tempdir().unwrap();
    let quad = |z: f32| super::super::MeshData {
        positions: vec![[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]],
        normals: None,
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        uvs: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
    };
    let bytes = super::super::serialized::tests::write_v4(&[quad(0.0), quad(2.0)]);
    std::fs::write(dir.path().join("m.serialized"), bytes).unwrap();
    let xml = scene_with(
        r#"<shape type="serialized"><string name="filename" value="m.serialized"/>
           <integer name="shape_index" value="1"/></shape>"#,
    );
    let p = dir.path().join("s.xml");
    std::fs::write(&p, xml).unwrap();
    let s = load_with(&p.display().to_string(), &[]).unwrap();
    assert_eq!(s.triangles.len(), 2);
    assert!(s.triangles.iter().flatten().all(|v| v.z == 2.0));
    assert_eq!(s.uvs[0][0], glam::Vec2::new(0.0, 0.0));
}

/// A checkerboard (with a nested one and a `to_uv`) binds to the diffuse reflectance, and a
/// texture type tessera lacks is refused with its position.
#[test]
fn checkerboard_textures_bind_to_their_parameter() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.xml");
    std::fs::write(
        &p,
        scene_with(
            r#"<texture type="checkerboard" id="inner"/>
            <shape type="rectangle"><bsdf type="diffuse">
              <texture type="checkerboard" name="reflectance">
                <rgb name="color0" value="0.9, 0.1, 0.1"/>
                <ref name="color1" id="inner"/>
                <transform name="to_uv"><scale x="4" y="2"/></transform>
              </texture>
            </bsdf></shape>"#,
        ),
    )
    .unwrap();
    let s = load_with(&p.display().to_string(), &[]).unwrap();
    let m = &s.materials[s.tri_material[0] as usize];
    assert_eq!(m.textures.len(), 1);
    assert_eq!(
        m.textures[0].slot,
        super::super::texture::Slot::DiffuseReflectance
    );
    // (0.05, 0.05) -> (0.2, 0.1): both parities low, color0; (0.2, 0.05) -> (0.8, 0.1): the
    // nested checkerboard, whose own uv (0.2, 0.05) gives its color0, 0.4.
    let tex = &m.textures[0].texture;
    assert_eq!(
        tex.eval(glam::Vec2::new(0.05, 0.05)),
        Vec3::new(0.9, 0.1, 0.1)
    );
    assert_eq!(tex.eval(glam::Vec2::new(0.2, 0.05)), Vec3::splat(0.4));
    std::fs::write(
        &p,
        scene_with(
            r#"<shape type="rectangle"><bsdf type="diffuse">
              <texture type="mesh_attribute" name="reflectance"/></bsdf></shape>"#,
        ),
    )
    .unwrap();
    let e = load_with(&p.display().to_string(), &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("unsupported texture type `mesh_attribute` at "),
        "{e}"
    );
}

/// `<texture type="bitmap">` in a diffuse reflectance and (by reference, with other lookup
/// parameters) in a plastic's and a checkerboard's colour: one decoded image for the file;
/// an unknown parameter, a bad `wrap_mode` and a missing file are refused with their place.
#[test]
fn bitmap_textures_load_once_and_bind() {
    let dir = tempfile::tempdir().unwrap();
    // 2x1 raw greyscale: 0 and 1.
    image::save_buffer_with_format(
        dir.path().join("t.png"),
        &[0, 255],
        2,
        1,
        image::ExtendedColorType::L8,
        image::ImageFormat::Png,
    )
    .unwrap();
    let p = dir.path().join("b.xml");
    let body = |extra: &str| {
        scene_with(&format!(
            r#"<shape type="rectangle"><bsdf type="diffuse">
              <texture type="bitmap" name="reflectance">
                <string name="filename" value="t.png"/>
                <boolean name="raw" value="true"/>{extra}
              </texture></bsdf></shape>
            <shape type="rectangle"><bsdf type="plastic">
              <texture type="bitmap" name="diffuse_reflectance">
                <string name="filename" value="t.png"/>
                <boolean name="raw" value="true"/>
                <string name="filter_type" value="nearest"/>
                <string name="wrap_mode" value="clamp"/>
              </texture></bsdf></shape>
            <shape type="rectangle"><bsdf type="diffuse">
              <texture type="checkerboard" name="reflectance">
                <texture type="bitmap" name="color0">
                  <string name="filename" value="t.png"/>
                  <boolean name="raw" value="true"/>
                  <transform name="to_uv"><scale x="0.5" y="1"/></transform>
                </texture>
              </texture></bsdf></shape>"#
        ))
    };
    std::fs::write(&p, body("")).unwrap();
    let s = load_with(&p.display().to_string(), &[]).unwrap();
    let tex = |i: usize| {
        let m = &s.materials[s.tri_material[2 * i] as usize];
        assert_eq!(m.textures.len(), 1);
        m.textures[0].texture.clone()
    };
    use super::super::texture::Texture;
    let (Texture::Bitmap(a), Texture::Bitmap(b)) = (&*tex(0), &*tex(1)) else {
        panic!("not bitmaps")
    };
    assert!(std::sync::Arc::ptr_eq(&a.image, &b.image));
    let uv = glam::Vec2::new;
    // Bilinear, repeat: halfway between the texel centres, 0.5; nearest: the texel.
    assert!(
        (tex(0).eval(uv(0.5, 0.5)) - Vec3::splat(0.5))
            .abs()
            .max_element()
            < 1e-6
    );
    assert_eq!(tex(1).eval(uv(0.7, 0.5)), Vec3::ONE);
    assert_eq!(tex(1).eval(uv(1.7, 0.5)), Vec3::ONE);
    // The checkerboard's color0 at (0.75, 0.75): the bitmap at (0.375, 0.75), 0.25.
    assert!(
        (tex(2).eval(uv(0.75, 0.75)) - Vec3::splat(0.25))
            .abs()
            .max_element()
            < 1e-6
    );
    for (extra, want) in [
        (r#"<float name="gamma" value="2"/>"#, "gamma"),
        (
            r#"<string name="wrap_mode" value="tile"/>"#,
            "`wrap_mode` `tile`",
        ),
    ] {
        std::fs::write(&p, body(extra)).unwrap();
        let e = load_with(&p.display().to_string(), &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains(want) && e.contains("b.xml:"), "{e}");
        assert!(!e.contains('\n'), "{e}");
    }
    std::fs::write(&p, body("").replacen("t.png", "gone.png", 1)).unwrap();
    let e = load_with(&p.display().to_string(), &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("gone.png") && e.contains("cannot open") && e.contains("b.xml:"),
        "{e}"
    );
}

/// Mitsuba's rough BSDFs load with their parameter names and defaults (beckmann, alpha 0.1,
/// visible normals; bk7 in air; polypropylene in air; named conductors), and what they do not
/// take is refused in one line.
#[test]
fn rough_bsdfs_load_with_mitsubas_names_and_defaults() {
    use super::super::bsdf::MicrofacetType;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("r.xml");
    let load_body = |body: &str| {
        std::fs::write(&p, scene_with(body)).unwrap();
        load_with(&p.display().to_string(), &[]).map_err(|e| e.to_string())
    };
    let s = load_body(
        r#"<shape type="sphere"><bsdf type="roughdielectric"/></shape>
        <shape type="sphere"><bsdf type="roughconductor">
            <string name="distribution" value="ggx"/><float name="alpha_u" value="0.05"/>
            <float name="alpha_v" value="0.3"/><string name="material" value="Au"/>
            <boolean name="sample_visible" value="false"/></bsdf></shape>
        <shape type="sphere"><bsdf type="roughplastic"><float name="alpha" value="0.2"/>
            <boolean name="nonlinear" value="true"/></bsdf></shape>"#,
    )
    .unwrap();
    let bsdfs: Vec<&Bsdf> = s.materials.iter().map(|m| &m.bsdf).collect();
    let dielectric = bsdfs
        .iter()
        .find_map(|b| match b {
            Bsdf::RoughDielectric {
                distribution, eta, ..
            } => Some((*distribution, *eta)),
            _ => None,
        })
        .expect("a rough dielectric");
    assert_eq!(dielectric.0.kind, MicrofacetType::Beckmann);
    assert_eq!((dielectric.0.alpha_u, dielectric.0.alpha_v), (0.1, 0.1));
    assert!(dielectric.0.sample_visible);
    assert!((dielectric.1 - (1.5046 / 1.000277) as f32).abs() < 1e-6);
    let (d, eta) = bsdfs
        .iter()
        .find_map(|b| match b {
            Bsdf::RoughConductor {
                distribution, eta, ..
            } => Some((*distribution, *eta)),
            _ => None,
        })
        .expect("a rough conductor");
    assert_eq!(d.kind, MicrofacetType::Ggx);
    assert_eq!((d.alpha_u, d.alpha_v, d.sample_visible), (0.05, 0.3, false));
    assert_eq!(
        Some(eta),
        super::super::bsdf::named::conductor("Au").map(|c| c.0)
    );
    assert!(bsdfs.iter().any(|b| matches!(b, Bsdf::RoughPlastic(_))));
    for (body, want) in [
        (
            r#"<shape type="sphere"><bsdf type="roughplastic"><float name="alpha_u" value="0.1"/><float name="alpha_v" value="0.2"/></bsdf></shape>"#,
            "roughplastic is isotropic",
        ),
        (
            r#"<shape type="sphere"><bsdf type="roughconductor"><texture type="checkerboard" name="alpha"/></bsdf></shape>"#,
            "a texture on roughconductor's `alpha` is not supported yet",
        ),
        (
            r#"<shape type="sphere"><bsdf type="roughdielectric"><string name="distribution" value="phong"/></bsdf></shape>"#,
            "unknown distribution `phong`",
        ),
        (
            r#"<shape type="sphere"><bsdf type="roughdielectric"><float name="alpha" value="-1"/></bsdf></shape>"#,
            "must be positive",
        ),
    ] {
        let e = load_body(body).unwrap_err();
        assert!(e.contains(want) && e.lines().count() == 1, "{want}: {e}");
        assert!(e.contains("r.xml:"), "{e}");
    }
}

/// A scene around `body`: a sensor and `body`.
fn scene_with(body: &str) -> String {
    format!(
        "<scene version=\"3.0.0\">\n<sensor type=\"perspective\"><float name=\"fov\" value=\"40\"/>\
         <film type=\"hdrfilm\"><rfilter type=\"box\"/></film></sensor>\n{body}\n</scene>\n"
    )
}

/// Each kind of bad input is one line naming the file, line and column and the cause.
#[test]
fn bad_scenes_are_one_line_errors_with_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let file = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    file(
        "loop.xml",
        "<scene version=\"3.0.0\"><include filename=\"loop.xml\"/></scene>",
    );
    let cases: &[(&str, String, &str)] = &[
        ("malformed.xml", "<scene version=\"3.0.0\">\n<shape type=\"sphere\">\n</scene>".into(), "malformed XML"),
        ("tag.xml", scene_with("<volume type=\"gridvolume\"/>"), "unsupported element <volume>"),
        ("unknown_tag.xml", scene_with("<frobnicate/>"), "unsupported element <frobnicate>"),
        ("type.xml", scene_with("<bsdf type=\"hair\"/>"), "unsupported bsdf type `hair` at "),
        (
            "param.xml",
            scene_with("<bsdf type=\"diffuse\"><float name=\"roughness\" value=\"1\"/></bsdf>"),
            "unknown parameter `roughness` of bsdf `diffuse` (accepted: reflectance) at ",
        ),
        ("ref.xml", scene_with("<shape type=\"sphere\"><ref id=\"nope\"/></shape>"), "<ref id=\"nope\">: no object has that id at "),
        ("cycle.xml", scene_with("<include filename=\"loop.xml\"/>"), "include cycle"),
        ("include.xml", scene_with("<include filename=\"gone.xml\"/>"), "included file"),
        (
            "mesh.xml",
            scene_with("<shape type=\"obj\"><string name=\"filename\" value=\"gone.obj\"/></shape>"),
            "mesh file",
        ),
        ("default.xml", scene_with("<shape type=\"sphere\"><float name=\"radius\" value=\"$r\"/></shape>"), "`$r` has no <default>"),
        ("float.xml", scene_with("<shape type=\"sphere\"><float name=\"radius\" value=\"abc\"/></shape>"), "`abc` is not a finite float"),
        (
            "kind.xml",
            scene_with("<shape type=\"sphere\"><string name=\"radius\" value=\"1\"/></shape>"),
            "`radius` of shape `sphere`: expected a float, got string",
        ),
        ("medium.xml", scene_with("<medium type=\"homogeneous\"/>"), "volumetric"),
        ("blackbody.xml", scene_with("<emitter type=\"point\"><spectrum name=\"intensity\" filename=\"x.spd\"/></emitter>"), "spectral data files"),
        ("version.xml", "<scene version=\"0.6.0\"/>".into(), "unsupported scene version"),
        ("attr.xml", scene_with("<shape type=\"sphere\" colour=\"red\"/>"), "unknown attribute `colour`"),
        ("sdf.xml", scene_with("<shape type=\"sdfgrid\"/>"), "unsupported shape type `sdfgrid`"),
    ];
    for (name, text, want) in cases {
        let p = file(name, text);
        let e = load_with(&p, &[]).unwrap_err().to_string();
        assert!(e.contains(want), "{name}: {e}");
        assert_eq!(e.lines().count(), 1, "{name}: {e}");
        // file:line:column
        let at = e.rfind(&p).unwrap_or_else(|| {
            // An included file's error names that file; the cycle names the scene.
            e.rfind(dir.path().to_str().unwrap()).expect(&e)
        });
        let tail = &e[at..];
        let nums: Vec<&str> = tail.rsplitn(3, ':').take(2).collect();
        assert!(
            nums.iter().all(|n| n.trim().parse::<u32>().is_ok()),
            "{name}: no line:column in {e}"
        );
    }
}

/// Arbitrary bytes and mutations of our scenes never panic: each is a scene or an error
/// (2000 fixed-seed cases; the mesh files stay in place, so mutated scenes reach the
/// translation).
#[test]
fn mutated_and_random_scenes_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let meshes = dir.path().join("meshes");
    std::fs::create_dir(&meshes).unwrap();
    for m in ["quad.obj", "tetra.ply"] {
        std::fs::copy(scene_path("meshes").join(m), meshes.join(m)).unwrap();
    }
    std::fs::copy(
        scene_path("fragments_camera.xml"),
        dir.path().join("fragments_camera.xml"),
    )
    .unwrap();
    // shapes.xml without its sphere (65k triangles), to keep the test fast.
    let read = |n: &str| std::fs::read_to_string(scene_path(n)).unwrap();
    let shapes = read("shapes.xml");
    let sphere = shapes.find("<shape type=\"sphere\">").unwrap();
    let end = sphere + shapes[sphere..].find("</shape>").unwrap() + "</shape>".len();
    let sources: Vec<Vec<u8>> = vec![
        format!("{}{}", &shapes[..sphere], &shapes[end..]).into_bytes(),
        read("twin.xml").into_bytes(),
        read("camera.xml")
            .replace("type=\"sphere\"", "type=\"rectangle\"")
            .into_bytes(),
    ];
    let mut rng = crate::test_rng::Rng::new(35);
    let mut below = |n: usize| (rng.next_u64() % n.max(1) as u64) as usize;
    let p = dir.path().join("m.xml");
    let spec = p.display().to_string();
    let alphabet = b"<>/=\"' $:,.-0123456789abcdefxyz\n";
    for case in 0..2000 {
        let src = &sources[case % 3];
        let bytes: Vec<u8> = match case % 4 {
            0 => (0..below(200)).map(|_| below(256) as u8).collect(),
            1 => {
                let mut b = src.clone();
                for _ in 0..1 + below(6) {
                    let i = below(b.len());
                    b[i] = alphabet[below(alphabet.len())];
                }
                b
            }
            2 => {
                let mut b = src.clone();
                let (i, n) = (below(b.len()), below(40));
                b.drain(i..(i + n).min(b.len()));
                b
            }
            _ => {
                let mut b = src.clone();
                let (i, j) = (below(b.len()), below(b.len()));
                let piece: Vec<u8> = b[i.min(j)..i.max(j)].to_vec();
                let at = below(b.len());
                b.splice(at..at, piece.into_iter().take(300));
                b
            }
        };
        std::fs::write(&p, &bytes).unwrap();
        if let Ok(s) = load_with(&spec, &[]) {
            assert_eq!(s.triangles.len(), s.tri_material.len());
        }
    }
}
