//! The bodies of the shared subcommands and their arguments (dispatched by [`crate::cli`]):
//! `estimate` and `stages` here, `bench` (feature `bench`) and `eval` in their own files.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use sccn_core::estimator::{CropObservation, StageObserver};
use sccn_core::image::PlanarF32View;
use sccn_core::mask::CellGrid;

use crate::backend::BackendProvider;
use crate::bop::{self};
use crate::camera::Camera;
use crate::draw;
use crate::imageio::{self, RgbImage};
use crate::outputs::ensure_parent;
use crate::session::{FrameReport, Session};

#[cfg(feature = "bench")]
mod bench;
mod eval;

#[cfg(feature = "bench")]
pub use bench::{BenchArgs, bench};
pub use eval::{EvalArgs, eval};

/// `estimate` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct EstimateArgs {
    /// Model package directory (holds manifest.json).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Input images (PNG or JPEG, the package's image size).
    #[arg(long, value_name = "FILE", num_args = 1.., required = true)]
    pub image: Vec<PathBuf>,
    /// Camera: BOP camera.json or a file with cam_K (default: LM-O's Kinect intrinsics).
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// Objects to report, BOP ids, comma-separated (default: every object of the package).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub objects: Option<Vec<u32>>,
    /// Write the poses as JSON (one object per image, in an array; `-` for stdout).
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Write the overlay picture (projected model box and axes); with several images, the
    /// image's index is added before the extension.
    #[arg(long, value_name = "OUT.png")]
    pub overlay: Option<PathBuf>,
    /// Threads that run the detections of a frame (colour-code net, sampling, PnP), each with
    /// its own colour-code net: several objects per frame on several cores, the same poses bit
    /// for bit. 1 = all on the frame's thread. Use `--threads 1` with it.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub instance_threads: usize,
    /// Thread placement for latency-bounded runs: CPU pinning, real-time priority, locked
    /// memory (`--pin-cpus`, `--fifo-priority`, `--lock-memory`).
    #[command(flatten)]
    pub placement: crate::realtime::ThreadPlacement,
}

/// `stages` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct StagesArgs {
    /// Model package directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Input image.
    #[arg(long, value_name = "FILE")]
    pub image: PathBuf,
    /// Output directory (created).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Camera (default: LM-O's).
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// Objects to picture (default: all).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub objects: Option<Vec<u32>>,
}

fn camera_or_default(path: Option<&Path>) -> anyhow::Result<Camera> {
    match path {
        Some(p) => Ok(Camera::from_file(p)?),
        None => Ok(Camera::LMO),
    }
}

/// Draws every pose of a report on a copy of the frame.
pub fn overlay<P: BackendProvider>(
    session: &Session<P>,
    rgb: &RgbImage,
    camera: &Camera,
    report: &FrameReport,
) -> RgbImage {
    let mut img = rgb.clone();
    for (i, o) in report.objects.iter().enumerate() {
        let Some(obj) = session.package().object(o.obj_id) else {
            continue;
        };
        for f in &o.failed {
            let [x, y, w, h] = f.box_xywh.map(i64::from);
            draw::draw_rect(&mut img, x, y, x + w, y + h, [128, 128, 128]);
        }
        for p in &o.poses {
            let pose = bop::pose_from_rt(&p.r, p.t);
            let colour = draw::object_colour(i);
            draw::draw_pose(
                &mut img,
                camera,
                &pose,
                obj.model_box_min,
                obj.model_box_size,
                colour,
            );
        }
    }
    img
}

fn indexed_path(path: &Path, index: usize, count: usize) -> PathBuf {
    if count <= 1 {
        return path.to_path_buf();
    }
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("out");
    let ext = path.extension().and_then(|s| s.to_str()).unwrap_or("png");
    path.with_file_name(format!("{stem}_{index:03}.{ext}"))
}

fn print_report(report: &FrameReport) {
    say!(
        "{}  ({:.1} ms, {})",
        report.image.as_deref().unwrap_or("frame"),
        report.total_ms,
        report.backend
    );
    for o in &report.objects {
        if !o.present {
            say!("  obj {:>3} {:<12} absent", o.obj_id, o.name);
            continue;
        }
        for p in &o.poses {
            say!(
                "  obj {:>3} {:<12} score {:.3}  inliers {:>4}/{:<4}  t [{:8.1} {:8.1} {:8.1}] mm  rms {:.2} px",
                o.obj_id,
                o.name,
                p.score,
                p.inliers,
                p.points,
                p.t[0],
                p.t[1],
                p.t[2],
                p.rms_px
            );
        }
        for f in &o.failed {
            say!(
                "  obj {:>3} {:<12} detected at {:?}, no pose: {} ({} points)",
                o.obj_id,
                o.name,
                f.box_xywh,
                f.reason,
                f.points
            );
        }
    }
}

/// `estimate`.
pub fn estimate<P>(provider: &P, a: &EstimateArgs) -> anyhow::Result<()>
where
    P: BackendProvider,
    P::Net: Send + 'static,
{
    let camera = camera_or_default(a.camera.as_deref())?;
    let mut session = Session::open(provider, &a.model)?;
    session.start_placed(provider, a.instance_threads, &a.placement)?;
    crate::session::check_objects(session.package(), a.objects.as_deref())?;
    let mut reports = Vec::new();
    for (i, path) in a.image.iter().enumerate() {
        let t0 = Instant::now();
        let rgb = imageio::load_rgb(path)?;
        let load_ms = t0.elapsed().as_secs_f64() * 1e3;
        let mut report = session
            .estimate(&rgb, &camera, a.objects.as_deref())
            .with_context(|| format!("{}", path.display()))?;
        report.image = Some(path.display().to_string());
        report.load_ms = Some(load_ms);
        print_report(&report);
        if let Some(out) = &a.overlay {
            let out = indexed_path(out, i, a.image.len());
            ensure_parent(&out)?;
            overlay(&session, &rgb, &camera, &report).save_png(&out)?;
            say!("  overlay -> {}", out.display());
        }
        reports.push(report);
    }
    if let Some(json) = &a.json {
        let text = serde_json::to_string_pretty(&reports)?;
        if json.as_os_str() == "-" {
            say!("{text}");
        } else {
            ensure_parent(json)?;
            std::fs::write(json, text + "\n")
                .with_context(|| format!("cannot write {}", json.display()))?;
        }
    }
    Ok(())
}

/// Pictures collected by `stages`.
#[derive(Default)]
struct StagePictures {
    probabilities: Option<(Vec<f32>, usize, usize, usize)>,
    grids: Vec<(u32, RgbImage)>,
    crops: Vec<(u32, usize, RgbImage, RgbImage, RgbImage, RgbImage)>,
}

impl StageObserver for StagePictures {
    fn segmentation(&mut self, probabilities: &PlanarF32View<'_>) {
        let (w, h, c) = (
            probabilities.width(),
            probabilities.height(),
            probabilities.channels(),
        );
        let mut v = Vec::with_capacity(w * h * c);
        for ch in 0..c {
            for y in 0..h {
                v.extend_from_slice(probabilities.plane_row(ch, y));
            }
        }
        self.probabilities = Some((v, w, h, c));
    }

    fn mask(&mut self, obj_id: u32, grid: &CellGrid<'_>) {
        // One pixel per cell: grey G_0.5, yellow G_0.7, red G_0.9 seeds, white mask; blue frame
        // = cells inside the box.
        let mut img = RgbImage::new(grid.cols(), grid.rows());
        for r in 0..grid.rows() {
            for c in 0..grid.cols() {
                let rgb = if grid.mask(c, r) {
                    [255, 255, 255]
                } else if grid.high(c, r) {
                    [255, 0, 0]
                } else if grid.mid(c, r) {
                    [200, 200, 0]
                } else if grid.low(c, r) {
                    [110, 110, 110]
                } else if grid.boxed(c, r) {
                    [0, 0, 160]
                } else {
                    [0, 0, 0]
                };
                img.put(c as i64, r as i64, rgb);
            }
        }
        self.grids
            .push((obj_id, draw::upscale(&img, grid.cell_image_px())));
    }

    fn crop(&mut self, c: &CropObservation<'_>) {
        let s = c.cc_input.width();
        let n = s * s;
        let plane = |v: &PlanarF32View<'_>, ch: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(n);
            for y in 0..v.height() {
                out.extend_from_slice(v.plane_row(ch, y));
            }
            out
        };
        // Crop RGB back from [-1, 1].
        let mut rgb = Vec::with_capacity(3 * n);
        for ch in 0..3 {
            rgb.extend(plane(&c.cc_input, ch));
        }
        let crop = draw::planes_picture(&rgb, s, s, -1.0, 1.0);
        let mut code = Vec::with_capacity(3 * n);
        let mut sym = Vec::with_capacity(3 * n);
        for ch in 0..3 {
            code.extend(plane(&c.cc_output, ch));
            sym.extend(plane(&c.cc_output, 3 + ch));
        }
        let code_img = draw::planes_picture(&code, s, s, 0.0, 1.0);
        let sym_img = draw::planes_picture(&sym, s, s, -1.0, 1.0);
        let mut pts = crop.clone();
        for p in c.points_crop_px {
            draw::draw_dot(&mut pts, *p, 0, [255, 0, 255]);
        }
        self.crops
            .push((c.obj_id, c.instance, crop, code_img, sym_img, pts));
    }
}

/// `stages`.
pub fn stages<P: BackendProvider>(provider: &P, a: &StagesArgs) -> anyhow::Result<()> {
    let camera = camera_or_default(a.camera.as_deref())?;
    let mut session = Session::open(provider, &a.model)?;
    crate::session::check_objects(session.package(), a.objects.as_deref())?;
    let rgb = imageio::load_rgb(&a.image)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let mut pics = StagePictures::default();
    let start = Instant::now();
    let result = session.run_frame_observed(&rgb, &camera, a.objects.as_deref(), &mut pics)?;
    let report = session.report(
        &result,
        a.objects.as_deref(),
        start.elapsed().as_secs_f64() * 1e3,
    );
    let mut written = Vec::new();
    let mut save = |name: String, img: &RgbImage| -> anyhow::Result<()> {
        let p = a.out.join(name);
        img.save_png(&p)?;
        written.push(p);
        Ok(())
    };
    save(
        "01_contours.png".into(),
        &draw::binary_picture(session.last_contours(), rgb.width, rgb.height),
    )?;
    if let Some((probs, w, h, c)) = &pics.probabilities {
        for o in &session.package().objects {
            if a.objects
                .as_ref()
                .is_some_and(|ids| !ids.contains(&o.obj_id))
            {
                continue;
            }
            if o.class_index < *c {
                let plane = &probs[o.class_index * w * h..(o.class_index + 1) * w * h];
                save(
                    format!("02_probability_obj{:02}.png", o.obj_id),
                    &draw::heat_picture(plane, *w, *h),
                )?;
            }
        }
    }
    for (obj, img) in &pics.grids {
        save(format!("03_cells_obj{obj:02}.png"), img)?;
    }
    for (obj, inst, crop, code, sym, pts) in &pics.crops {
        save(format!("04_crop_obj{obj:02}_{inst}.png"), crop)?;
        save(format!("05_colorcode_obj{obj:02}_{inst}.png"), code)?;
        save(format!("06_symmetry_obj{obj:02}_{inst}.png"), sym)?;
        save(format!("07_points_obj{obj:02}_{inst}.png"), pts)?;
    }
    let mut ov = overlay(&session, &rgb, &camera, &report);
    for d in &result.detections {
        let b = d.bbox;
        draw::draw_rect(
            &mut ov,
            i64::from(b.x0),
            i64::from(b.y0),
            i64::from(b.x1),
            i64::from(b.y1),
            [0, 160, 255],
        );
    }
    save("08_overlay.png".into(), &ov)?;
    print_report(&report);
    for p in &written {
        say!("  -> {}", p.display());
    }
    Ok(())
}
