"""``lwb export``: a checkpoint -> one ONNX file with its metadata, parity checks, an optional int8 twin.

Heavy imports (torch, onnx, onnxruntime) happen inside the handler.
"""

from __future__ import annotations

import argparse
from typing import Any

from workbench.core.cli_help import defaults_help, field_defaults
from workbench.core.config import from_mapping
from workbench.core.errors import InputError


def _export_defaults() -> dict[str, Any]:
    from .run import ExportSettings

    return field_defaults(ExportSettings)


def register(sub: argparse._SubParsersAction) -> None:
    """Add this stage's subcommands to ``sub``. Heavy imports belong inside the handlers."""
    p = sub.add_parser(
        "export",
        help="export a checkpoint to ONNX (metadata, parity checks, optional int8)",
        formatter_class=defaults_help(_export_defaults),
        description="Export a trained checkpoint to ONNX with the public torch.onnx.export (TorchScript "
        "exporter), "
        "check it with onnx.checker, write its metadata (classes, input size, letterbox, output "
        "layout, training summary) and compare onnxruntime and OpenCV DNN with torch. Writes "
        "OUT (default: MODEL with .onnx), OUT's .json report and, with --int8, OUT.int8.onnx.",
    )
    p.add_argument("model", metavar="MODEL", help="a checkpoint (best.pt / last.pt)")
    p.add_argument("--out", help="the ONNX file to write (default: MODEL with the suffix .onnx)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing files at OUT, OUT's .json and OUT.int8.onnx")
    p.add_argument("--imgsz", type=int, help="input side, a multiple of 32 (default: the checkpoint's)")
    p.add_argument("--opset", type=int, help="ONNX opset (default {default})")
    p.add_argument("--static-batch", action="store_true", help="fix the batch size to 1 (default: dynamic)")
    p.add_argument(
        "--postprocess",
        action="store_true",
        help="decode and select detections inside the graph (output 'detections', see the metadata)",
    )
    p.add_argument(
        "--decode",
        choices=("nms", "unique"),
        help="selection: per-class NMS or one detection per class (default: the checkpoint's)",
    )
    p.add_argument(
        "--no-merge",
        dest="merge",
        action="store_false",
        default=None,
        help="keep each selected box as its anchor predicted it (default: the checkpoint's setting, "
        "normally the score-weighted mean of the boxes it overlaps)",
    )
    p.add_argument(
        "--conf",
        type=float,
        help="score threshold baked into a --postprocess graph (default {default}; runtimes filter above)",
    )
    p.add_argument("--iou", type=float, help="NMS IoU threshold (default: the checkpoint's)")
    p.add_argument("--max-det", type=int, help="at most this many detections per image (default {default})")
    p.add_argument(
        "--int8",
        action="store_true",
        help="also write a static int8 (QDQ, per-channel) model calibrated on training images",
    )
    p.add_argument("--calib-images", type=int, help="calibration images for --int8 (default {default})")
    p.add_argument("--data", help="training data for calibration and validation (default: the checkpoint's)")
    p.add_argument("--no-parity", action="store_true", help="skip the onnxruntime/OpenCV vs torch checks")
    p.add_argument("--parity-images", type=int, help="images for the parity checks (default {default})")
    p.add_argument("--seed", type=int, help="seed of the image choices (default {default})")
    p.set_defaults(func=_export, file_outputs=("out",))


def _export(args: argparse.Namespace) -> int:
    from .run import ExportSettings, run_export

    given = {
        "model": args.model,
        "out": args.out,
        "imgsz": args.imgsz,
        "opset": args.opset,
        "dynamic_batch": not args.static_batch,
        "postprocess": args.postprocess,
        "decode": args.decode,
        "merge": args.merge,
        "conf": args.conf,
        "iou": args.iou,
        "max_det": args.max_det,
        "parity": not args.no_parity,
        "parity_images": args.parity_images,
        "int8": args.int8,
        "calib_images": args.calib_images,
        "data": args.data,
        "seed": args.seed,
    }
    # a flag left out is None: ExportSettings' own default applies (the one the help shows)
    settings = from_mapping(ExportSettings, {k: v for k, v in given.items() if v is not None})
    _check_outputs(settings, args.overwrite)
    report = run_export(settings)
    for line in format_report(report):
        print(line)
    parity = report.get("parity")
    return 1 if parity is not None and not parity["passed"] else 0


def _check_outputs(s: Any, overwrite: bool) -> None:
    """OUT (given or the default), its .json report and the int8 model: an existing file is replaced
    only with --overwrite, checked before the export."""
    from pathlib import Path

    from workbench.core.io_utils import beside, check_output_file, output_kind

    out = Path(s.out) if s.out else Path(s.model).with_suffix(".onnx")
    if output_kind(out) == "stream":
        raise InputError("output must be a file: the export reads the model back for its checks, and writes "
                         "its report beside it", file=out, field="--out", show_value=False)
    check_output_file(out, overwrite=overwrite, field="--out")
    for extra in (beside(out, ".json"), beside(out, ".int8.onnx") if s.int8 else None):
        check_output_file(extra, overwrite=overwrite, field="--out")


def thresholds_line(record: dict | None) -> str:
    """What the metadata records of the fitted thresholds, or that it records none."""
    from workbench.core.detection.thresholds import ClassThresholds

    if record is None:
        return ("thresholds: none recorded (the checkpoint has no fitted thresholds: `lwb val MODEL.pt DATA "
                "--fit-thresholds` fits them); detectors use conf 0.25 unless given one")
    return f"thresholds: {ClassThresholds.from_dict(record).describe()}"


def format_report(report: dict) -> list[str]:
    """The export report as terminal lines."""
    d = report["decode"]
    lines = [
        f"wrote {report['model']} ({report['size_mb']:.2f} MB, {report['variant']}, imgsz {report['imgsz']}, "
        f"opset {report['opset']}, decode {d['mode']}{', merged boxes' if d.get('merge') else ''})",
        f"data: {report['data']}",
        thresholds_line(report.get("thresholds")),
    ]
    if report.get("parity"):
        lines += report["parity"]["lines"]
    q = report.get("int8")
    if q:
        lines.append(
            f"int8: wrote {q['model']} ({q['size_mb']:.2f} MB), calibrated on {q['calibration']}; "
            f"latency 1 thread {q['latency_ms_fp32']:.2f} -> {q['latency_ms_int8']:.2f} ms "
            f"(speed-up {q['speedup']:.2f}x)"
        )
        acc = q.get("accuracy")
        if acc:
            lines.append(
                f"  {'':6} {'mAP50':>7} {'mAP50-95':>9} {'|dh|% med':>10}  on {acc['val_images']} val images"
            )
            for label in ("fp32", "int8", "delta"):
                a = acc[label]
                lines.append(
                    f"  {label:6} {a['map50']:>7.3f} {a['map50_95']:>9.3f} "
                    f"{a['height_err_pct_median']:>10.2f}"
                )
        else:
            lines.append(f"  {q.get('accuracy_note')}")
    return lines
