"""COCO-format person detection data: a validating reader, a writer and a KITTI 2D exporter (numpy + pycocotools).

Reader (:class:`CocoPersonDataset`, :func:`load_coco_person`): the images of a COCO detection json and their
``person`` annotations (category *name* ``person``; every other category is ignored and counted). Boxes come out
as ``(N, 4)`` float32 ``x1, y1, x2, y2`` in original-image pixels (continuous coordinates, COCO's ``[x, y, w, h]``
converted), the convention of :mod:`datasets.sample`. Annotation rules:

* ``iscrowd = 1`` (or a truthy ``ignore`` field, which the simulator writes too) -> an **ignore region**: neither
  positive nor negative in training (:mod:`models.yolo.loss`) and a crowd region in evaluation;
* a box partly outside the image is **clipped** to it (counted in ``counts.clipped``);
* a box entirely outside the image, or degenerate (``w <= 0``, ``h <= 0``, not four finite numbers) is
  **skipped** and counted (``counts.outside``, ``counts.degenerate``), with a warning naming the json and the
  annotation id (the first few of each kind; then a summary line);
* a missing image file is a :class:`FileNotFoundError` naming it (checked for every image when the json is
  loaded, so a broken dataset fails before training starts); a decoded image whose size differs from the json's
  ``width`` / ``height`` is a :class:`CocoFormatError`.

Image paths (``file_name``) are relative to ``images_root``, by default the folder holding the json.

Writer (:func:`coco_from_boxes2d`, :func:`write_coco_json`): images + :class:`datasets.sample.Boxes2D` lists ->
a COCO dict / file; ``Boxes2D.ignore`` becomes ``iscrowd = 1``. It delegates to the simulator's
:func:`datasets.sim.generate.coco_from_samples`, so the simulator export, the KITTI export and the tests write
exactly the same layout (category ``1 = person``; extra per-annotation fields ``ignore``, ``track_id``,
``occlusion``, ``truncation``, ``class``).

KITTI (:func:`export_kitti_2d`): ``label_2`` files + ``image_2`` -> COCO json with the class roles of
:data:`datasets.kitti.DEFAULT_CLASS_MAP`: ``Pedestrian`` -> person, ``Person_sitting``, ``Cyclist`` (and
``DontCare``, KITTI's unlabelled regions) -> ``iscrowd`` ignore regions, vehicles dropped.
"""
from __future__ import annotations

import json
import logging
import math
import os
import struct
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import cv2
import numpy as np

from datasets.image_io import read_image_rgb
from datasets.sample import Boxes2D

__all__ = [
    "PERSON",
    "CocoFormatError",
    "CocoSkipCounts",
    "CocoRecord",
    "CocoImageEntry",
    "load_coco_person",
    "CocoPersonDataset",
    "read_image_rgb",
    "coco_from_boxes2d",
    "write_coco_json",
    "export_kitti_2d",
    "image_size",
]

log = logging.getLogger(__name__)

PathLike = Union[str, os.PathLike]

#: The category name that is read as positive.
PERSON = "person"
#: Per-kind number of individual warnings before only the summary is logged.
_MAX_WARNINGS = 10


class CocoFormatError(ValueError):
    """A COCO json (or an image it lists) is unusable; the message names the file and the entry."""


@dataclass
class CocoSkipCounts:
    """What :func:`load_coco_person` did with the annotations it did not take as they are."""

    #: Person boxes partly outside the image, clipped to it (kept).
    clipped: int = 0
    #: Person boxes with no overlap with the image (skipped).
    outside: int = 0
    #: Person boxes with ``w <= 0`` or ``h <= 0`` or non-finite / malformed ``bbox`` (skipped).
    degenerate: int = 0
    #: Annotations of other categories (not read).
    other_category: int = 0
    #: Annotations whose ``image_id`` is not an image of the json (skipped).
    unknown_image: int = 0

    @property
    def skipped(self) -> int:
        """Person annotations dropped (outside + degenerate + unknown image)."""
        return self.outside + self.degenerate + self.unknown_image

    def as_dict(self) -> Dict[str, int]:
        """The counts as a plain dict (with ``skipped``)."""
        return {**asdict(self), "skipped": self.skipped}


@dataclass(frozen=True, eq=False)
class CocoRecord:
    """One image of the json with its validated person boxes (original-image pixels, ``x1, y1, x2, y2``).

    Attributes:
        image_id: the json's image id.
        file_name: as in the json.
        path: resolved image path.
        width, height: image size from the json.
        boxes: ``(N, 4)`` float32 positives.
        ignore: ``(M, 4)`` float32 ignore regions (``iscrowd`` / ``ignore`` annotations).
        ann_ids: ``(N,)`` int64 annotation ids of ``boxes``.
    """

    image_id: int
    file_name: str
    path: Path
    width: int
    height: int
    boxes: np.ndarray
    ignore: np.ndarray
    ann_ids: np.ndarray


class _Warner:
    """Logs the first :data:`_MAX_WARNINGS` problems of each kind, then only counts them."""

    def __init__(self, source: Path) -> None:
        self.source = source
        self.seen: Dict[str, int] = {}

    def __call__(self, kind: str, msg: str, *args: Any) -> None:
        n = self.seen.get(kind, 0) + 1
        self.seen[kind] = n
        if n <= _MAX_WARNINGS:
            log.warning("%s: " + msg, self.source, *args)
        elif n == _MAX_WARNINGS + 1:
            log.warning("%s: more %s annotations; only counting them from now on", self.source, kind)


def _load_json(path: Path) -> Dict[str, Any]:
    if not path.is_file():
        raise FileNotFoundError(f"COCO json {path} does not exist")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CocoFormatError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(data, dict):
        raise CocoFormatError(f"{path}: expected a JSON object with 'images', 'annotations', 'categories'")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise CocoFormatError(f"{path}: missing or non-list '{key}'")
    return data


def _bbox_xyxy(ann: Mapping[str, Any]) -> Optional[Tuple[float, float, float, float]]:
    """``x1, y1, x2, y2`` of a COCO ``bbox``, or ``None`` when it is not four finite numbers with w, h > 0."""
    bbox = ann.get("bbox")
    if not isinstance(bbox, (list, tuple)) or len(bbox) != 4:
        return None
    try:
        x, y, w, h = (float(v) for v in bbox)
    except (TypeError, ValueError):
        return None
    if not all(math.isfinite(v) for v in (x, y, w, h)) or w <= 0 or h <= 0:
        return None
    return x, y, x + w, y + h


def load_coco_person(json_path: PathLike, images_root: Optional[PathLike] = None, *, category: str = PERSON,
                     check_files: bool = True) -> Tuple[List[CocoRecord], CocoSkipCounts, Dict[str, Any]]:
    """Read and validate a COCO detection json (see the module docstring for the rules).

    Args:
        json_path: the json.
        images_root: folder the ``file_name`` s are relative to (default: the json's folder).
        category: category name read as positive.
        check_files: raise when an image file is missing.
    Returns:
        ``(records in json image order, counts, category entry {"id", "name", ...})``.
    Raises:
        FileNotFoundError: the json or an image file is missing (named).
        CocoFormatError: malformed json, no category named ``category``, an image without a positive size.
    """
    path = Path(json_path)
    data = _load_json(path)
    root = Path(images_root) if images_root else path.parent
    cats = [c for c in data["categories"] if isinstance(c, dict) and c.get("name") == category]
    if not cats:
        names = sorted({str(c.get("name")) for c in data["categories"] if isinstance(c, dict)})
        raise CocoFormatError(f"{path}: no category named {category!r} (categories: {names})")
    cat_ids = {c.get("id") for c in cats}
    counts = CocoSkipCounts()
    warn = _Warner(path)

    images: Dict[Any, Dict[str, Any]] = {}
    order: List[Any] = []
    for img in data["images"]:
        if not isinstance(img, dict) or "id" not in img or "file_name" not in img:
            raise CocoFormatError(f"{path}: image entry without 'id' / 'file_name': {str(img)[:200]}")
        try:
            w, h = int(img.get("width", 0)), int(img.get("height", 0))
        except (TypeError, ValueError):
            w = h = 0
        if w <= 0 or h <= 0:
            raise CocoFormatError(f"{path}: image id {img['id']} ({img['file_name']}) has no positive width/height "
                                  f"(got {img.get('width')!r} x {img.get('height')!r})")
        if img["id"] in images:
            raise CocoFormatError(f"{path}: duplicate image id {img['id']}")
        file_path = root / str(img["file_name"])
        if check_files and not file_path.is_file():
            raise FileNotFoundError(f"{path}: image id {img['id']}: file {file_path} does not exist "
                                    f"(file_name {img['file_name']!r} relative to {root})")
        images[img["id"]] = {"entry": img, "path": file_path, "w": w, "h": h, "boxes": [], "ignore": [], "ids": []}
        order.append(img["id"])

    for ann in data["annotations"]:
        if not isinstance(ann, dict):
            raise CocoFormatError(f"{path}: annotation entry is not an object: {str(ann)[:200]}")
        ann_id = ann.get("id")
        if ann.get("category_id") not in cat_ids:
            counts.other_category += 1
            continue
        rec = images.get(ann.get("image_id"))
        if rec is None:
            counts.unknown_image += 1
            warn("unknown-image", "annotation id %s refers to image id %s, which is not in the json (skipped)",
                 ann_id, ann.get("image_id"))
            continue
        crowd = bool(ann.get("iscrowd", 0)) or bool(ann.get("ignore", 0))
        xyxy = _bbox_xyxy(ann)
        if xyxy is None:
            counts.degenerate += 1
            warn("degenerate", "annotation id %s (image id %s): degenerate bbox %s (w or h <= 0 or not finite; "
                 "skipped)", ann_id, ann.get("image_id"), ann.get("bbox"))
            continue
        x1, y1, x2, y2 = xyxy
        W, H = rec["w"], rec["h"]
        cx1, cy1, cx2, cy2 = max(x1, 0.0), max(y1, 0.0), min(x2, float(W)), min(y2, float(H))
        if cx2 <= cx1 or cy2 <= cy1:
            counts.outside += 1
            warn("outside", "annotation id %s (image id %s): bbox %s lies outside the %dx%d image (skipped)",
                 ann_id, ann.get("image_id"), ann.get("bbox"), W, H)
            continue
        if (cx1, cy1, cx2, cy2) != (x1, y1, x2, y2):
            counts.clipped += 1
            log.debug("%s: annotation id %s clipped to the image", path, ann_id)
        if crowd:
            rec["ignore"].append((cx1, cy1, cx2, cy2))
        else:
            rec["boxes"].append((cx1, cy1, cx2, cy2))
            rec["ids"].append(ann_id if isinstance(ann_id, int) else -1)

    records = [CocoRecord(
        image_id=int(i) if isinstance(i, (int, np.integer)) else i, file_name=str(images[i]["entry"]["file_name"]),
        path=images[i]["path"], width=images[i]["w"], height=images[i]["h"],
        boxes=np.asarray(images[i]["boxes"], dtype=np.float32).reshape(-1, 4),
        ignore=np.asarray(images[i]["ignore"], dtype=np.float32).reshape(-1, 4),
        ann_ids=np.asarray(images[i]["ids"], dtype=np.int64)) for i in order]
    n_pos = sum(len(r.boxes) for r in records)
    n_ign = sum(len(r.ignore) for r in records)
    level = logging.WARNING if counts.skipped else logging.INFO
    log.log(level, "%s: %d images, %d %s boxes, %d ignore regions; clipped %d, skipped %d (outside %d, degenerate "
            "%d, unknown image %d); %d annotations of other categories not read", path, len(records), n_pos, category,
            n_ign, counts.clipped, counts.skipped, counts.outside, counts.degenerate, counts.unknown_image,
            counts.other_category)
    return records, counts, dict(cats[0])


class CocoPersonDataset:
    """Map-style dataset over a COCO json: ``ds[i]`` -> ``{"image", "boxes", "ignore", "image_id"}``.

    ``image`` is ``(H, W, 3)`` uint8 RGB, ``boxes`` ``(N, 4)`` and ``ignore`` ``(M, 4)`` float32 ``x1, y1, x2, y2``
    original-image pixels (copies: a caller may modify them). Torch-free; :mod:`training.yolo_task` wraps it.

    ``cache_bytes > 0`` keeps decoded images in memory (read-only arrays) until they take that many bytes,
    then reads the rest from disk each time (no eviction); the cache belongs to the process, so each
    DataLoader worker fills its own. Decoding a 640 x 480 PNG costs ~8 ms, four of them per mosaic sample.

    Attributes:
        json_path, images_root: where the data is.
        records: the validated :class:`CocoRecord` s.
        counts: :class:`CocoSkipCounts` of the load.
        category: the json's ``person`` category entry.
    """

    def __init__(self, json_path: PathLike, images_root: Optional[PathLike] = None, *, category: str = PERSON,
                 check_files: bool = True, cache_bytes: int = 0) -> None:
        if cache_bytes < 0:
            raise ValueError(f"cache_bytes must be >= 0, got {cache_bytes}")
        self.json_path = Path(json_path)
        self.cache_bytes = int(cache_bytes)
        self._cache: Dict[int, np.ndarray] = {}
        self._cached_bytes = 0
        self.images_root = Path(images_root) if images_root else self.json_path.parent
        self.records, self.counts, self.category = load_coco_person(
            self.json_path, self.images_root, category=category, check_files=check_files)

    def __len__(self) -> int:
        return len(self.records)

    def load_image(self, index: int) -> np.ndarray:
        """The RGB image of record ``index``; its size is checked against the json. Read-only when cached."""
        cached = self._cache.get(index)
        if cached is not None:
            return cached
        rec = self.records[index]
        image = read_image_rgb(rec.path)
        if image.shape[:2] != (rec.height, rec.width):
            raise CocoFormatError(f"{self.json_path}: image id {rec.image_id} ({rec.path}) is {image.shape[1]}x"
                                  f"{image.shape[0]} but the json says {rec.width}x{rec.height}")
        if self._cached_bytes + image.nbytes <= self.cache_bytes:
            image.flags.writeable = False  # shared by every later sample: an in-place edit would be a bug
            self._cache[index] = image
            self._cached_bytes += image.nbytes
        return image

    def __getitem__(self, index: int) -> Dict[str, Any]:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} images of {self.json_path}")
        rec = self.records[index]
        return {"image": self.load_image(index), "boxes": rec.boxes.copy(), "ignore": rec.ignore.copy(),
                "image_id": rec.image_id}

    def num_boxes(self) -> int:
        """Positive boxes over all images."""
        return int(sum(len(r.boxes) for r in self.records))


# ----------------------------------------------------------------------------------------------------- writer


@dataclass(eq=False)
class CocoImageEntry:
    """One image to write: ``file_name`` (relative to the json's folder), size, its boxes and extra image fields
    (e.g. ``sequence``, ``frame_id``, ``camera``)."""

    file_name: str
    width: int
    height: int
    boxes: Boxes2D = field(default_factory=Boxes2D.create)
    extra: Dict[str, Any] = field(default_factory=dict)


def coco_from_boxes2d(entries: Iterable[CocoImageEntry]) -> Dict[str, Any]:
    """A COCO detection dict (category 1 = ``person``; ``Boxes2D.ignore`` -> ``iscrowd = 1``), written by the
    simulator's :func:`datasets.sim.generate.coco_from_samples` so every exporter shares one layout.

    Image ids are 1-based in ``entries`` order; annotation ids 1-based in order. Boxes are written as they are
    (``[x1, y1, x2 - x1, y2 - y1]``); the reader validates them.
    """
    from datasets.sim.generate import coco_from_samples  # the one COCO writer of the project

    records: List[Dict[str, Any]] = []
    for e in entries:
        if int(e.width) <= 0 or int(e.height) <= 0:
            raise ValueError(f"coco_from_boxes2d: image {e.file_name!r} has size {e.width}x{e.height}")
        b = e.boxes
        boxes = [{"bbox": [float(x1), float(y1), float(x2 - x1), float(y2 - y1)], "ignore": bool(b.ignore[k]),
                  "track_id": int(b.track_ids[k]), "occlusion": float(b.occlusion[k]),
                  "truncation": float(b.truncation[k]), "class": str(b.classes[k])}
                 for k, (x1, y1, x2, y2) in enumerate(np.asarray(b.boxes, dtype=np.float64))]
        records.append({"file_name": e.file_name, "width": int(e.width), "height": int(e.height), "boxes": boxes,
                        **{k: e.extra.get(k) for k in ("sequence", "frame_id", "camera")}})
    return coco_from_samples(records)


def write_coco_json(path: PathLike, entries: Iterable[CocoImageEntry], description: str = "") -> Path:
    """Write :func:`coco_from_boxes2d` of ``entries`` to ``path`` (atomically: temp file + rename)."""
    path = Path(path)
    data = coco_from_boxes2d(entries)
    if description:
        data["info"] = {"description": description}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.{os.getpid()}")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)
    log.info("wrote %s: %d images, %d annotations", path, len(data["images"]), len(data["annotations"]))
    return path


# ------------------------------------------------------------------------------------------------------ KITTI


def image_size(path: PathLike) -> Tuple[int, int]:
    """``(width, height)`` of an image file: read from the PNG header when it is a PNG, else by decoding it."""
    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(24)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        w, h = struct.unpack(">II", head[16:24])
        return int(w), int(h)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"{path}: missing or not a readable image")
    return int(img.shape[1]), int(img.shape[0])


def export_kitti_2d(label_dir: PathLike, image_dir: PathLike, out_json: PathLike, *,
                    frame_ids: Optional[Sequence[str]] = None, class_map: Optional[Mapping[str, str]] = None,
                    image_ext: str = ".png") -> Dict[str, int]:
    """KITTI 2D labels (``label_2/<id>.txt``) + images (``image_2/<id>.png``) -> a COCO json.

    Classes follow ``class_map`` (default :data:`datasets.kitti.DEFAULT_CLASS_MAP`): positives (``Pedestrian``)
    become ``person`` boxes, ignore classes (``Person_sitting``, ``Cyclist``, ``DontCare``) ``iscrowd = 1`` regions,
    all other types are dropped. ``file_name`` s are relative to the json's folder.

    Args:
        label_dir, image_dir: the KITTI folders.
        out_json: the file to write.
        frame_ids: which frames (default: every label file, sorted).
        class_map: KITTI type -> ``positive`` / ``ignore`` / ``drop``.
        image_ext: image suffix.
    Returns:
        ``{"images", "person", "ignore", "dropped"}`` counts.
    Raises:
        FileNotFoundError: a label folder, label file or image is missing (named).
    """
    from datasets.kitti import DEFAULT_CLASS_MAP, IGNORE, POSITIVE, class_role, objects_to_boxes2d, read_object_labels

    cmap = DEFAULT_CLASS_MAP if class_map is None else class_map
    label_dir, image_dir, out_json = Path(label_dir), Path(image_dir), Path(out_json)
    if not label_dir.is_dir():
        raise FileNotFoundError(f"KITTI label folder {label_dir} does not exist")
    ids = sorted(p.stem for p in label_dir.glob("*.txt")) if frame_ids is None else [str(f) for f in frame_ids]
    if not ids:
        raise FileNotFoundError(f"{label_dir}: no label files (*.txt)")
    json_dir = out_json.parent.resolve()
    entries: List[CocoImageEntry] = []
    stats = {"images": 0, "person": 0, "ignore": 0, "dropped": 0}
    for fid in ids:
        label = label_dir / f"{fid}.txt"
        image = image_dir / f"{fid}{image_ext}"
        if not label.is_file():
            raise FileNotFoundError(f"KITTI label file {label} does not exist")
        if not image.is_file():
            raise FileNotFoundError(f"KITTI image {image} (for {label}) does not exist")
        objects = read_object_labels(label)
        roles = [class_role(o.type, cmap) for o in objects]
        boxes = objects_to_boxes2d(objects, cmap)
        stats["person"] += sum(r == POSITIVE for r in roles)
        stats["ignore"] += sum(r == IGNORE for r in roles)
        stats["dropped"] += sum(r not in (POSITIVE, IGNORE) for r in roles)
        w, h = image_size(image)
        entries.append(CocoImageEntry(os.path.relpath(image.resolve(), json_dir), w, h, boxes,
                                      extra={"frame_id": fid, "camera": "image_2"}))
        stats["images"] += 1
    write_coco_json(out_json, entries, description=f"KITTI 2D ({label_dir}) for person detection")
    log.info("KITTI 2D export %s: %s", out_json, stats)
    return stats

