"""sccn_train: training, export and packaging of the two SCCN UNets (segmentation, colour code).

Modules:
  contour   SPEC 1 contour map (integer Sobel), bit-exact with sccn-core
  colorcode SPEC 6 colour-code / symmetry-code encoder (float32)
  crop      SPEC 4 crop (box -> longer side S -> centred paste on zeros)
  bop       BOP dataset reader (the layout of INTERFACES.md)
  data      seg and colour-code sample generators (augmentation included)
  augment   photometric / geometric / occluder augmentation
  nets      depthwise-separable UNet
  losses    CE + Tversky, L1 + contour-weighted L1, sign-invariant symmetry loss
  train     training loops (checkpoint/resume, adaptive lr, DDP)
  export    BN folding, ONNX export (opset 17), int8 QDQ quantisation
  package   manifest.json and MODEL_CARD.md
"""

__version__ = "0.1.0"
