//! The fuzz target on the renderer's OBJ + MTL reader (`sccn_synth::mesh::Mesh::load`): the
//! bytes before the first 0 byte are the OBJ, those after it the MTL it may name (`m.mtl`;
//! a 2 x 2 texture `t.png` lies beside them). Shared by the libFuzzer binary and the corpus
//! replay test (`synth/tests/fuzz_corpus.rs`).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::PathBuf;

/// A directory of this process and thread with the texture in it, made once per thread.
fn work_dir() -> PathBuf {
    thread_local! {
        static DIR: PathBuf = {
            let d = std::env::temp_dir().join(format!(
                "sccn-fuzz-obj-{}-{:?}",
                std::process::id(),
                std::thread::current().id()
            ).replace(['(', ')'], ""));
            std::fs::create_dir_all(&d).unwrap();
            image::RgbImage::from_pixel(2, 2, image::Rgb([10, 20, 30]))
                .save(d.join("t.png"))
                .unwrap();
            d
        };
    }
    DIR.with(Clone::clone)
}

/// Loads the OBJ (and MTL) of `data`: an error, or a mesh with finite vertices, at least one
/// face, indices in range and per-vertex arrays as long as the vertices.
pub fn obj(data: &[u8]) {
    let (obj, mtl) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let d = work_dir();
    std::fs::write(d.join("m.obj"), obj).unwrap();
    std::fs::write(d.join("m.mtl"), mtl).unwrap();
    let Ok(m) = sccn_synth::mesh::Mesh::load(&d.join("m.obj"), [1.0; 3]) else {
        return;
    };
    let n = m.positions.len();
    assert!(m.positions.iter().flatten().all(|c| c.is_finite()));
    assert!(!m.faces.is_empty());
    assert!(m.faces.iter().flatten().all(|&i| (i as usize) < n));
    assert_eq!(m.normals.len(), n);
    assert!(m.normals.iter().flatten().all(|c| c.is_finite()));
    assert_eq!(m.colors.len(), n);
    assert!(m.uvs.is_empty() || m.uvs.len() == n);
    if let Some(t) = &m.texture {
        assert_eq!(t.data.len(), t.width * t.height * 3);
    }
}
