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
import logging
import math
import os
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import yaml

from pipeline.errors import InputFileError
from pipeline.headers import exif_orientation, image_size

log = logging.getLogger("pipeline")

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


def to_bgr(image: np.ndarray) -> np.ndarray:
    """OpenCV's channel order for an RGB (or grey) uint8 image: a contiguous BGR copy
    (``cv2.cvtColor``, some 20 times faster than copying ``image[..., ::-1]`` on a 12 MP
    photograph), or a grey image itself. Other channel counts have their channels reversed."""
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    return np.ascontiguousarray(image[..., ::-1]) if image.ndim == 3 else image


def write_image(path, image: np.ndarray, jpeg_quality: int = 95) -> None:
    """Write an RGB (or grey) uint8 image; the format follows the suffix (.jpg, .png)."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"{path}: expected a uint8 image, got {image.dtype}")
    suffix = Path(path).suffix.lower()
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if suffix in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(suffix, to_bgr(image), params)
    if not ok:
        raise ValueError(f"{path}: OpenCV could not encode the image as {suffix}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())


#: the text of every ``.mat`` header (116 bytes): SciPy writes the time of writing there, which
#: would make the same result differ from run to run
MAT_HEADER = b"MATLAB 5.0 MAT-file, written by the Floor-E pipeline".ljust(116)


def write_mat(path, variables: dict) -> None:
    """Write a MATLAB ``.mat`` file (version 5) holding ``variables``; the same variables give
    the same bytes (the header's text is fixed, not the time of writing)."""
    with atomic_path(path) as tmp:
        import scipy.io  # here, not at the top: most stages write no .mat and need not load it

        scipy.io.savemat(tmp, {k: np.asarray(v, dtype=np.float64) for k, v in variables.items()})
        with open(tmp, "r+b") as f:
            f.write(MAT_HEADER)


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


#: the largest image, in pixels, any reader decodes; a run sets it from the scene's
#: ``max_input_pixels`` (see :func:`set_max_input_pixels`). 50 MP holds a 48 MP phone's photograph.
MAX_INPUT_PIXELS = 50_000_000
#: the formats whose header gives the image size before decoding (so the limit can be checked)
_SIZED_FORMATS = "JPEG, PNG, BMP, WebP or TIFF"
#: libjpeg's warnings that mean the decoded pixels may not be the image that was written (even
#: "extraneous bytes before marker 0xd9", which some encoders' padding also causes, follows
#: damaged data: a file that gives it is refused rather than read with wrong pixels)
_JPEG_DAMAGE = ("Corrupt JPEG data", "Premature end of JPEG file", "Invalid JPEG file structure")
#: EXIF orientation -> what a viewer does to the stored pixels before showing them
_ORIENTATION = {
    2: "mirrored left-right", 3: "turned 180 degrees", 4: "mirrored top-bottom",
    5: "mirrored along the main diagonal", 6: "turned 90 degrees clockwise",
    7: "mirrored along the other diagonal", 8: "turned 90 degrees counter-clockwise",
}  # fmt: skip


def set_max_input_pixels(limit: int) -> None:
    """Set the largest image (in pixels) :func:`read_image` decodes in this process."""
    global MAX_INPUT_PIXELS
    MAX_INPUT_PIXELS = int(limit)


@contextlib.contextmanager
def _decoder_messages():
    """Collect what a C library writes to the process's stderr (file descriptor 2) inside the
    block: libjpeg reports damaged data there as warnings and still returns pixels."""
    captured: list[str] = []
    sys.stderr.flush()
    with tempfile.TemporaryFile() as buf:
        saved = os.dup(2)
        os.dup2(buf.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            buf.seek(0)
            captured.append(buf.read().decode("utf-8", errors="replace"))


#: the ISO base media file's brands of the image formats phones save by default
_HEIF_BRANDS = {b"heic": "HEIC", b"heix": "HEIC", b"heim": "HEIC", b"heis": "HEIC", b"hevc": "HEIC",
                b"mif1": "HEIF", b"msf1": "HEIF", b"avif": "AVIF", b"avis": "AVIF"}  # fmt: skip


def _container_format(data: bytes) -> str | None:
    """``"HEIC"``, ``"HEIF"`` or ``"AVIF"`` for a file in the ISO base media format (its first
    box ``ftyp``, ISO/IEC 14496-12) of one of those brands, else ``None``."""
    if len(data) < 16 or data[4:8] != b"ftyp":
        return None
    return _HEIF_BRANDS.get(bytes(data[8:12]))


def read_image(path, *, color: bool = True) -> np.ndarray:
    """Read an image as RGB uint8 ``(rows, cols, 3)`` (``color``) or grey ``(rows, cols)``,
    the way a viewer shows it.

    A JPEG's EXIF orientation is applied (phones store the pixels as the sensor read them and
    a tag that turns them; clicks are made on the turned image) and logged. 16-bit images are
    scaled by their bit depth (``v * 255 / 65535``, so 8-bit data stored as ``v * 257`` reads
    back exactly); an alpha channel is dropped.

    Raises
    ------
    InputFileError
        Missing, empty, truncated or damaged JPEG, undecodable, not a JPEG, PNG, BMP, WebP or
        TIFF, larger than :data:`MAX_INPUT_PIXELS` (checked from the header, before decoding),
        floating-point pixels, or (with ``color``) single-channel files.
    """
    path = Path(path)
    data = _require_file(path)
    size = image_size(path)
    if size is None:
        held = _container_format(data)
        if held is not None:
            raise InputFileError(
                f"{path}: a {held} image, which this pipeline does not read (OpenCV has no decoder for it); "
                f"export it as JPEG or PNG (expected {_SIZED_FORMATS})"
            )
        raise InputFileError(f"{path}: not an image this pipeline reads (expected {_SIZED_FORMATS}; or its header is damaged)")
    if size[0] * size[1] > MAX_INPUT_PIXELS:
        raise InputFileError(
            f"{path}: {size[0]} x {size[1]} = {size[0] * size[1] / 1e6:.1f} megapixels, more than "
            f"max_input_pixels = {MAX_INPUT_PIXELS} (a scene setting); shrink the image or raise the limit"
        )
    is_jpeg = data[:2] == b"\xff\xd8"
    if is_jpeg and b"\xff\xd9" not in data[-64:]:
        raise InputFileError(f"{path}: truncated JPEG (no end-of-image marker); re-export or re-copy the file")
    with _decoder_messages() as messages:
        # ANYDEPTH keeps 16 bits; any flag but IMREAD_UNCHANGED applies the EXIF orientation
        arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
    text = messages[0] if messages else ""
    damage = [line for line in text.splitlines() if line.startswith(_JPEG_DAMAGE)]
    if damage:
        raise InputFileError(f"{path}: damaged JPEG data ({damage[0].strip()}); re-export or re-copy the file")
    if text.strip():
        sys.stderr.write(text)  # other decoder messages (a libpng warning) stay in the log
    if arr is None:
        raise InputFileError(f"{path}: not an image OpenCV can decode (expected {_SIZED_FORMATS})")
    if arr.dtype == np.uint16:
        arr = ((arr.astype(np.uint32) * 255 + 32767) // 65535).astype(np.uint8)
    elif arr.dtype != np.uint8:
        raise InputFileError(f"{path}: {arr.dtype} pixels; expected 8- or 16-bit integer pixels")
    orientation = exif_orientation(data) if is_jpeg else 1
    if orientation != 1:
        log.info("%s: read as a viewer shows it (EXIF orientation %d: stored pixels %s)", path, orientation, _ORIENTATION[orientation])
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    if arr.ndim == 2:
        if color:
            raise InputFileError(f"{path}: single-channel image; this stage needs a colour (RGB) image")
        return arr
    alpha = arr.shape[2] == 4  # the decoder drops it; should one keep it, it is dropped here
    if color:
        return cv2.cvtColor(arr, cv2.COLOR_BGRA2RGB if alpha else cv2.COLOR_BGR2RGB)
    return cv2.cvtColor(arr, cv2.COLOR_BGRA2GRAY if alpha else cv2.COLOR_BGR2GRAY)


_BOMS = ((b"\xef\xbb\xbf", "utf-8-sig"), (b"\xff\xfe\x00\x00", "utf-32"), (b"\x00\x00\xfe\xff", "utf-32"),
         (b"\xff\xfe", "utf-16"), (b"\xfe\xff", "utf-16"))  # fmt: skip


def _decode_text(path: Path, data: bytes) -> str:
    """Text of a file a spreadsheet or an editor wrote: UTF-8 (with or without a byte-order
    mark), or UTF-16/32 with one (a spreadsheet's "Unicode text" export)."""
    for bom, encoding in _BOMS:
        if data.startswith(bom):
            try:
                return data.decode(encoding)
            except UnicodeDecodeError as err:
                raise InputFileError(f"{path}: starts like {encoding.upper()} text but is not ({err.reason})") from None
    if b"\x00" in data[:200]:
        raise InputFileError(f"{path}: looks like UTF-16 text without a byte-order mark; save it as UTF-8 (CSV UTF-8)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputFileError(
            f"{path}: not UTF-8 text (byte {data[err.start]:#04x} at offset {err.start}, perhaps Latin-1 or Windows-1252); "
            "save it as UTF-8 (CSV UTF-8)"
        ) from None


def read_csv_table(path, columns: tuple[str, ...]) -> np.ndarray:
    """Read a headed CSV file and return the named ``columns`` as a float64 ``(N, len(columns))``.

    Comma-, semicolon- or tab-separated (the separator is the header's); with semicolons or
    tabs a decimal comma (``12,5``, a European spreadsheet's export) is read as a decimal point.
    UTF-8, UTF-16 or UTF-32 (see :func:`_decode_text`). Blank lines are skipped; line numbers in
    messages are the file's own.

    Raises
    ------
    InputFileError
        When the text cannot be decoded, a column is missing, a row has the wrong number of
        fields, or a value is not a finite number; the message names the file, line and column.
    """
    path = Path(path)
    text = _decode_text(path, _require_file(path))
    numbered = [(k, line) for k, line in enumerate(text.splitlines(), start=1) if line.strip()]
    if not numbered:
        raise InputFileError(f"{path}: no header line; expected columns {','.join(columns)}")
    head = numbered[0][1]
    # the separator that makes the header hold the columns (quotes respected), else the most
    # frequent one: a semicolon file's quoted note with commas is still a semicolon file
    candidates = sorted((",", ";", "\t"), key=lambda c: -head.count(c))
    sep = next(
        (c for c in candidates if set(columns) <= {h.strip() for h in next(csv.reader([head], delimiter=c))}), candidates[0]
    )
    decimal_comma = sep != ","
    rows_iter = csv.reader((line for _, line in numbered), delimiter=sep)
    header = [h.strip() for h in next(rows_iter)]
    missing = [c for c in columns if c not in header]
    if missing:
        shown = sep.join(header) if len(head) <= 200 else head[:200] + "..."
        raise InputFileError(
            f"{path}: missing column(s) {', '.join(missing)}; expected a header with {','.join(columns)}, "
            f"found {shown!r}"
        )
    idx = [header.index(c) for c in columns]
    rows = []
    for (lineno, _), fields in zip(numbered[1:], rows_iter):
        if len(fields) != len(header):
            raise InputFileError(f"{path}: line {lineno} has {len(fields)} fields; the header has {len(header)}")
        row = []
        for c, i in zip(columns, idx):
            field = fields[i].strip()
            try:
                v = float(field.replace(",", ".") if decimal_comma else field)
            except ValueError:
                raise InputFileError(f"{path}: line {lineno}, column {c}: {field[:40]!r} is not a number") from None
            if not math.isfinite(v):
                raise InputFileError(f"{path}: line {lineno}, column {c}: {field!r} is not a finite number")
            row.append(v)
        rows.append(row)
    return np.asarray(rows, dtype=np.float64).reshape(-1, len(columns))


def read_json(path) -> dict:
    path = Path(path)
    try:
        return json.loads(_require_file(path))
    except json.JSONDecodeError as err:
        raise InputFileError(f"{path}: not valid JSON ({err})") from None


#: the most values a YAML file may expand to through its aliases (``*name``): a config holds a
#: few hundred; an alias "bomb" (aliases of aliases) expands to billions from a few lines
MAX_YAML_VALUES = 100_000


class _StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping (YAML leaves it to the
    reader; PyYAML keeps the last silently). Keys merged in with ``<<`` may be overridden."""


def _no_duplicate_keys(loader, node, deep=False):
    seen: dict = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = loader.construct_object(key_node, deep=True)
        try:
            known = key in seen
        except TypeError:  # an unhashable key: the constructor below says so
            continue
        first = seen.setdefault(key, key_node.start_mark.line)
        if known:
            raise yaml.constructor.ConstructorError(
                None, None, f"key {key!r} is given twice (first on line {first + 1}); keep one", key_node.start_mark
            )
    return loader.construct_mapping(node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _no_duplicate_keys)

if hasattr(yaml, "CSafeLoader"):  # PyYAML built with libyaml: its parser in C, the same constructors

    class _FastStrictLoader(yaml.CSafeLoader):
        """:class:`_StrictLoader` on libyaml's parser, ten times faster on a config (every
        Snakemake start reads one). A file it refuses is read again by :class:`_StrictLoader`,
        whose messages say where and what."""

    _FastStrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _no_duplicate_keys)
else:  # pragma: no cover - PyYAML without libyaml
    _FastStrictLoader = None


def _expanded_size(node, memo: dict) -> int:
    """How many values ``node`` stands for with every alias expanded (shared nodes counted at
    each use), without expanding them."""
    if id(node) in memo:
        return memo[id(node)]
    memo[id(node)] = 1  # a recursive alias counts once
    if isinstance(node, yaml.MappingNode):
        n = 1 + sum(_expanded_size(k, memo) + _expanded_size(v, memo) for k, v in node.value)
    elif isinstance(node, yaml.SequenceNode):
        n = 1 + sum(_expanded_size(v, memo) for v in node.value)
    else:
        n = 1
    memo[id(node)] = n
    return n


def read_yaml(path, *, what: str = "YAML") -> dict:
    """Read a YAML mapping safely: no Python objects, no key given twice, at most
    :data:`MAX_YAML_VALUES` values after alias expansion. An empty file is an empty mapping.

    Raises
    ------
    InputFileError
        Naming the file and the line, for a syntax error (a tab in the indentation among
        them), a duplicate key, an alias expansion over the cap or a top level that is not a
        mapping.
    """
    path = Path(path)
    raw = path.read_bytes() if path.is_file() else _require_file(path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputFileError(f"{path}: not UTF-8 text (byte {raw[err.start]:#04x} at offset {err.start}); save it as UTF-8") from None
    if _FastStrictLoader is not None:
        try:
            return _constructed(_FastStrictLoader(text), path, what)
        except InputFileError:
            pass  # read again below, so that every message is the one PyYAML's own parser gives
    return _constructed(_StrictLoader(text), path, what)


def _constructed(loader, path: Path, what: str) -> dict:
    """The mapping ``loader`` reads from ``path``'s text, or :class:`InputFileError`."""
    loader.name = str(path)
    try:
        node = loader.get_single_node()
        if node is not None and _expanded_size(node, {}) > MAX_YAML_VALUES:
            raise InputFileError(
                f"{path}: its aliases (*name) expand to more than {MAX_YAML_VALUES} values; a config holds a few hundred"
            )
        data = None if node is None else loader.construct_document(node)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"{path}, line {mark.line + 1}, column {mark.column + 1}" if mark is not None else str(path)
        problem = getattr(err, "problem", None) or str(err)
        context = getattr(err, "context", None)
        msg = f"{where}: not valid {what}: {problem}" + (f" ({context})" if context else "")
        if "'\\t'" in problem:
            msg += "; YAML does not allow tabs in indentation: indent with spaces"
        raise InputFileError(msg) from None
    finally:
        loader.dispose()
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise InputFileError(f"{path}: expected a mapping of keys at the top level, got a {type(data).__name__}")
    return data


def read_mat(path) -> dict:
    """Read a ``.mat`` file's variables (no MATLAB objects, nothing executed)."""
    path = Path(path)
    _require_file(path)
    import scipy.io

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
    """A label image written by :func:`write_labels`, as int32 (0 = background)."""
    path = Path(path)
    arr = cv2.imdecode(np.frombuffer(_require_file(path), np.uint8), cv2.IMREAD_UNCHANGED)
    if arr is None or arr.ndim != 2:
        raise InputFileError(f"{path}: expected a single-channel label PNG")
    return arr.astype(np.int32)
