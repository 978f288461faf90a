"""Augmentation pipelines: the presets, and pipelines read from a YAML, JSON or Python file."""

from __future__ import annotations

import copy
import hashlib
import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

from workbench.core.config import load_yaml_mapping, suggest
from workbench.core.errors import ConfigError, InputError

PRESETS: tuple[str, ...] = ("none", "light", "medium", "heavy", "photometric")

TransformSpec = Any  # a preset name, an albumentations BaseCompose, or a path to a YAML/JSON/Python file


# --- presets -----------------------------------------------------------------------------------

def _photometric(strength: str) -> list[Any]:
    """Colour, blur, noise and compression: never moves a pixel, so boxes are unchanged."""
    import albumentations as A

    s = {"light": 0.5, "medium": 1.0, "heavy": 1.6}[strength]
    return [
        # brightness spans what another day's light does to a landmark's face (up to 1.5x in the synth
        # looks even after auto-exposure); the illuminant's colour temperature changes with it
        A.ColorJitter(brightness=0.2 + 0.2 * s, contrast=0.2 * s, saturation=0.25 * s, hue=0.015 * s, p=0.8),
        A.PlanckianJitter(mode="blackbody", p=0.3),
        A.RandomGamma(gamma_limit=(round(100 - 20 * s), round(100 + 20 * s)), p=0.3),
        A.OneOf(
            [
                A.GaussianBlur(blur_limit=(3, 5), p=1.0),
                A.MotionBlur(blur_limit=(3, 3 + 2 * round(2 * s)), p=1.0),
            ],
            p=0.25 * s,
        ),
        A.GaussNoise(std_range=(0.01, 0.03 + 0.03 * s), p=0.3),
        A.ImageCompression(quality_range=(round(max(20, 90 - 40 * s)), 95), p=0.4),
    ]


def preset_transforms(name: str, *, fill: int = 114) -> list[Any]:
    """The list of albumentations transforms of preset ``name`` (see :data:`PRESETS`).

    ``fill`` is the grey level of border pixels that affine transforms uncover (114, as Ultralytics).
    Mirror transforms come first so that a no-flip image changes nothing else in the draw.
    """
    import albumentations as A
    import cv2

    if name not in PRESETS:
        raise ConfigError(
            f"preset must be one of {', '.join(repr(p) for p in PRESETS)}.{suggest(str(name), PRESETS)}",
            field="preset",
            value=name,
        )
    if name == "none":
        return []
    if name == "photometric":
        return _photometric("medium")
    # keep_ratio: one scale for x and y (as Ultralytics). Independent factors (albumentations' default)
    # stretched landmarks by up to 1.5 / 0.5 = 3x, and a landmark's shape is known from the site.
    border = {"border_mode": cv2.BORDER_CONSTANT, "fill": fill, "keep_ratio": True}
    if name == "light":
        return [
            A.HorizontalFlip(p=0.5),
            A.Affine(scale=(0.9, 1.1), translate_percent=(-0.05, 0.05), p=0.5, **border),
            *_photometric("light"),
        ]
    if name == "medium":
        return [
            A.HorizontalFlip(p=0.5),
            A.Affine(scale=(0.75, 1.25), translate_percent=(-0.1, 0.1), rotate=(-5, 5),
                     rotate_method="ellipse", p=0.7, **border),
            A.BBoxSafeRandomCrop(erosion_rate=0.0, p=0.2),
            *_photometric("medium"),
        ]
    return [  # heavy
        A.HorizontalFlip(p=0.5),
        A.Affine(scale=(0.5, 1.5), translate_percent=(-0.15, 0.15), rotate=(-10, 10), shear=(-4, 4),
                 rotate_method="ellipse", p=0.8, **border),
        A.BBoxSafeRandomCrop(erosion_rate=0.0, p=0.3),
        *_photometric("heavy"),
        A.CoarseDropout(num_holes_range=(1, 4), hole_height_range=(0.05, 0.15),
                        hole_width_range=(0.05, 0.15), fill=fill, p=0.3),
    ]


# --- user pipelines ----------------------------------------------------------------------------

def _compose_from_dict(data: dict[str, Any], path: Path) -> Any:
    import albumentations as A

    if "transform" not in data:
        raise InputError(
            "expected an albumentations pipeline as written by A.save(pipeline, path, data_format='yaml'): "
            "a mapping with the key 'transform'",
            file=path, field="transform", value=sorted(data),
        )
    try:
        return A.from_dict(data)
    except KeyError as exc:
        raise InputError("unknown albumentations transform", file=path, field="__class_fullname__",
                         value=exc.args[0] if exc.args else None) from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"invalid albumentations pipeline ({exc})", file=path, show_value=False) from None


def _compose_from_python(path: Path) -> Any:
    """Run the user's Python file (trusted code, as a config.py is) and call its ``build()``."""
    name = f"_lwb_user_pipeline_{hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise InputError("cannot import the pipeline file", file=path, show_value=False)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # so that pickling objects defined in the file works in this process
    spec.loader.exec_module(module)
    build = getattr(module, "build", None)
    if not callable(build):
        raise InputError("a pipeline file must define build() returning an albumentations Compose",
                         file=path, field="build", value=build)
    return build()


def load_pipeline(path: str | Path) -> Any:
    """An albumentations pipeline from a ``.yaml``/``.yml``/``.json`` file (``A.save``) or a ``.py`` file.

    A Python file must define ``build() -> A.Compose`` (a list of transforms is accepted too).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("pipeline file not found", file=path, show_value=False)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return _compose_from_dict(load_yaml_mapping(path), path)
    if suffix == ".json":
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise InputError(f"not valid JSON ({exc})", file=path, show_value=False) from None
        if not isinstance(data, dict):
            raise InputError("must hold a mapping at top level", file=path, value=type(data).__name__)
        return _compose_from_dict(data, path)
    if suffix == ".py":
        return _compose_from_python(path)
    raise InputError("pipeline file must end in .yaml, .yml, .json or .py", file=path, field="suffix",
                     value=path.suffix)


def _resolve(transform: TransformSpec, *, fill: int = 114) -> tuple[dict[str, Any], list[Any], float]:
    """(source description, transforms, probability of the whole pipeline) for any accepted spec."""
    import albumentations as A
    from albumentations.core.composition import BaseCompose
    from albumentations.core.transforms_interface import BasicTransform

    if isinstance(transform, str) and transform in PRESETS:
        return {"kind": "preset", "name": transform}, preset_transforms(transform, fill=fill), 1.0
    if isinstance(transform, str | Path):
        text = str(transform)
        if isinstance(transform, str) and not Path(text).suffix:  # a mistyped preset name, not a file
            preset_transforms(text)  # raises with the nearest preset names
        built, source = load_pipeline(text), {"kind": "file", "name": text}
    elif isinstance(transform, BaseCompose | BasicTransform | list | tuple):
        built, source = transform, {"kind": "compose", "name": type(transform).__name__}
    else:
        raise ConfigError(
            f"transform must be a preset ({', '.join(PRESETS)}), an albumentations Compose or a "
            "pipeline file",
            field="transform", value=transform,
        )
    if isinstance(built, list | tuple):
        built = A.Compose(list(built))
    if isinstance(built, BasicTransform):
        built = A.Compose([built])
    if not isinstance(built, BaseCompose):
        raise InputError("pipeline must be an albumentations Compose", file=source["name"],
                         field="build", value=type(built).__name__)
    # A copy: the caller's pipeline keeps its own box settings and random state.
    return source, list(copy.deepcopy(built).transforms), float(built.p)


def _is_compose(node: Any) -> bool:
    from albumentations.core.composition import BaseCompose

    return isinstance(node, BaseCompose)


def _nodes(compose: Any) -> list[Any]:
    """Every compose and transform of a pipeline, in pre-order (the order seeds are dealt in)."""
    out = [compose]
    if _is_compose(compose):  # (ColorJitter also has a ``transforms`` attribute: a list of functions)
        for t in compose.transforms:
            out.extend(_nodes(t))
    return out
