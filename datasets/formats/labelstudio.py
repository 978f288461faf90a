"""Label Studio's YOLO export: ``classes.txt``, ``notes.json``, ``images/`` and ``labels/``.

Its labels are Ultralytics' (``labels/x.txt`` for ``images/x.jpg``, read by :mod:`.yolo`); what is
its own is ``notes.json``, which names the classes again as COCO-like categories::

    {"categories": [{"id": 0, "name": "raccoon"}, ...], "info": {"contributor": "Label Studio", ...}}

Images are in the export only when it was made with them ("YOLO with images"); the file names
carry the upload's id (``8a3f2c1d-photo.jpg``).
"""

from __future__ import annotations

from pathlib import Path

from workbench.core.errors import InputError
from workbench.core.json_input import read_json

from ..findings import class_name_problem
from .inputs import read_class_file


def label_studio_classes(root: Path) -> list[str]:
    """``classes.txt``, checked against ``notes.json``'s categories (ids 0..n-1), which replace it when
    it is missing."""
    notes_path = root / "notes.json"
    notes = read_json(notes_path)
    cats = notes.get("categories") if isinstance(notes, dict) else None
    if not isinstance(cats, list) or not all(isinstance(c, dict) and "id" in c and "name" in c for c in cats):
        raise InputError("notes.json must hold 'categories': [{'id': 0, 'name': ...}, ...]", file=notes_path,
                         field="categories", value=cats)
    ids = [c["id"] for c in cats]
    integers = all(isinstance(i, int) and not isinstance(i, bool) for i in ids)
    if not integers or sorted(ids) != list(range(len(ids))):
        raise InputError("category ids must be 0..n-1", file=notes_path, field="categories", value=ids)
    by_id = {c["id"]: c["name"] for c in cats}
    names = [by_id[i] for i in range(len(cats))]
    for i, name in enumerate(names):
        problem = class_name_problem(name)
        if problem:
            raise InputError(problem, file=notes_path, field=f"categories[{i}].name", value=name)
    if (root / "classes.txt").is_file():
        listed = read_class_file(root / "classes.txt")
        if listed != names:
            raise InputError(f"classes.txt and notes.json name different classes (notes.json: {names})",
                             file=root / "classes.txt", field="names", value=listed)
    return names
