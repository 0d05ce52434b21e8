//! Jetson runner of sccn: ONNX Runtime (TensorRT, CUDA, CPU execution providers) backend.
