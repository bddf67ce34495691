"""Real-world input read as a user means it, or refused with the file, line or key: photographs
with an EXIF orientation, damaged JPEGs, 16-bit and oversized images, spreadsheet exports,
hand-written YAML, paths relative to the config file, the run lock and content fingerprints."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from pipeline import io
from pipeline.errors import ConfigError, FolderBusyError, InputFileError
from pipeline.workflow.configfiles import read_config
from pipeline.workflow.fingerprints import Fingerprints, sha256_of
from pipeline.workflow.lock import hold_folder
from pipeline.workflow.plan import _missing_hint
from pipeline.workflow.registry import load_config
from tests.conftest import folder_held_by_another_process, jpeg_with_orientation, png_header_only

MINIMAL = {"scenes": {"s": {"source": "synthetic"}}}


def _smooth_image(rng, h=48, w=64) -> np.ndarray:
    img = cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), (0, 0), 2)
    img[: h // 4, : w // 3] = (250, 20, 20)  # a corner no symmetry maps onto itself
    return img


#: what a viewer does to the stored pixels S for each EXIF orientation (EXIF 2.3, CIPA DC-008,
#: tag 0x0112: 1 = row 0 at the top, column 0 at the left; 6 = turned 90 degrees clockwise ...)
DISPLAY = {
    1: lambda s: s,
    2: lambda s: s[:, ::-1],
    3: lambda s: s[::-1, ::-1],
    4: lambda s: s[::-1],
    5: lambda s: s.swapaxes(0, 1),
    6: lambda s: np.rot90(s, -1),
    7: lambda s: np.rot90(s, 2).swapaxes(0, 1),
    8: lambda s: np.rot90(s, 1),
}
#: the stored pixels that display as the image A (each display map inverted)
STORE = {1: DISPLAY[1], 2: DISPLAY[2], 3: DISPLAY[3], 4: DISPLAY[4], 5: DISPLAY[5], 6: DISPLAY[8], 7: DISPLAY[7], 8: DISPLAY[6]}


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_gives_the_image_a_viewer_shows(tmp_path, rng, orientation):
    shown = _smooth_image(rng)
    stored = np.ascontiguousarray(STORE[orientation](shown))
    ok, buf = cv2.imencode(".jpg", stored[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 100])
    path = tmp_path / "phone.jpg"
    path.write_bytes(jpeg_with_orientation(buf.tobytes(), orientation))
    got = io.read_image(path)
    assert got.shape == shown.shape
    assert np.abs(got.astype(int) - shown).mean() < 2.0  # JPEG at quality 100
    if orientation != 1:  # the stored pixels themselves are not what is shown
        assert stored.shape != shown.shape or np.abs(stored.astype(int) - shown).mean() > 20


def test_a_damaged_jpeg_is_refused(tmp_path, rng):
    ok, buf = cv2.imencode(".jpg", cv2.GaussianBlur(rng.integers(0, 256, (240, 320, 3), dtype=np.uint8), (0, 0), 3))
    data = bytearray(buf.tobytes())
    data[len(data) // 3 : len(data) // 3 + 1000] = bytes(1000)  # a run of zeroed bytes, end marker intact
    path = tmp_path / "floor2.jpg"
    path.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match=r"floor2\.jpg: damaged JPEG data \(Corrupt JPEG data"):
        io.read_image(path)


def test_16_bit_images_are_scaled_by_their_bit_depth(tmp_path, rng):
    img8 = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    img8[0, 0] = (0, 128, 255)  # a min-max stretch would change these
    img8[1:] = np.clip(img8[1:], 40, 200)
    cv2.imwrite(str(tmp_path / "deep.png"), (img8[..., ::-1].astype(np.uint16) * 257))
    np.testing.assert_array_equal(io.read_image(tmp_path / "deep.png"), img8)  # v * 257 -> v exactly
    grey = (np.arange(256, dtype=np.uint16) * 257).reshape(16, 16)
    cv2.imwrite(str(tmp_path / "grey16.png"), grey)
    np.testing.assert_array_equal(io.read_image(tmp_path / "grey16.png", color=False), grey // 257)


def test_tiff_reads_like_png_and_float_pixels_are_refused(tmp_path, rng):
    img = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "a.tiff"), img[..., ::-1])
    np.testing.assert_array_equal(io.read_image(tmp_path / "a.tiff"), img)
    cv2.imwrite(str(tmp_path / "f.tiff"), img.astype(np.float32))
    with pytest.raises(InputFileError, match=r"f\.tiff: float32 pixels; expected 8- or 16-bit"):
        io.read_image(tmp_path / "f.tiff")


def test_an_image_over_the_pixel_limit_is_refused_from_its_header(tmp_path, monkeypatch):
    path = tmp_path / "huge.png"
    png_header_only(path, 32000, 32000)
    monkeypatch.setattr(io, "MAX_INPUT_PIXELS", 50_000_000)
    with pytest.raises(InputFileError, match=r"huge\.png: 32000 x 32000 = 1024\.0 megapixels, more than max_input_pixels"):
        io.read_image(path)


def test_an_unsized_format_is_refused(tmp_path):
    (tmp_path / "a.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes(16))
    with pytest.raises(InputFileError, match=r"a\.pgm: not an image this pipeline reads"):
        io.read_image(tmp_path / "a.pgm")


@pytest.mark.parametrize("brand, named", [(b"heic", "HEIC"), (b"mif1", "HEIF"), (b"avif", "AVIF")])
def test_a_phones_heic_or_avif_renamed_jpg_is_named_for_what_it_holds(tmp_path, brand, named):
    """The file begins with an ISO base media ``ftyp`` box (ISO/IEC 14496-12: a 32-bit size,
    ``ftyp``, the major brand, a minor version, compatible brands), as a phone writes it."""
    import struct

    path = tmp_path / "floor1.jpg"
    path.write_bytes(struct.pack(">I4s4sI4s", 20, b"ftyp", brand, 0, brand) + bytes(200))
    with pytest.raises(InputFileError, match=rf"floor1\.jpg: a {named} image, which this pipeline does not read .* export it as JPEG or PNG"):
        io.read_image(path)


# ------------------------------------------------------------------------------------ CSV


COLS = ("x1", "y1", "x2", "y2")


@pytest.mark.parametrize(
    "encode",
    [
        lambda t: t.encode("utf-8-sig"),
        lambda t: t.encode("utf-16"),  # with a byte-order mark, as spreadsheets write it
        lambda t: t.encode("utf-32"),
    ],
    ids=["utf-8 bom", "utf-16", "utf-32"],
)
def test_spreadsheet_encodings_are_decoded(tmp_path, encode):
    p = tmp_path / "pairs.csv"
    p.write_bytes(encode("x1\ty1\tx2\ty2\r\n1.5\t2\t3\t4\r\n"))  # "Unicode text": tab-separated
    np.testing.assert_array_equal(io.read_csv_table(p, COLS), [[1.5, 2, 3, 4]])


def test_semicolons_and_decimal_commas_are_read(tmp_path):
    p = tmp_path / "pairs.csv"
    p.write_text("x1;y1;x2;y2\n12,5;2;3,25;4\n")
    np.testing.assert_array_equal(io.read_csv_table(p, COLS), [[12.5, 2, 3.25, 4]])


def test_the_separator_is_the_one_that_gives_the_columns(tmp_path):
    p = tmp_path / "pairs.csv"
    p.write_text('x1;y1;x2;y2;"note, with, commas"\n12,5;2;3,25;4;a\n')  # more commas than semicolons
    np.testing.assert_array_equal(io.read_csv_table(p, COLS), [[12.5, 2, 3.25, 4]])
    p.write_text('"x1 (px; left)",x1,y1,x2,y2\n0,1,2,3,4\n')  # a semicolon inside a quoted name
    np.testing.assert_array_equal(io.read_csv_table(p, COLS), [[1, 2, 3, 4]])


@pytest.mark.parametrize(
    "data, message",
    [
        ("x1,y1,x2,y2 é\n1,2,3,4\n".encode("latin-1"), r"not UTF-8 text \(byte 0xe9 at offset 12"),
        ("x1,y1,x2,y2\n1,2,3,4\n".encode("utf-16-le"), "UTF-16 text without a byte-order mark"),
    ],
    ids=["latin-1", "utf-16 without bom"],
)
def test_other_encodings_are_named(tmp_path, data, message):
    p = tmp_path / "pairs.csv"
    p.write_bytes(data)
    with pytest.raises(InputFileError, match=message):
        io.read_csv_table(p, COLS)


def test_line_numbers_count_blank_lines(tmp_path):
    p = tmp_path / "pairs.csv"
    p.write_text("x1,y1,x2,y2\n\n1,2,3,4\n\n\n5,oops,7,8\n")
    with pytest.raises(InputFileError, match=r"pairs\.csv: line 6, column y1: 'oops' is not a number"):
        io.read_csv_table(p, COLS)


# ----------------------------------------------------------------------------------- YAML


@pytest.mark.parametrize(
    "text, message",
    [
        ("a: 1\nb: 2\na: 3\n", r"my\.yaml, line 3, column 1: not valid YAML: key 'a' is given twice \(first on line 1\)"),
        ("a:\n\tb: 1\n", r"my\.yaml, line 2, column 1: .*indent with spaces"),
        ("a: {b: 1, b: 2}\n", r"my\.yaml, line 1, column 11: not valid YAML: key 'b' is given twice"),
        ("- a\n- b\n", "expected a mapping of keys at the top level, got a list"),
        (
            "a: &a [1,2,3,4,5,6,7,8,9,10]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b,*b]\n"
            "d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c,*c]\ne: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d,*d]\n",
            "aliases .* expand to more than 100000 values",
        ),
    ],
    ids=["duplicate key", "tab", "same-line duplicate", "list", "alias bomb"],
)
def test_bad_yaml_names_the_file_and_line(tmp_path, text, message):
    p = tmp_path / "my.yaml"
    p.write_text(text)
    with pytest.raises(InputFileError, match=message) as err:
        io.read_yaml(p)
    assert str(err.value).startswith(str(p))


@pytest.mark.skipif(io._FastStrictLoader is None, reason="PyYAML without libyaml")
@pytest.mark.parametrize(
    "text",
    [
        "a: 1\nb: [1, 2.5, -3e2, .inf, null, ~, yes, off, 0x1f, 0o17, 2026-12-22]\n",
        "base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  x: 3\n",
        "s: 'a: b'\nt: \"\\u00e9\\t\"\nu: |\n  two\n  lines\nv: >\n  folded\n  text\n",
        "? [1, 2]\n: complex key\n",
        "",
    ],
    ids=["scalars", "merge", "strings", "complex key", "empty"],
)
def test_yaml_reads_the_same_on_libyamls_parser_and_pyyamls(tmp_path, text):
    """A config is parsed by libyaml where PyYAML has it, and refusals are read again by PyYAML's
    own parser; both give the same data (provenance: PyYAML's two parsers, one constructor)."""
    p = tmp_path / "c.yaml"
    p.write_text(text)
    try:
        pure = io._constructed(io._StrictLoader(text), p, "YAML")
    except InputFileError as err:  # refused: by libyaml's parser as well, with PyYAML's message
        with pytest.raises(InputFileError):
            io._constructed(io._FastStrictLoader(text), p, "YAML")
        with pytest.raises(InputFileError) as fast:
            io.read_yaml(p)
        assert str(fast.value) == str(err)
        return
    assert io.read_yaml(p) == pure == io._constructed(io._FastStrictLoader(text), p, "YAML")


def test_the_projects_yaml_files_read_the_same_on_both_parsers():
    """config.yaml and the profiles, through libyaml and through PyYAML's own parser."""
    root = Path(__file__).resolve().parents[1]
    files = [root / "config.yaml", *sorted(root.glob("profiles/**/*.yaml"))]
    for p in files:
        text = p.read_text(encoding="utf-8")
        assert io.read_yaml(p) == io._constructed(io._StrictLoader(text), p, "YAML"), p


def test_yaml_merge_keys_may_be_overridden(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  x: 3\n")
    assert io.read_yaml(p) == {"base": {"x": 1, "y": 2}, "other": {"x": 3, "y": 2}}


def test_an_alias_bomb_inside_a_key_is_refused_before_validation(tmp_path):
    bomb = "\n".join(f"l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * 9)}]" for k in range(1, 9))
    p = tmp_path / "c.yaml"
    p.write_text(f"l0: &l0 [x]\n{bomb}\nscenes: {{s: {{source: synthetic}}}}\nhomography: {{refine: *l8}}\n")
    with pytest.raises(InputFileError, match="expand to more than"):
        read_config([p])


@pytest.mark.parametrize(
    "patch, key, fragment",
    [
        ({"worksheet": {"min_area_px": True}}, "worksheet.min_area_px", "expected a number, got the boolean true"),
        ({"homography": {"refine": 1}}, "homography.refine", "expected a boolean (true or false)"),
        ({"homography": {"refine": "yes"}}, "homography.refine", "expected a boolean (true or false)"),
        ({"scenes": {"s": {"source": "synthetic", "seed": True}}}, "scenes.s.seed", "expected a number, got the boolean true"),
        ({"calibration": {"images_glob": "/home/me/photos/*.jpg"}}, "calibration.images_glob", "expected a pattern inside the scene folder"),
        ({"calibration": {"images_glob": "../other/*.jpg"}}, "calibration.images_glob", "expected a pattern inside the scene folder"),
    ],
)
def test_strict_values_name_the_key(patch, key, fragment):
    with pytest.raises(ConfigError) as err:
        load_config({**MINIMAL, **patch}, "c.yaml")
    assert f"  {key}: {fragment}" in str(err.value)


def test_a_huge_bad_value_is_echoed_short():
    with pytest.raises(ConfigError) as err:
        load_config({**MINIMAL, "homography": {"refine": ["x" * 10_000] * 10_000}}, "c.yaml")
    assert len(str(err.value)) < 600


# ------------------------------------------------------------------ config files and paths


def test_a_relative_scene_path_is_taken_from_the_config_files_folder(tmp_path, monkeypatch):
    (tmp_path / "project" / "photos").mkdir(parents=True)
    cfg = tmp_path / "project" / "my.yaml"
    cfg.write_text("scenes:\n  mine: {source: folder, path: photos}\n")
    monkeypatch.chdir(tmp_path)  # not the config's folder
    assert read_config([cfg]).scenes["mine"].path == (tmp_path / "project" / "photos").resolve()


def test_a_scene_path_may_start_with_the_home_folder(tmp_path, monkeypatch):
    (tmp_path / "photos").mkdir()
    monkeypatch.setenv("HOME", str(tmp_path))
    cfg = tmp_path / "c.yaml"
    cfg.write_text("scenes:\n  mine: {source: folder, path: ~/photos}\n")
    assert read_config([cfg]).scenes["mine"].path == (tmp_path / "photos").resolve()


def test_a_missing_folder_says_how_relative_paths_are_read(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("scenes:\n  mine: {source: folder, path: nowhere}\n")
    with pytest.raises(ConfigError, match=r"scenes\.mine\.path: folder .*nowhere' does not exist \(a relative path is taken from the config file's folder"):
        read_config([cfg])


def test_a_bad_override_is_blamed_on_the_command_line(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(MINIMAL))
    with pytest.raises(ConfigError) as err:
        read_config([cfg], {"homography": {"refine": "perhaps"}})
    assert str(err.value).startswith(f"--config (homography) over {cfg}:")
    cfg.write_text(yaml.safe_dump({**MINIMAL, "warps": {"keep_frame": "sometimes"}}))
    with pytest.raises(ConfigError) as err:  # the file's own error stays the file's
        read_config([cfg], {"homography": {"refine": True}})
    assert str(err.value).startswith(f"{cfg}:") and "warps.keep_frame" in str(err.value)


def test_the_config_check_names_file_and_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenes:\n  s: {source: synthetic}\nhomography:\n  refine: true\n  refine: false\n")
    proc = subprocess.run([sys.executable, "-m", "pipeline.workflow.check", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 1
    assert f"{bad}" in proc.stderr and "line 5, column 3" in proc.stderr and "key 'refine' is given twice (first on line 4)" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "pipeline.workflow.check", str(tmp_path / "nope.yaml")], capture_output=True, text=True)
    assert proc.returncode == 1 and "nope.yaml: file not found" in proc.stderr


def test_missing_files_get_a_hint(tmp_path):
    (tmp_path / "floor1.JPG").write_bytes(b"x")
    (tmp_path / "floor6.jpeg").write_bytes(b"x")
    assert _missing_hint(tmp_path / "floor1.jpg", tmp_path) == "floor1.jpg (there is floor1.JPG: file names are case-sensitive)"
    assert _missing_hint(tmp_path / "floor6.jpg", tmp_path) == (
        "floor6.jpg (there is floor6.jpeg: rename it floor6.jpg; an image is read by what it holds, whatever its name ends with)"
    )
    (tmp_path / "floor2_floor3.cvs").write_bytes(b"x")
    assert _missing_hint(tmp_path / "floor2_floor3.csv", tmp_path) == "floor2_floor3.csv (did you mean floor2_floor3.cvs?)"
    assert _missing_hint(tmp_path / "check[0-9]*.jpg", tmp_path) == "check[0-9]*.jpg (no file matches this pattern)"
    # a file the scene needs as well is no misspelling of the missing one
    (tmp_path / "floor7.jpg").write_bytes(b"x")
    required = frozenset(str(tmp_path / n) for n in ("floor3.jpg", "floor6.jpg", "floor7.jpg"))
    assert _missing_hint(tmp_path / "floor3.jpg", tmp_path) == "floor3.jpg (did you mean floor7.jpg?)"
    assert _missing_hint(tmp_path / "floor3.jpg", tmp_path, required=required) == "floor3.jpg"
    (tmp_path / "floor3.jgp").write_bytes(b"x")  # its own name misspelt is still suggested
    assert _missing_hint(tmp_path / "floor3.jpg", tmp_path, required=required) == "floor3.jpg (did you mean floor3.jgp?)"
    # a format that is not read (a phone's HEIC, a spreadsheet's own) says what to save it as
    (tmp_path / "left.HEIC").write_bytes(b"x")
    assert _missing_hint(tmp_path / "left.jpg", tmp_path) == (
        "left.jpg (there is left.HEIC, a format the pipeline does not read: save it as JPEG or PNG, named left.jpg)"
    )
    (tmp_path / "floor6_world.xlsx").write_bytes(b"x")
    assert _missing_hint(tmp_path / "floor6_world.csv", tmp_path, "objects.world: board") == (
        "floor6_world.csv (there is floor6_world.xlsx, a format the pipeline does not read: save it as CSV text, "
        "named floor6_world.csv; or set objects.world: board)"
    )


# ------------------------------------------------------------------ fingerprints and lock


def test_fingerprints_follow_content_not_mtime(tmp_path):
    f = tmp_path / "floor2.jpg"
    f.write_bytes(b"first")
    st = f.stat()
    prints = Fingerprints(tmp_path)
    first = prints.of(f)
    assert first == sha256_of(f)
    f.write_bytes(b"other")
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns - 10**9))  # replaced by an older file (cp -p)
    assert prints.of(f) != first
    prints.save()
    cached = json.loads((tmp_path / ".snakemake" / "floore-fingerprints.json").read_text())
    assert cached[str(f.resolve())]["sha256"] == sha256_of(f)
    assert prints.of(tmp_path / "absent.jpg") is None


def test_a_second_run_is_refused_while_one_holds_the_folder(tmp_path):
    with folder_held_by_another_process(tmp_path) as pid:
        with pytest.raises(FolderBusyError, match=rf"another run \(process {pid}\) is building in this folder"):
            hold_folder(tmp_path)
    hold_folder(tmp_path)  # released when the holder ended


def test_blueprints_are_reproducible(tmp_path):
    import rerun.chunk as rrc

    from pipeline.record import save_run_blueprint

    def content(path):
        reader = rrc.RrdReader(path)
        out = []
        for chunk in reader.stream(store=reader.blueprints()[0]):
            batch = chunk.to_record_batch()
            cols = {n: batch.column(n).to_pylist() for n in batch.schema.names if n not in ("rerun.controls.RowId", "log_time")}
            out.append((chunk.entity_path, json.dumps(cols, sort_keys=True, default=str)))
        return sorted(out)

    for name in ("a", "b"):
        save_run_blueprint(tmp_path / f"{name}.rbl", ["scene", "homography", "warps"])
    assert content(tmp_path / "a.rbl") == content(tmp_path / "b.rbl")


def test_a_target_after_configfile_is_named_as_one(tmp_path, monkeypatch):
    """Snakemake reads every word after --configfile as a config file: one of the run's own
    outputs there (a metrics JSON, which is valid YAML) is refused as a likely target, instead
    of its keys being reported as unknown config keys; a config file elsewhere is read."""
    monkeypatch.chdir(tmp_path)
    metrics = tmp_path / "results" / "s" / "metrics" / "heights.json"
    metrics.parent.mkdir(parents=True)
    metrics.write_text('{"objects": []}')
    cfg = tmp_path / "my.yaml"
    cfg.write_text("scenes:\n  s:\n    source: synthetic\n")
    with pytest.raises(InputFileError, match=r"heights.json: read as a config file, since it follows --configfile; if it is a target"):
        read_config([cfg, Path("results/s/metrics/heights.json")], command_line=True)
    with pytest.raises(InputFileError, match=r"notes.txt: read as a config file.*a config file ends with .yaml, .yml, .json"):
        read_config([cfg, tmp_path / "notes.txt"], command_line=True)
    assert list(read_config([cfg], command_line=True).scenes) == ["s"]
    # a config in a folder named results (the project's own, below the working folder) is read
    project = tmp_path / "results" / "proj"
    project.mkdir(parents=True)
    (project / "config.yaml").write_text(cfg.read_text())
    assert list(read_config([project / "config.yaml"]).scenes) == ["s"]
    assert list(read_config([Path("results/proj/config.yaml")], command_line=True).scenes) == ["s"]


def test_points_outside_an_image_that_fit_it_turned_name_the_exif_tag():
    """Clicks made on a phone photograph's stored pixels (a tool that ignores its EXIF
    orientation) lie outside the turned image the pipeline reads, and fit it turned a quarter
    turn: the refusal says so. A point outside either way gets the plain message."""
    import numpy as np

    from pipeline.errors import InputFileError
    from pipeline.vision.correspondences import check_point_set

    stored = np.array([[100.0, 600.0], [400.0, 50.0], [50.0, 300.0], [470.0, 620.0]])  # in a 480 x 640 (w x h) image
    with pytest.raises(InputFileError, match=r"c.csv: image point on line 2 \(100, 600\) lies outside the 640 x 480 image; "
                       r".*every point would fit the photograph turned a quarter turn \(480 x 640\): are each point's x and y "
                       r"exchanged .*EXIF orientation tag"):  # fmt: skip
        check_point_set(stored, source="c.csv", what="image", image_shape=(480, 640, 3))
    far = np.vstack([stored, [[700.0, 700.0]]])
    with pytest.raises(InputFileError, match=r"lies outside the 640 x 480 image; expected 0 <= x < 640, 0 <= y < 480$"):
        check_point_set(far, source="c.csv", what="image", image_shape=(480, 640, 3))


def test_only_a_refusal_removes_what_later_stages_built(tmp_path, monkeypatch):
    """After a run, the outputs built from a job that refused its inputs (its log ends with the
    entry point's ERROR line) are removed where they are older than the run; a job killed
    without that line, and outputs built in the run itself, keep theirs."""
    import time

    from pipeline.workflow import plan, registry
    from pipeline.workflow.stale import remove_stale_outputs

    class Plan:  # homography and overhead read correspondences; metrics_table reads both
        readers = {("correspondences", "s"): {("homography", "s")}, ("homography", "s"): {("metrics_table", "s")},
                   ("overhead", "s"): {("metrics_table", "s")}, ("metrics_table", "s"): set()}  # fmt: skip
        downstream = plan.Plan.downstream  # the plan's own walk over these readers
        stages = registry.stages()

        def job_outputs(self, stage, scene):
            return [f"results/{scene}/{stage}.out"]

    monkeypatch.chdir(tmp_path)
    (tmp_path / "results" / "s").mkdir(parents=True)
    (tmp_path / "logs" / "s").mkdir(parents=True)
    for stage in ("homography", "metrics_table"):
        (tmp_path / "results" / "s" / f"{stage}.out").write_text("earlier run")
    old = time.time() - 100
    for stage in ("homography", "metrics_table"):
        os.utime(tmp_path / "results" / "s" / f"{stage}.out", (old, old))
    started = time.time() - 10
    log = tmp_path / "logs" / "s" / "correspondences.log"
    log.write_text("2026-12-22 10:00:00 correspondences INFO start (scene s)\n")  # killed: no ERROR line
    assert remove_stale_outputs(Plan(), started) == []
    log.write_text(log.read_text() + "ERROR correspondences: floor2_floor3.csv: at least 4 pairs are needed\n")
    assert remove_stale_outputs(Plan(), started) == ["results/s/homography.out", "results/s/metrics_table.out"]
    assert not list((tmp_path / "results" / "s").iterdir())
    # an output rebuilt in this run (newer than its start) stays
    (tmp_path / "results" / "s" / "homography.out").write_text("this run")
    assert remove_stale_outputs(Plan(), started) == []
