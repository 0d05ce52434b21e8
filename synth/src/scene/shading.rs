//! Shading of visible surface points: per-item materials, Blinn-Phong under one light (free
//! layout) or several lights with the main light's shadow (table layout).

use crate::raster::RenderItem;
use crate::rng::Rng;
use crate::table::ShadowMap;

#[derive(Clone, Copy, Debug)]
pub(super) struct Material {
    tint: [f32; 3],
    ambient: f32,
    diffuse: f32,
    pub(super) specular: f32,
    /// Specular exponent = 2^shininess_log2.
    shininess_log2: u32,
}

pub(super) fn sample_material(rng: &mut Rng, distractor: bool) -> Material {
    let tint = if distractor {
        // Distractors may take any colour (untextured ones would otherwise all be grey).
        let base = rng.range_f32(0.5, 1.2);
        [
            base * rng.range_f32(0.3, 1.2),
            base * rng.range_f32(0.3, 1.2),
            base * rng.range_f32(0.3, 1.2),
        ]
    } else {
        let b = rng.range_f32(0.85, 1.15);
        [
            b * rng.range_f32(0.95, 1.05),
            b * rng.range_f32(0.95, 1.05),
            b * rng.range_f32(0.95, 1.05),
        ]
    };
    Material {
        tint,
        ambient: rng.range_f32(0.25, 0.6),
        diffuse: rng.range_f32(0.4, 0.9),
        specular: rng.range_f32(0.0, 0.4),
        shininess_log2: 2 + rng.below(5) as u32,
    }
}

#[inline]
fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(super) fn normalize_f32(a: [f32; 3]) -> [f32; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    if n > 0.0 {
        // One division, three products (three divisions were the costliest part of shading).
        let inv = 1.0 / n;
        [a[0] * inv, a[1] * inv, a[2] * inv]
    } else {
        [0.0, 0.0, -1.0]
    }
}

/// What the shading needs of a visible surface point: albedo (vertex colours times the
/// texture), the unit normal in the camera frame (turned towards the camera on two-sided
/// meshes), the unit direction to the camera and the point itself (camera frame, mm).
struct SurfaceSample {
    albedo: [f32; 3],
    normal: [f32; 3],
    view: [f32; 3],
    point: [f64; 3],
}

#[inline]
fn surface_sample(
    fr: &crate::raster::Fragment,
    it: &RenderItem<'_>,
    cv: &[[f64; 3]],
    r: &[[f32; 3]; 3],
) -> SurfaceSample {
    let mesh = it.mesh;
    let [a, b, c] = fr.face.map(|x| x as usize);
    let [wa, wb, wc] = fr.weights;
    let lerp3 = |p: &[[f32; 3]]| -> [f32; 3] {
        [
            wa * p[a][0] + wb * p[b][0] + wc * p[c][0],
            wa * p[a][1] + wb * p[b][1] + wc * p[c][1],
            wa * p[a][2] + wb * p[b][2] + wc * p[c][2],
        ]
    };
    let mut albedo = lerp3(&mesh.colors);
    if let (Some(tex), false) = (&mesh.texture, mesh.uvs.is_empty()) {
        let uv = [
            wa * mesh.uvs[a][0] + wb * mesh.uvs[b][0] + wc * mesh.uvs[c][0],
            wa * mesh.uvs[a][1] + wb * mesh.uvs[b][1] + wc * mesh.uvs[c][1],
        ];
        let t = tex.sample(uv[0], uv[1]);
        albedo = [albedo[0] * t[0], albedo[1] * t[1], albedo[2] * t[2]];
    }
    let nm = lerp3(&mesh.normals);
    let mut normal = normalize_f32([dot3(r[0], nm), dot3(r[1], nm), dot3(r[2], nm)]);
    let wf = fr.weights_f64;
    let point = [
        wf[0] * cv[a][0] + wf[1] * cv[b][0] + wf[2] * cv[c][0],
        wf[0] * cv[a][1] + wf[1] * cv[b][1] + wf[2] * cv[c][1],
        wf[0] * cv[a][2] + wf[1] * cv[b][2] + wf[2] * cv[c][2],
    ];
    let view = normalize_f32([-point[0] as f32, -point[1] as f32, -point[2] as f32]);
    if !mesh.cull_back_faces && dot3(normal, view) < 0.0 {
        normal = [-normal[0], -normal[1], -normal[2]];
    }
    SurfaceSample {
        albedo,
        normal,
        view,
        point,
    }
}

/// Blinn-Phong specular term of one light (`dir` towards it) at a surface point.
#[inline]
fn specular_term(sp: &SurfaceSample, dir: [f32; 3], m: &Material) -> f32 {
    let half = normalize_f32([
        dir[0] + sp.view[0],
        dir[1] + sp.view[1],
        dir[2] + sp.view[2],
    ]);
    let mut spec = dot3(sp.normal, half).max(0.0);
    for _ in 0..m.shininess_log2 {
        spec *= spec;
    }
    spec
}

/// Shades one visible surface point: ambient + diffuse + Blinn-Phong specular of the material,
/// albedo from the vertex colours (times the texture), written as RGB in [0, 255] (unclamped).
#[allow(clippy::too_many_arguments)]
#[inline]
pub(super) fn shade_pixel(
    fr: &crate::raster::Fragment,
    it: &RenderItem<'_>,
    cv: &[[f64; 3]],
    r: &[[f32; 3]; 3],
    m: &Material,
    light_dir: [f32; 3],
    light_col: [f32; 3],
    out: &mut [f32],
) {
    let sp = surface_sample(fr, it, cv, r);
    let diff = dot3(sp.normal, light_dir).max(0.0);
    let spec = specular_term(&sp, light_dir, m);
    let shade = m.ambient + m.diffuse * diff;
    for (ch, o) in out.iter_mut().enumerate().take(3) {
        *o = 255.0 * light_col[ch] * (sp.albedo[ch] * m.tint[ch] * shade + m.specular * spec);
    }
}

/// How an image is lit.
pub(super) enum Lighting {
    /// One light, camera frame (the free layout).
    Single {
        light_dir: [f32; 3],
        light_col: [f32; 3],
    },
    /// Several lights, an ambient colour and maybe a shadow map (the table layout).
    Table(Box<TableLighting>),
}

/// The table layout's lights in the camera frame.
pub(super) struct TableLighting {
    /// Unit directions towards the lights and their colours; the first is the main light.
    pub(super) lights: Vec<([f32; 3], [f32; 3])>,
    /// Ambient colour.
    pub(super) ambient: [f32; 3],
    /// The main light's shadow map, when it casts shadows.
    pub(super) shadow: Option<ShadowMap>,
}

/// Shades one visible surface point as [`shade_pixel`] does, under several lights, an ambient
/// colour and the main light's shadow.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(super) fn shade_pixel_lights(
    fr: &crate::raster::Fragment,
    it: &RenderItem<'_>,
    cv: &[[f64; 3]],
    r: &[[f32; 3]; 3],
    m: &Material,
    lit: &TableLighting,
    out: &mut [f32],
) {
    let sp = surface_sample(fr, it, cv, r);
    let mut diffuse = [0.0f32; 3];
    let mut specular = [0.0f32; 3];
    for (k, &(dir, col)) in lit.lights.iter().enumerate() {
        let diff = dot3(sp.normal, dir).max(0.0);
        if diff <= 0.0 {
            continue;
        }
        let vis = match (&lit.shadow, k) {
            (Some(map), 0) => map.visibility(sp.point, fr.item as u16),
            _ => 1.0,
        };
        if vis <= 0.0 {
            continue;
        }
        let spec = specular_term(&sp, dir, m);
        for ch in 0..3 {
            diffuse[ch] += vis * diff * col[ch];
            specular[ch] += vis * spec * col[ch];
        }
    }
    for (ch, o) in out.iter_mut().enumerate().take(3) {
        let shade = m.ambient * lit.ambient[ch] + m.diffuse * diffuse[ch];
        *o = 255.0 * (sp.albedo[ch] * m.tint[ch] * shade + m.specular * specular[ch]);
    }
}
