//! BOP files written exactly as the BOP toolkit writes them (`bop_toolkit_lib/inout.py`):
//! `save_json` puts one top-level key per line (`  "KEY": VALUE`, keys in numeric order), each
//! value is `json.dumps(v, sort_keys=True)` (", " and ": " separators), floats as Python's
//! `repr` (shortest round-trip digits, `1.0`, `1e-05`), and no newline after the closing brace.

use std::fmt::Write as _;

/// Python `repr(float)` of an f64 (finite values; NaN and infinities as Python's json writes
/// them: `NaN`, `Infinity`, `-Infinity`).
pub fn py_float(x: f64) -> String {
    if x.is_nan() {
        return "NaN".into();
    }
    if x.is_infinite() {
        return if x > 0.0 {
            "Infinity".into()
        } else {
            "-Infinity".into()
        };
    }
    // Rust's `{:e}` gives the shortest round-trip digits: "-1.2345e-5", "0e0".
    let e = format!("{x:e}");
    let (mant, exp) = e.split_once('e').unwrap_or((e.as_str(), "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    let (neg, mant) = match mant.strip_prefix('-') {
        Some(m) => (true, m),
        None => (false, mant),
    };
    let digits: String = mant.chars().filter(|c| *c != '.').collect();
    let nd = digits.len() as i32;
    // x = 0.DIGITS x 10^decpt
    let decpt = exp + 1;
    let mut out = String::new();
    if neg {
        out.push('-');
    }
    if digits == "0" {
        out.push_str("0.0");
        return out;
    }
    if decpt <= -4 || decpt > 16 {
        out.push_str(&digits[..1]);
        if nd > 1 {
            out.push('.');
            out.push_str(&digits[1..]);
        }
        let e = decpt - 1;
        let _ = write!(out, "e{}{:02}", if e < 0 { '-' } else { '+' }, e.abs());
    } else if decpt <= 0 {
        out.push_str("0.");
        for _ in 0..(-decpt) {
            out.push('0');
        }
        out.push_str(&digits);
    } else if decpt >= nd {
        out.push_str(&digits);
        for _ in 0..(decpt - nd) {
            out.push('0');
        }
        out.push_str(".0");
    } else {
        out.push_str(&digits[..decpt as usize]);
        out.push('.');
        out.push_str(&digits[decpt as usize..]);
    }
    out
}

/// `[a, b, c]` of floats, Python style.
pub fn py_float_list(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|&x| py_float(x)).collect();
    format!("[{}]", parts.join(", "))
}

/// `[a, b, c]` of integers.
pub fn py_int_list(v: &[i64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| x.to_string()).collect();
    format!("[{}]", parts.join(", "))
}

/// `save_json` of a dict with integer keys (sorted numerically) and pre-rendered values.
pub fn save_json_text(entries: &[(u64, String)]) -> String {
    let mut sorted: Vec<&(u64, String)> = entries.iter().collect();
    sorted.sort_by_key(|e| e.0);
    let mut s = String::from("{\n");
    for (i, (k, v)) in sorted.iter().enumerate() {
        let _ = write!(s, "  \"{k}\": {v}");
        if i + 1 != sorted.len() {
            s.push(',');
        }
        s.push('\n');
    }
    s.push('}');
    s
}

/// One ground-truth instance of `scene_gt.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct GtPose {
    /// BOP object id.
    pub obj_id: u32,
    /// `cam_R_m2c`, row-major.
    pub r: [f64; 9],
    /// `cam_t_m2c`, mm.
    pub t: [f64; 3],
}

/// One instance of `scene_gt_info.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct GtInfo {
    /// Box of the full silhouette [x, y, w, h] (w = max - min, may extend past the image).
    pub bbox_obj: [i64; 4],
    /// Box of the visible pixels [x, y, w, h]; [-1, -1, -1, -1] when none.
    pub bbox_visib: [i64; 4],
    /// Silhouette pixels, on the 3x canvas.
    pub px_count_all: u64,
    /// Silhouette pixels inside the image (all of them have valid depth here).
    pub px_count_valid: u64,
    /// Visible pixels.
    pub px_count_visib: u64,
    /// px_count_visib / px_count_all (0 when px_count_all is 0).
    pub visib_fract: f64,
}

/// `json.dumps` of one image's `scene_gt` list.
pub fn scene_gt_value(gts: &[GtPose]) -> String {
    let parts: Vec<String> = gts
        .iter()
        .map(|g| {
            format!(
                "{{\"cam_R_m2c\": {}, \"cam_t_m2c\": {}, \"obj_id\": {}}}",
                py_float_list(&g.r),
                py_float_list(&g.t),
                g.obj_id
            )
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

/// `json.dumps` of one image's `scene_gt_info` list.
pub fn scene_gt_info_value(infos: &[GtInfo]) -> String {
    let parts: Vec<String> = infos
        .iter()
        .map(|g| {
            format!(
                "{{\"bbox_obj\": {}, \"bbox_visib\": {}, \"px_count_all\": {}, \"px_count_valid\": {}, \"px_count_visib\": {}, \"visib_fract\": {}}}",
                py_int_list(&g.bbox_obj),
                py_int_list(&g.bbox_visib),
                g.px_count_all,
                g.px_count_valid,
                g.px_count_visib,
                py_float(g.visib_fract)
            )
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

/// `json.dumps` of one image's `scene_camera` entry.
pub fn scene_camera_value(cam_k: &[f64; 9], depth_scale: f64) -> String {
    format!(
        "{{\"cam_K\": {}, \"depth_scale\": {}}}",
        py_float_list(cam_k),
        py_float(depth_scale)
    )
}

/// BOP's `misc.calc_2d_bbox` of pixel coordinates: [min_x, min_y, max_x - min_x, max_y - min_y],
/// or [-1, -1, -1, -1] for no pixels.
pub fn calc_2d_bbox(min: (i64, i64), max: (i64, i64), any: bool) -> [i64; 4] {
    if any {
        [min.0, min.1, max.0 - min.0, max.1 - min.1]
    } else {
        [-1, -1, -1, -1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_print_like_python_repr() {
        let cases = [
            (1.0, "1.0"),
            (0.0, "0.0"),
            (-0.0, "-0.0"),
            (572.4114, "572.4114"),
            (0.1, "0.1"),
            (1e-5, "1e-05"),
            (1.5e-5, "1.5e-05"),
            (0.0001, "0.0001"),
            (123456.0, "123456.0"),
            (1e16, "1e+16"),
            (1234567890123456.0, "1234567890123456.0"),
            (-0.9004010695187166, "-0.9004010695187166"),
            (2.5e-300, "2.5e-300"),
            (1e22, "1e+22"),
        ];
        for (x, want) in cases {
            assert_eq!(py_float(x), want, "{x}");
        }
    }

    #[test]
    fn save_json_matches_the_toolkit_layout() {
        let text = save_json_text(&[
            (
                10,
                scene_camera_value(&[1.0, 0.0, 2.5, 0.0, 1.0, 2.0, 0.0, 0.0, 1.0], 1.0),
            ),
            (2, "[]".into()),
        ]);
        assert_eq!(
            text,
            "{\n  \"2\": [],\n  \"10\": {\"cam_K\": [1.0, 0.0, 2.5, 0.0, 1.0, 2.0, 0.0, 0.0, 1.0], \"depth_scale\": 1.0}\n}"
        );
        let gt = scene_gt_value(&[GtPose {
            obj_id: 5,
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            t: [0.5, -2.0, 1000.0],
        }]);
        assert_eq!(
            gt,
            "[{\"cam_R_m2c\": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], \"cam_t_m2c\": [0.5, -2.0, 1000.0], \"obj_id\": 5}]"
        );
    }
}
