//! The depthwise convolutions of the shipped EfficientNet-Lite0 nets (models/lmo), in graph
//! order (encoder, then decoder): shared by `benches/depthwise.rs`, `benches/int8.rs` and
//! `examples/depthwise_min.rs` (included with `#[path]`). Read off the package's ONNX files
//! (Conv nodes with one input channel per group, shapes by ONNX shape inference).

/// One depthwise conv: channels, input height and width (px), square kernel (px), stride (px),
/// padding (top, left, bottom, right; the nets pad "same" as TensorFlow does, so a stride-2 conv
/// pads less at the top and left).
pub type Geometry = (usize, usize, usize, usize, usize, [usize; 4]);

/// The segmentation net's 15 (input 4 x 120 x 160).
pub const SEG: [Geometry; 15] = [
    (32, 60, 80, 3, 1, [1, 1, 1, 1]),
    (96, 60, 80, 3, 2, [0, 0, 1, 1]),
    (144, 30, 40, 3, 1, [1, 1, 1, 1]),
    (144, 30, 40, 5, 2, [1, 1, 2, 2]),
    (240, 15, 20, 5, 1, [2, 2, 2, 2]),
    (240, 15, 20, 3, 2, [1, 0, 1, 1]),
    (480, 8, 10, 3, 1, [1, 1, 1, 1]),
    (480, 8, 10, 3, 1, [1, 1, 1, 1]),
    (480, 8, 10, 5, 1, [2, 2, 2, 2]),
    (672, 8, 10, 5, 1, [2, 2, 2, 2]),
    (672, 8, 10, 5, 1, [2, 2, 2, 2]),
    (152, 15, 20, 3, 1, [1, 1, 1, 1]),
    (104, 30, 40, 3, 1, [1, 1, 1, 1]),
    (64, 60, 80, 3, 1, [1, 1, 1, 1]),
    (52, 120, 160, 3, 1, [1, 1, 1, 1]),
];

/// The colour-code net's 15 (input 13 x 64 x 64).
pub const CC: [Geometry; 15] = [
    (32, 32, 32, 3, 1, [1, 1, 1, 1]),
    (96, 32, 32, 3, 2, [0, 0, 1, 1]),
    (144, 16, 16, 3, 1, [1, 1, 1, 1]),
    (144, 16, 16, 5, 2, [1, 1, 2, 2]),
    (240, 8, 8, 5, 1, [2, 2, 2, 2]),
    (240, 8, 8, 3, 2, [0, 0, 1, 1]),
    (480, 4, 4, 3, 1, [1, 1, 1, 1]),
    (480, 4, 4, 3, 1, [1, 1, 1, 1]),
    (480, 4, 4, 5, 1, [2, 2, 2, 2]),
    (672, 4, 4, 5, 1, [2, 2, 2, 2]),
    (672, 4, 4, 5, 1, [2, 2, 2, 2]),
    (152, 8, 8, 3, 1, [1, 1, 1, 1]),
    (104, 16, 16, 3, 1, [1, 1, 1, 1]),
    (64, 32, 32, 3, 1, [1, 1, 1, 1]),
    (61, 64, 64, 3, 1, [1, 1, 1, 1]),
];
