//! The depthwise convolutions of the shipped nets (models/lmo), in graph order, as
//! (channels, h, w, kernel, stride): shared by `benches/depthwise.rs` and
//! `examples/depthwise_min.rs` (included with `#[path]`).

/// One depthwise conv: channels, input height and width (px), square kernel (px), stride (px).
pub type Geometry = (usize, usize, usize, usize, usize);

/// The colour-code net's 11 (64 x 64 input).
pub const CC: [Geometry; 11] = [
    (96, 64, 64, 5, 2),
    (192, 32, 32, 5, 2),
    (384, 16, 16, 5, 2),
    (768, 8, 8, 5, 2),
    (768, 8, 8, 3, 1),
    (1152, 8, 8, 3, 1),
    (384, 16, 16, 3, 1),
    (576, 16, 16, 3, 1),
    (192, 32, 32, 3, 1),
    (288, 32, 32, 3, 1),
    (96, 64, 64, 3, 1),
];

/// The segmentation net's 8 (160 x 120 input).
pub const SEG: [Geometry; 8] = [
    (32, 120, 160, 5, 2),
    (64, 60, 80, 5, 2),
    (128, 30, 40, 5, 2),
    (128, 30, 40, 3, 1),
    (192, 30, 40, 3, 1),
    (64, 60, 80, 3, 1),
    (96, 60, 80, 3, 1),
    (32, 120, 160, 3, 1),
];
