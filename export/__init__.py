"""ONNX export, parity checks, the torch-free onnxruntime detector, quantization."""
