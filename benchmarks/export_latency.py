"""Inference latency of the exported detector: torch eager, onnxruntime fp32 and int8, OpenCV DNN.

    python benchmarks/export_latency.py                        # default-size model, random weights
    python benchmarks/export_latency.py runs/train/best.pt     # a trained checkpoint (+ int8 accuracy)
    python benchmarks/export_latency.py best.pt --imgsz 320 --runs 50 --out /tmp/bench --keep

Prints, at ``--imgsz`` (default 320): latency p50 and p90 at batch 1 and throughput at batch 8 for
torch eager (1 and 2 threads), onnxruntime fp32 (1 and 2 threads), onnxruntime int8 (static QDQ,
calibrated on training images when the checkpoint's data is reachable, else on synthetic images)
and OpenCV DNN, the model file sizes, and, when a validation set is reachable, mAP50, mAP50-95 and
the median height error of fp32 and int8. Goals: onnxruntime fp32 >= 2x faster than torch eager at
batch 1 (same threads); p50 < 10 ms on one thread; int8 losing at most 0.01 mAP50.

Without a checkpoint the default-size ("s") model gets random weights, with its BatchNorm statistics
calibrated on noise (an untrained model in eval mode computes with vanishing, denormal-prone
activations, which would time something no trained model does). The machine's load average is
printed: other processes may share the CPU.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def random_model(imgsz: int, num_classes: int = 10):
    import torch

    from workbench.training.model import build_model, config_for

    torch.manual_seed(0)
    model = build_model(config_for("s", num_classes))
    model.train()
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.momentum = None
            m.reset_running_stats()
    with torch.no_grad():
        for _ in range(2):
            model(torch.rand(4, 3, imgsz, imgsz))
    return model.eval(), tuple(f"class_{i}" for i in range(num_classes))


def timed(fn, runs: int, warmup: int = 3) -> np.ndarray:
    for _ in range(warmup):
        fn()
    t = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return np.asarray(t) * 1e3


def bench_torch(model, x1, x8, threads: int, runs: int):
    import torch

    torch.set_num_threads(threads)
    torch.set_flush_denormal(True)
    a, b = torch.from_numpy(x1), torch.from_numpy(x8)
    with torch.inference_mode():
        return timed(lambda: model(a), runs), timed(lambda: model(b), max(3, runs // 5))


def bench_ort(path, x1, x8, threads: int, runs: int):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    return (
        timed(lambda: sess.run(None, {name: x1}), runs),
        timed(lambda: sess.run(None, {name: x8}), max(3, runs // 5)),
    )


def bench_opencv(path, x1, x8, threads: int, runs: int):
    import cv2

    cv2.setNumThreads(threads)
    net = cv2.dnn.readNetFromONNX(str(path))

    def run(x):
        net.setInput(x)
        return net.forward()

    return timed(lambda: run(x1), runs), timed(lambda: run(x8), max(3, runs // 5))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", nargs="?", help="a trained checkpoint (default: random weights, 's' model)")
    ap.add_argument("--imgsz", type=int, default=320)
    ap.add_argument("--runs", type=int, default=50, help="timed runs at batch 1 (batch 8: a fifth)")
    ap.add_argument("--calib-images", type=int, default=64)
    ap.add_argument("--data", help="calibration / validation data (default: the checkpoint's)")
    ap.add_argument("--out", help="folder for the model files (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep --out")
    args = ap.parse_args(argv)

    from workbench.export.onnx_export import training_summary
    from workbench.export.parity import synthetic_images
    from workbench.export.quantize import compare_accuracy
    from workbench.export.run import training_data

    load = os.getloadavg()
    print(
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores; "
        f"imgsz {args.imgsz}"
    )
    if args.checkpoint:
        from workbench.training.checkpoint import load_checkpoint

        model, meta = load_checkpoint(args.checkpoint)
        classes = meta["classes"]
        train_ds, val_ds, note = training_data(meta, args.data)
        print(f"checkpoint {args.checkpoint} ({model.num_parameters() / 1e6:.2f} M parameters); data: {note}")
        summary = training_summary(meta, args.checkpoint)
    else:
        model, classes = random_model(args.imgsz)
        train_ds = val_ds = None
        summary, meta = {}, {}
        print(
            "no checkpoint given: default-size model 's' with RANDOM weights "
            f"({model.num_parameters() / 1e6:.2f} M "
            "parameters, BatchNorm calibrated on noise); no accuracy figures"
        )
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="lwb-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    if train_ds is not None and len(train_ds.images):
        rng = np.random.default_rng(0)
        pick = rng.choice(len(train_ds.images), min(args.calib_images, len(train_ds.images)), replace=False)
        calib = [str(train_ds.image_path(train_ds.images[i])) for i in sorted(pick)]
        calib_note = f"{len(calib)} training images"
    else:
        calib, calib_note = synthetic_images(16), "16 synthetic images"
    fp32, int8 = export_pair(model, classes, args.imgsz, out, calib, calib_note, summary)
    print(f"int8: calibrated on {calib_note}")

    rng = np.random.default_rng(0)
    x1 = rng.random((1, 3, args.imgsz, args.imgsz), dtype=np.float32)
    x8 = rng.random((8, 3, args.imgsz, args.imgsz), dtype=np.float32)
    rows = []
    for label, fn, path, threads in [
        ("torch eager", bench_torch, model, 1),
        ("torch eager", bench_torch, model, 2),
        ("onnxruntime fp32", bench_ort, fp32, 1),
        ("onnxruntime fp32", bench_ort, fp32, 2),
        ("onnxruntime int8", bench_ort, int8, 1),
        ("onnxruntime int8", bench_ort, int8, 2),
        ("OpenCV DNN fp32", bench_opencv, fp32, 1),
        ("OpenCV DNN fp32", bench_opencv, fp32, 2),
    ]:
        try:
            t1, t8 = fn(path, x1, x8, threads, args.runs)
        except Exception as exc:  # a client that cannot run the model: say so, keep the others
            rows.append((label, threads, None, None, None, f"{type(exc).__name__}: {str(exc)[:80]}"))
            continue
        rows.append((label, threads, np.median(t1), np.percentile(t1, 90), 8e3 / np.median(t8), ""))
    _print_table(rows)
    print(f"file sizes: fp32 {fp32.stat().st_size / 1e6:.2f} MB, int8 {int8.stat().st_size / 1e6:.2f} MB")
    _print_goals(rows)
    if val_ds is not None and val_ds.num_objects:
        trained = int(meta["imgsz"])
        if trained != args.imgsz:  # accuracy at the size the model was trained for
            fp32, int8 = export_pair(model, classes, trained, out / "trained", calib, calib_note, summary)
        acc = compare_accuracy({"fp32": fp32, "int8": int8}, val_ds, decode=None)
        print(
            f"accuracy on {len(val_ds.images)} val images at imgsz {trained}:  mAP50  mAP50-95  |dh|% median"
        )
        for k in ("fp32", "int8"):
            a = acc[k]
            print(f"  {k:5} {a['map50']:.3f}  {a['map50_95']:.3f}  {a['height_err_pct_median']:.2f}")
        d = acc["int8"]["map50"] - acc["fp32"]["map50"]
        print(
            f"  int8 mAP50 change {d:+.4f} (goal: loses at most 0.01): {'met' if d >= -0.01 else 'NOT met'}"
        )
    else:
        print(
            "accuracy: no validation set reachable (give a trained checkpoint whose data is here, or --data)"
        )
    load = os.getloadavg()
    print(f"load average after {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    if args.out and args.keep:
        print(f"models kept in {out}")
    elif not args.keep:
        shutil.rmtree(out, ignore_errors=True)
    return 0


def export_pair(model, classes, imgsz: int, out: Path, calib, note: str, summary: dict) -> tuple[Path, Path]:
    """``model.onnx`` (fp32, raw) and ``model.int8.onnx`` (QDQ, with the same metadata) under ``out``."""
    import onnx

    from workbench.export.metadata import read_metadata
    from workbench.export.onnx_export import OnnxSettings, export_onnx, finalize
    from workbench.export.quantize import quantize_int8

    out.mkdir(parents=True, exist_ok=True)
    fp32, int8, q_raw = out / "model.onnx", out / "model.int8.onnx", out / "int8-raw.onnx"
    export_onnx(model, fp32, OnnxSettings(imgsz=imgsz), classes=classes, training=summary)
    info = quantize_int8(fp32, q_raw, calib, imgsz=imgsz)
    meta = read_metadata(fp32).with_quantization({**info, "calibration_source": note})
    finalize(onnx.load(str(q_raw)), meta, int8)
    q_raw.unlink()
    return fp32, int8


def _print_table(rows) -> None:
    print(f"{'runtime':<18} {'threads':>7} {'b1 p50 ms':>10} {'b1 p90 ms':>10} {'b8 img/s':>9}")
    for label, threads, p50, p90, tput, note in rows:
        if p50 is None:
            print(f"{label:<18} {threads:>7} {'-':>10} {'-':>10} {'-':>9}  {note}")
        else:
            print(f"{label:<18} {threads:>7} {p50:>10.2f} {p90:>10.2f} {tput:>9.1f}")


def _print_goals(rows) -> None:
    p50 = {(r[0], r[1]): r[2] for r in rows if r[2] is not None}
    for threads in (1, 2):
        t, o = p50.get(("torch eager", threads)), p50.get(("onnxruntime fp32", threads))
        if t and o:
            print(
                f"speed-up onnxruntime fp32 over torch eager, {threads} thread(s), batch 1: {t / o:.2f}x "
                f"(goal >= 2x): {'met' if t / o >= 2 else 'NOT met'}"
            )
    o1 = p50.get(("onnxruntime fp32", 1))
    if o1:
        print(
            f"onnxruntime fp32 p50 on one thread {o1:.2f} ms (goal < 10 ms): "
            f"{'met' if o1 < 10 else 'NOT met'}"
        )
    i1 = p50.get(("onnxruntime int8", 1))
    if o1 and i1:
        print(f"int8 speed-up over fp32, one thread: {o1 / i1:.2f}x")


if __name__ == "__main__":
    sys.exit(main())
