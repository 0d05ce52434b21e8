//! Reader of the PnP reference case file (`shared/reference/pnp/cases/pnp_cases.bin`, format in
//! that directory's README) and the helpers the PnP bench binary and criterion bench share.
//!
//! The file stores metres; the core works in millimetres, so model points and translations are
//! scaled by 1000 on reading (and back by the bench binary when it writes the results CSV).

use std::fs;
use std::io;
use std::path::Path;

use sccn_core::pnp::CameraIntrinsics;

/// One case of the file.
#[derive(Clone, Debug)]
pub struct PnpCase {
    /// Case id (`((iN*3 + iσ)*4 + iRatio)*20 + k`).
    pub case_id: u32,
    /// Number of outliers.
    pub n_out: u32,
    /// Image noise σ (px).
    pub sigma: f32,
    /// Outlier ratio.
    pub ratio: f32,
    /// Ground-truth rotation, row-major, object -> camera.
    pub r_gt: [[f64; 3]; 3],
    /// Ground-truth translation (mm).
    pub t_gt_mm: [f64; 3],
    /// Box edge lengths (mm).
    pub extents_mm: [f64; 3],
    /// Object points (mm).
    pub model_mm: Vec<[f64; 3]>,
    /// Image points (px).
    pub image_px: Vec<[f64; 2]>,
    /// Ground-truth inlier flags.
    pub inlier: Vec<bool>,
}

impl PnpCase {
    /// Number of correspondences.
    pub fn n(&self) -> usize {
        self.model_mm.len()
    }

    /// Box diagonal (mm): the object's diameter.
    pub fn diameter_mm(&self) -> f64 {
        let e = self.extents_mm;
        (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
    }

    /// ADD over the 8 box corners (mm), as the reference scorer computes it.
    pub fn add_corners_mm(&self, r: &[[f64; 3]; 3], t_mm: &[f64; 3]) -> f64 {
        let h = [
            self.extents_mm[0] / 2.0,
            self.extents_mm[1] / 2.0,
            self.extents_mm[2] / 2.0,
        ];
        let mut sum = 0.0;
        for c in 0..8 {
            let x = [
                if c & 1 == 0 { -h[0] } else { h[0] },
                if c & 2 == 0 { -h[1] } else { h[1] },
                if c & 4 == 0 { -h[2] } else { h[2] },
            ];
            let mut d2 = 0.0;
            for i in 0..3 {
                let mut e = t_mm[i] - self.t_gt_mm[i];
                for (j, xj) in x.iter().enumerate() {
                    e += (r[i][j] - self.r_gt[i][j]) * xj;
                }
                d2 += e * e;
            }
            sum += d2.sqrt();
        }
        sum / 8.0
    }
}

/// The whole file.
#[derive(Clone, Debug)]
pub struct PnpCaseFile {
    /// Camera intrinsics (px).
    pub camera: CameraIntrinsics,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// The cases, in file order.
    pub cases: Vec<PnpCase>,
}

struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> io::Result<&[u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.b.len());
        match end {
            Some(e) => {
                let s = &self.b[self.pos..e];
                self.pos = e;
                Ok(s)
            }
            None => Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "case file truncated",
            )),
        }
    }
    fn u32(&mut self) -> io::Result<u32> {
        let s = self.take(4)?;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn f32(&mut self) -> io::Result<f32> {
        Ok(f32::from_bits(self.u32()?))
    }
    fn f64(&mut self) -> io::Result<f64> {
        let s = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(f64::from_le_bytes(a))
    }
}

/// Reads `pnp_cases.bin`.
pub fn read_cases(path: &Path) -> io::Result<PnpCaseFile> {
    let bytes = fs::read(path)?;
    let mut r = Reader { b: &bytes, pos: 0 };
    if r.take(8)? != b"PNPCASE1" {
        return Err(io::Error::new(io::ErrorKind::InvalidData, "bad magic"));
    }
    let version = r.u32()?;
    if version != 1 {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("unsupported version {version}"),
        ));
    }
    let num = r.u32()?;
    let camera = CameraIntrinsics::new(r.f64()?, r.f64()?, r.f64()?, r.f64()?);
    let width = r.u32()?;
    let height = r.u32()?;
    let mut cases = Vec::with_capacity(num as usize);
    for _ in 0..num {
        let case_id = r.u32()?;
        let n = r.u32()? as usize;
        let n_out = r.u32()?;
        let sigma = r.f32()?;
        let ratio = r.f32()?;
        let mut r_gt = [[0.0; 3]; 3];
        for row in r_gt.iter_mut() {
            for v in row.iter_mut() {
                *v = r.f64()?;
            }
        }
        let t_gt_mm = [r.f64()? * 1000.0, r.f64()? * 1000.0, r.f64()? * 1000.0];
        let extents_mm = [r.f64()? * 1000.0, r.f64()? * 1000.0, r.f64()? * 1000.0];
        for _ in 0..4 {
            r.f32()?;
        }
        let mut model_mm = Vec::with_capacity(n);
        for _ in 0..n {
            model_mm.push([
                r.f32()? as f64 * 1000.0,
                r.f32()? as f64 * 1000.0,
                r.f32()? as f64 * 1000.0,
            ]);
        }
        let mut image_px = Vec::with_capacity(n);
        for _ in 0..n {
            image_px.push([r.f32()? as f64, r.f32()? as f64]);
        }
        let inlier = r.take(n)?.iter().map(|&b| b != 0).collect();
        cases.push(PnpCase {
            case_id,
            n_out,
            sigma,
            ratio,
            r_gt,
            t_gt_mm,
            extents_mm,
            model_mm,
            image_px,
            inlier,
        });
    }
    Ok(PnpCaseFile {
        camera,
        width,
        height,
        cases,
    })
}

/// CPU time of the calling thread (ns), `CLOCK_THREAD_CPUTIME_ID`.
#[allow(unsafe_code)]
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; clock_gettime only writes into it.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
