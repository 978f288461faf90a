"""ONNX export, parity checks, the torch-free onnxruntime detector, quantization.

``from workbench.export import OnnxDetector`` imports onnxruntime, numpy and OpenCV only, and only
when the name is first used (no import-time side effects; torch is never imported here).
"""

from __future__ import annotations

from typing import Any

_LAZY = {
    "OnnxDetector": "runtime",
    "load_detector": "loader",
    "ModelMetadata": "metadata",
    "read_metadata": "metadata",
    "check_site": "metadata",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
