//! Mirror-symmetry fit (SPEC 6, core::colorcode::symmetry) on the LM-O meshes in the shared data.
//!
//! Reads `$SCCN_SHARED/data/lmo/models/obj_*.ply` (default `SCCN_SHARED` = `../shared` next to the
//! repository root), as CI lays it out; the test fails when the meshes are not there.
#![allow(clippy::expect_used)]

use std::path::PathBuf;

use sccn_core::colorcode::symmetry::{
    MirrorFit, MirrorFitParams, fit_mirror_symmetry, fit_mirror_symmetry_with_scratch,
    is_mirror_symmetric,
};
use sccn_core::colorcode::{ColorCodeMode, ColorCodeSpec};

fn shared_dir() -> PathBuf {
    match std::env::var_os("SCCN_SHARED") {
        Some(p) => PathBuf::from(p),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"),
    }
}

/// Vertices (x, y, z, mm) of an ASCII PLY: `element vertex N`, properties x y z first.
fn read_ply_vertices(path: &std::path::Path) -> Result<Vec<[f32; 3]>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    let mut n = None;
    let mut props = Vec::new();
    let mut in_vertex = false;
    for line in lines.by_ref() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", f, ..] if *f != "ascii" => return Err(format!("{f} PLY not supported")),
            ["element", "vertex", c] => {
                n = Some(c.parse::<usize>().map_err(|e| e.to_string())?);
                in_vertex = true;
            }
            ["element", ..] => in_vertex = false,
            ["property", _, name] if in_vertex => props.push(name.to_string()),
            ["end_header"] => break,
            _ => {}
        }
    }
    let n = n.ok_or("no vertex element")?;
    if props.len() < 3 || props[..3] != ["x", "y", "z"] {
        return Err(format!(
            "vertex properties {props:?} do not start with x y z"
        ));
    }
    let mut v = Vec::with_capacity(n);
    for line in lines.take(n) {
        let mut it = line.split_whitespace().map(|s| s.parse::<f32>());
        let mut p = [0f32; 3];
        for c in &mut p {
            *c = it
                .next()
                .ok_or("short vertex line")?
                .map_err(|e| e.to_string())?;
        }
        v.push(p);
    }
    if v.len() != n {
        return Err(format!("{} of {n} vertices", v.len()));
    }
    Ok(v)
}

/// RMS distance of a vertex to its nearest other vertex (on 400 evenly spread vertices): the
/// floor below which no vertex-to-vertex mirror residual can go.
fn vertex_spacing(pts: &[[f32; 3]]) -> f64 {
    let q = 400.min(pts.len());
    let mut sum = 0f64;
    for k in 0..q {
        let p = pts[k * pts.len() / q];
        let mut best = f32::INFINITY;
        for o in pts {
            let e = (0..3).map(|i| (o[i] - p[i]) * (o[i] - p[i])).sum::<f32>();
            if e > 0.0 && e < best {
                best = e;
            }
        }
        sum += f64::from(best);
    }
    (sum / q as f64).sqrt()
}

#[test]
fn lmo_mirror_symmetry() {
    let dir = shared_dir().join("data/lmo/models");
    assert!(
        dir.is_dir(),
        "the LM-O meshes are missing under {} (set SCCN_SHARED)",
        dir.display()
    );
    // The documented expectation, as the data gave it (default MirrorFitParams, tol 2 mm):
    // (id, name, mirror normal's main model axis (None: not symmetric), fitted RMS mm).
    // The decisions match the paper's list (ape and cat asymmetric, the others symmetric about
    // the paper's axes); holepuncher needs its plane 2.6 mm off the box mid.
    let objects: [(u32, &str, Option<usize>, f32); 8] = [
        (1, "ape", None, 2.90),
        (5, "can", Some(0), 1.11),
        (6, "cat", None, 2.96),
        (8, "driller", Some(1), 1.13),
        (9, "duck", Some(1), 0.80),
        (10, "eggbox", Some(0), 0.96),
        (11, "glue", Some(0), 0.95),
        (12, "holepuncher", Some(1), 1.41),
    ];
    println!(
        "obj name             N frame axis tilt_deg plane_mm box_mid rms_mm p95_mm max_mm spacing sym(2mm)"
    );
    let mut fits: Vec<(u32, MirrorFit)> = Vec::new();
    for (id, name, axis, rms) in objects {
        let path = dir.join(format!("obj_{id:06}.ply"));
        let pts = read_ply_vertices(&path).expect("PLY");
        let mut scratch = vec![[0f32; 3]; pts.len()];
        let fit = fit_mirror_symmetry_with_scratch(&pts, &MirrorFitParams::default(), &mut scratch)
            .expect("fit");
        if id == 1 {
            // The brute-force search gives the same bits (checked on the smallest mesh).
            let brute = fit_mirror_symmetry(&pts, &MirrorFitParams::default()).expect("fit");
            assert_eq!(brute, fit);
        }
        // Tilt of the fitted normal from the nearest model axis (the paper's R_correct rotates
        // by a few degrees at most).
        let tilt = {
            let n = fit.r_sym[fit.axis];
            let m = n[0].abs().max(n[1].abs()).max(n[2].abs()).min(1.0);
            f64::from(m).acos().to_degrees()
        };
        println!(
            "{id:>3} {name:<12} {:>6} {:>5} {:>4} {tilt:>8.2} {:>8.2} {:>7.2} {:>6.3} {:>6.3} {:>6.3} {:>7.3} {}",
            pts.len(),
            if fit.from_principal_axes {
                "pca"
            } else {
                "model"
            },
            ["x", "y", "z"][fit.axis],
            fit.plane_mm,
            fit.box_mid_mm,
            fit.rms_mm,
            fit.p95_mm,
            fit.max_mm,
            vertex_spacing(&pts),
            is_mirror_symmetric(&fit, 2.0)
        );
        // The fitted frame gives a valid symmetric colour code whose round trip holds on the mesh.
        let mut sym = [false; 3];
        sym[fit.axis] = true;
        let spec = ColorCodeSpec::from_model_points(
            ColorCodeMode::SymmetricAnisotropic,
            fit.r_sym,
            sym,
            &pts,
        )
        .expect("spec")
        .with_mirror_plane(fit.axis, fit.plane_mm);
        for p in pts.iter().step_by(97) {
            let c = spec.encode(*p);
            let back = spec.decode(c.code, c.sign);
            for k in 0..3 {
                assert!((back[k] - p[k]).abs() < 1e-3, "{name}: {back:?} vs {p:?}");
                assert!((-1e-5..=1.0 + 1e-5).contains(&c.code[k]));
            }
        }
        assert_eq!(
            is_mirror_symmetric(&fit, 2.0),
            axis.is_some(),
            "{name}: {fit:?}"
        );
        assert!(
            (fit.rms_mm - rms).abs() <= 0.25 * rms,
            "{name}: rms {} vs {rms}",
            fit.rms_mm
        );
        if let Some(a) = axis {
            // The normal (a row of r_sym, model coordinates) points along model axis `a`.
            let n = fit.r_sym[fit.axis];
            let main = (0..3).fold(0, |m, k| if n[k].abs() > n[m].abs() { k } else { m });
            assert_eq!(main, a, "{name}: normal {n:?}");
            assert!(
                n[a].abs() > 0.99,
                "{name}: normal {n:?} tilted more than 8 degrees"
            );
        }
        fits.push((id, fit));
    }
    assert_eq!(fits.len(), 8);
}
