//! `sccn_objects.json`: the colour-code settings of each object (INTERFACES.md, SPEC 6).

use serde_json::{Map, Value, json};

use crate::dataset::{ModelInfo, object_name};
use crate::scene::SceneObject;

/// The colour-code settings chosen for one object.
#[derive(Clone, Debug, PartialEq)]
pub struct ColorCodeChoice {
    /// "standard", "anisotropic" or "symmetric_anisotropic".
    pub mode: &'static str,
    /// Model -> symmetry frame rotation, row-major.
    pub r_sym: [f64; 9],
    /// Mirror-symmetry axes of the symmetry frame ("x", "y", "z").
    pub sym_axes: Vec<&'static str>,
    /// Box minimum in the symmetry frame, mm.
    pub box_min: [f64; 3],
    /// Box size in the symmetry frame, mm.
    pub box_size: [f64; 3],
    /// RMS distance of the mirrored mesh to itself, mm (None: not fitted).
    pub mirror_rms_mm: Option<f64>,
    /// Largest such distance, mm (None: not fitted).
    pub mirror_max_mm: Option<f64>,
}

/// Mirror tolerance (mm) of SPEC 6: an object is mirror-symmetric when the RMS distance of its
/// mirrored vertices to the mesh is at most this and 95 % of them are within twice this
/// (`sccn_core::colorcode::symmetry::is_mirror_symmetric`).
pub const MIRROR_TOLERANCE_MM: f32 = 2.5;

/// f32 -> f64 through its shortest decimal form (so 0.1f32 is written as 0.1 in json).
fn short(x: f32) -> f64 {
    format!("{x}").parse().unwrap_or(f64::from(x))
}

/// The settings of an object (SPEC 6): fit the best mirror plane to the mesh vertices with the
/// core; symmetric (`symmetric_anisotropic`, one axis in the fitted frame, box widened to be
/// symmetric about the fitted plane) when the mirrored mesh lies on itself within
/// [`MIRROR_TOLERANCE_MM`], else asymmetric `anisotropic` in the model frame (identity). The box
/// is the vertex bounding box in the chosen frame. A failed fit (degenerate mesh) falls back to
/// asymmetric with null mirror numbers.
pub fn choose_colorcode(info: &ModelInfo, obj: &SceneObject) -> ColorCodeChoice {
    use sccn_core::colorcode::symmetry::{
        MirrorFitParams, fit_mirror_symmetry_with_scratch, is_mirror_symmetric,
    };
    use sccn_core::colorcode::{ColorCodeMode, ColorCodeSpec, IDENTITY};
    let points = &obj.mesh.positions;
    // The scratch (a copy of the vertices sorted by x) speeds up the nearest-vertex search; the
    // core guarantees the same fit, bit for bit, as `fit_mirror_symmetry`.
    let mut scratch = vec![[0.0f32; 3]; points.len()];
    let fit =
        fit_mirror_symmetry_with_scratch(points, &MirrorFitParams::default(), &mut scratch).ok();
    let symmetric = fit
        .as_ref()
        .filter(|f| is_mirror_symmetric(f, MIRROR_TOLERANCE_MM));
    let spec = match symmetric {
        Some(f) => {
            let mut axes = [false; 3];
            axes[f.axis] = true;
            ColorCodeSpec::from_model_points(
                ColorCodeMode::SymmetricAnisotropic,
                f.r_sym,
                axes,
                points,
            )
            .map(|s| s.with_mirror_plane(f.axis, f.plane_mm))
        }
        None => ColorCodeSpec::from_model_points(
            ColorCodeMode::Anisotropic,
            IDENTITY,
            [false; 3],
            points,
        ),
    };
    let fallback = ColorCodeChoice {
        mode: "anisotropic",
        r_sym: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        sym_axes: Vec::new(),
        box_min: info.min,
        box_size: info.size,
        mirror_rms_mm: fit.map(|f| short(f.rms_mm)),
        mirror_max_mm: fit.map(|f| short(f.max_mm)),
    };
    let Ok(spec) = spec else {
        return fallback;
    };
    let names = ["x", "y", "z"];
    ColorCodeChoice {
        mode: spec.mode.name(),
        r_sym: {
            let mut r = [0.0; 9];
            for i in 0..3 {
                for j in 0..3 {
                    r[3 * i + j] = short(spec.r_sym[i][j]);
                }
            }
            r
        },
        sym_axes: (0..3)
            .filter(|&i| spec.effective_sym_axes()[i])
            .map(|i| names[i])
            .collect(),
        box_min: spec.box_min.map(short),
        box_size: spec.box_size.map(short),
        ..fallback
    }
}

/// The text of `sccn_objects.json` for the rendered objects.
pub fn sccn_objects_json(
    infos: &[ModelInfo],
    objects: &[SceneObject],
    contour_threshold: u32,
) -> String {
    use rayon::prelude::*;
    // One mirror fit per object, in parallel (tens of ms per LM-O mesh), results in order.
    let choices: Vec<Option<(&SceneObject, &ModelInfo, ColorCodeChoice)>> = objects
        .par_iter()
        .map(|o| {
            let info = infos.iter().find(|i| i.obj_id == o.obj_id)?;
            Some((o, info, choose_colorcode(info, o)))
        })
        .collect();
    let mut objs = Map::new();
    for (o, info, c) in choices.into_iter().flatten() {
        objs.insert(
            o.obj_id.to_string(),
            json!({
                "name": object_name(o.obj_id),
                "diameter": info.diameter,
                "mode": c.mode,
                "r_sym": c.r_sym.to_vec(),
                "sym_axes": c.sym_axes,
                "box_min": c.box_min.to_vec(),
                "box_size": c.box_size.to_vec(),
                "mirror_rms_mm": c.mirror_rms_mm,
                "mirror_max_mm": c.mirror_max_mm,
            }),
        );
    }
    let v = json!({
        "contour_threshold": contour_threshold,
        "objects": Value::Object(objs),
    });
    serde_json::to_string_pretty(&v).unwrap_or_default()
}
