//! Min-of-N timing of the LM refinement alone (`refine_pose`, N points, exact data perturbed
//! start), to see the per-point cost of one normal-equations pass.
use sccn_core::pnp::{CameraIntrinsics, Pose, refine_pose};
use std::time::Instant;

fn main() -> Result<(), sccn_core::pnp::PnpError> {
    let k = CameraIntrinsics {
        fx: 572.4,
        fy: 573.6,
        cx: 325.3,
        cy: 242.0,
    };
    for &n in &[50usize, 200, 1000] {
        let mut model = Vec::new();
        let mut image = Vec::new();
        let mut s = 12345u64;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..n {
            let x = [rnd() * 80.0, rnd() * 80.0, rnd() * 80.0];
            let z = x[2] + 800.0;
            image.push([
                k.fx * x[0] / z + k.cx + rnd(),
                k.fy * x[1] / z + k.cy + rnd(),
            ]);
            model.push(x);
        }
        let start = Pose {
            rotation: [[1.0, 0.002, 0.0], [-0.002, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation_mm: [1.0, -1.0, 810.0],
        };
        let mut its = 0;
        let mut best = [f64::INFINITY; 2];
        for _ in 0..2000 {
            for steps in 0..2u32 {
                let t0 = Instant::now();
                let r = refine_pose(&model, &image, &k, &start, 3.0, steps)?;
                best[steps as usize] = best[steps as usize].min(t0.elapsed().as_secs_f64() * 1e9);
                its += r.inliers;
            }
        }
        println!(
            "N {n}: 0 steps (cost + final count) {:.0} ns, 1 step {:.0} ns: normal-equations pass {:.1} ns/point ({its})",
            best[0],
            best[1],
            (best[1] - best[0]) / n as f64
        );
    }
    Ok(())
}
