"""All file reading and writing of the pipeline.

Images in memory are ``(rows, cols, 3)`` uint8 **RGB** (or ``(rows, cols)`` uint8 grey); OpenCV's
BGR order stays inside this module. Every writer is atomic: it writes a temporary file beside
the target and renames it into place, so an interrupted stage leaves no half-written file under
the target's name. Every reader names the file in its errors and says what was expected.
Formats this project does not write itself are read safely (``yaml.safe_load``, no pickles).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
import scipy.io
import yaml

from pipeline.errors import InputFileError

# ------------------------------------------------------------------------------- atomic writes

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds.

    The temporary name keeps ``path``'s suffix so that writers that pick a format from the
    suffix (OpenCV, Rerun) still do.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".partial{path.suffix}", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _json_safe(obj):
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def write_json(path, obj) -> None:
    """Write ``obj`` as sorted, indented JSON; NaN and infinities become ``null``."""
    text = json.dumps(_json_safe(obj), indent=2, sort_keys=True, allow_nan=False) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_text(path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_image(path, image: np.ndarray, jpeg_quality: int = 95) -> None:
    """Write an RGB (or grey) uint8 image; the format follows the suffix (.jpg, .png)."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"{path}: expected a uint8 image, got {image.dtype}")
    bgr = image[..., ::-1] if image.ndim == 3 else image
    suffix = Path(path).suffix.lower()
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if suffix in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(suffix, np.ascontiguousarray(bgr), params)
    if not ok:
        raise ValueError(f"{path}: OpenCV could not encode the image as {suffix}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())


def write_mat(path, variables: dict) -> None:
    """Write a MATLAB ``.mat`` file (version 5) holding ``variables``."""
    with atomic_path(path) as tmp:
        scipy.io.savemat(tmp, {k: np.asarray(v, dtype=np.float64) for k, v in variables.items()})


def write_csv(path, columns, rows: np.ndarray, fmt: str = "%.4f") -> None:
    rows = np.asarray(rows, dtype=np.float64)
    lines = [",".join(columns)] + [",".join(fmt % v for v in row) for row in rows]
    write_text(path, "\n".join(lines) + "\n")


# ------------------------------------------------------------------------------------- readers


def _require_file(path: Path) -> bytes:
    if not path.exists():
        raise InputFileError(f"{path}: file not found")
    if path.is_dir():
        raise InputFileError(f"{path}: is a folder; expected a file")
    data = path.read_bytes()
    if not data:
        raise InputFileError(f"{path}: file is empty (0 bytes)")
    return data


def read_image(path, *, color: bool = True) -> np.ndarray:
    """Read an image as RGB uint8 ``(rows, cols, 3)`` (``color``) or grey ``(rows, cols)``.

    Raises
    ------
    InputFileError
        Missing, empty, truncated JPEG, undecodable, or (with ``color``) single-channel files.
    """
    path = Path(path)
    data = _require_file(path)
    if data[:2] == b"\xff\xd8" and b"\xff\xd9" not in data[-64:]:
        raise InputFileError(f"{path}: truncated JPEG (no end-of-image marker); re-export or re-copy the file")
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise InputFileError(f"{path}: not an image OpenCV can decode (expected JPEG or PNG)")
    if arr.dtype != np.uint8:
        arr = cv2.normalize(arr, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    if arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[..., :3]
    if color:
        if arr.ndim == 2 or arr.shape[2] == 1:
            raise InputFileError(f"{path}: single-channel image; this stage needs a colour (RGB) image")
        return np.ascontiguousarray(arr[..., ::-1])
    if arr.ndim == 3:
        return cv2.cvtColor(arr, cv2.COLOR_BGR2GRAY)
    return arr


def read_csv_table(path, columns: tuple[str, ...]) -> np.ndarray:
    """Read a headed CSV file and return the named ``columns`` as a float64 ``(N, len(columns))``.

    Raises
    ------
    InputFileError
        When a column is missing, a row has the wrong number of fields, or a value is not a
        finite number; the message names the file, row and column.
    """
    path = Path(path)
    text = _require_file(path).decode("utf-8-sig", errors="replace")
    reader = csv.reader(line for line in text.splitlines() if line.strip())
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InputFileError(f"{path}: no header line; expected columns {','.join(columns)}") from None
    missing = [c for c in columns if c not in header]
    if missing:
        raise InputFileError(
            f"{path}: missing column(s) {', '.join(missing)}; expected a header with {','.join(columns)}, "
            f"found {','.join(header)}"
        )
    idx = [header.index(c) for c in columns]
    rows = []
    for lineno, fields in enumerate(reader, start=2):
        if len(fields) != len(header):
            raise InputFileError(f"{path}: line {lineno} has {len(fields)} fields; the header has {len(header)}")
        row = []
        for c, i in zip(columns, idx):
            try:
                v = float(fields[i])
            except ValueError:
                raise InputFileError(f"{path}: line {lineno}, column {c}: {fields[i]!r} is not a number") from None
            if not math.isfinite(v):
                raise InputFileError(f"{path}: line {lineno}, column {c}: {fields[i]!r} is not a finite number")
            row.append(v)
        rows.append(row)
    return np.asarray(rows, dtype=np.float64).reshape(-1, len(columns))


def read_json(path) -> dict:
    path = Path(path)
    try:
        return json.loads(_require_file(path))
    except json.JSONDecodeError as err:
        raise InputFileError(f"{path}: not valid JSON ({err})") from None


def read_yaml(path) -> dict:
    path = Path(path)
    try:
        data = yaml.safe_load(_require_file(path))
    except yaml.YAMLError as err:
        raise InputFileError(f"{path}: not valid YAML ({err})") from None
    return {} if data is None else data


def read_mat(path) -> dict:
    """Read a ``.mat`` file's variables (no MATLAB objects, nothing executed)."""
    path = Path(path)
    _require_file(path)
    d = scipy.io.loadmat(path)
    return {k: v for k, v in d.items() if not k.startswith("__")}


def write_masks(path, masks: dict[str, np.ndarray]) -> None:
    """Boolean masks as a compressed ``.npz`` (plain arrays, no pickles)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **{k: np.asarray(v, dtype=bool) for k, v in masks.items()})


def read_masks(path) -> dict[str, np.ndarray]:
    path = Path(path)
    _require_file(path)
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def write_labels(path, labels: np.ndarray) -> None:
    """A label image (0 = background) as a lossless 16-bit PNG."""
    labels = np.asarray(labels)
    if labels.max(initial=0) > 65535:
        raise ValueError(f"{path}: {labels.max()} labels do not fit a 16-bit PNG")
    ok, buf = cv2.imencode(".png", labels.astype(np.uint16))
    if not ok:
        raise ValueError(f"{path}: OpenCV could not encode the label image")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())


def read_labels(path) -> np.ndarray:
    path = Path(path)
    arr = cv2.imdecode(np.frombuffer(_require_file(path), np.uint8), cv2.IMREAD_UNCHANGED)
    if arr is None or arr.ndim != 2:
        raise InputFileError(f"{path}: expected a single-channel label PNG")
    return arr.astype(np.int64)
