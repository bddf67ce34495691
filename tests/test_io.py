"""Reading the scene folder: images and CSV correspondences, with errors that name the file."""

from __future__ import annotations

import re

import numpy as np
import pytest

from pipeline import io
from pipeline.errors import InputFileError
from pipeline.vision.correspondences import PAIR_COLUMNS, check_pairs


@pytest.fixture
def jpeg(tmp_path, rng):
    path = tmp_path / "img.jpg"
    io.write_image(path, rng.integers(0, 255, size=(40, 50, 3), dtype=np.uint8), jpeg_quality=90)
    return path


def test_image_round_trip_png_is_exact(tmp_path, rng):
    img = rng.integers(0, 255, size=(20, 30, 3), dtype=np.uint8)
    io.write_image(tmp_path / "a.png", img)
    np.testing.assert_array_equal(io.read_image(tmp_path / "a.png"), img)


def test_rgb_order_is_kept(tmp_path):
    img = np.zeros((4, 4, 3), np.uint8)
    img[..., 0] = 255  # pure red in RGB
    io.write_image(tmp_path / "r.png", img)
    import cv2

    bgr = cv2.imread(str(tmp_path / "r.png"))
    assert bgr[0, 0].tolist() == [0, 0, 255]


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p, j: None, "file not found"),
        (lambda p, j: p.write_bytes(b""), "empty"),
        (lambda p, j: p.write_bytes(j.read_bytes()[: len(j.read_bytes()) // 2]), "truncated JPEG"),
        (lambda p, j: p.write_text("not an image at all"), "not an image"),
    ],
    ids=["missing", "zero bytes", "truncated", "not an image"],
)
def test_bad_images_name_the_file(tmp_path, jpeg, make, message):
    bad = tmp_path / "floor2.jpg"
    make(bad, jpeg)
    with pytest.raises(InputFileError, match=message) as err:
        io.read_image(bad)
    assert str(bad) in str(err.value)


def test_grey_image_where_colour_is_needed(tmp_path):
    io.write_image(tmp_path / "g.png", np.zeros((10, 10), np.uint8))
    with pytest.raises(InputFileError, match="single-channel"):
        io.read_image(tmp_path / "g.png")
    assert io.read_image(tmp_path / "g.png", color=False).shape == (10, 10)


def _csv(tmp_path, text):
    p = tmp_path / "floor2_floor3.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, message",
    [
        ("x1,y1,x2\n1,2,3\n", "missing column(s) y2"),
        ("x1,y1,x2,y2\n1,2,3\n", "line 2 has 3 fields"),
        ("x1,y1,x2,y2\n1,2,nan,4\n", "not a finite number"),
        ("x1,y1,x2,y2\n1,2,abc,4\n", "'abc' is not a number"),
        ("", "empty"),
    ],
)
def test_bad_csv_names_file_line_and_column(tmp_path, text, message):
    p = _csv(tmp_path, text)
    with pytest.raises(InputFileError, match=re.escape(message)) as err:
        io.read_csv_table(p, PAIR_COLUMNS)
    assert str(p) in str(err.value)


GOOD = np.array([[10, 10, 12, 11], [100, 12, 104, 15], [95, 90, 99, 95], [12, 85, 15, 88], [50, 50, 53, 52]], float)


def test_good_pairs_pass():
    p1, p2 = check_pairs(GOOD, source="f.csv", shape1=(120, 160), shape2=(120, 160))
    np.testing.assert_array_equal(p1, GOOD[:, :2])
    np.testing.assert_array_equal(p2, GOOD[:, 2:])


@pytest.mark.parametrize(
    "table, message",
    [
        (GOOD[:3], "at least 4"),
        (np.vstack([GOOD, GOOD[1]]), "appears more than once"),
        (
            np.column_stack([np.arange(6) * 10.0, np.arange(6) * 5.0, np.arange(6) * 9.0 + 1, np.arange(6) * 3.0 + 2]),
            "collinear",
        ),
        (np.vstack([GOOD, [[170, 10, 20, 20]]]), "outside the 160 x 120 image"),
    ],
    ids=["fewer than 4", "duplicate", "collinear", "outside"],
)
def test_bad_pairs_are_refused_naming_the_file(table, message):
    with pytest.raises(InputFileError, match=message) as err:
        check_pairs(table, source="scene/correspondences/floor2_floor3.csv", shape1=(120, 160), shape2=(120, 160))
    assert "floor2_floor3.csv" in str(err.value)


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.json"
    with pytest.raises(RuntimeError):
        with io.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_json_writes_nan_as_null(tmp_path):
    io.write_json(tmp_path / "m.json", {"a": float("nan"), "b": np.float64(1.5), "c": np.arange(2)})
    assert io.read_json(tmp_path / "m.json") == {"a": None, "b": 1.5, "c": [0, 1]}


def test_yaml_is_read_safely(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("a: !!python/object/apply:os.system ['echo hi']\n")
    with pytest.raises(InputFileError, match="not valid YAML"):
        io.read_yaml(p)


def test_a_mat_file_has_the_same_bytes_whenever_it_is_written(tmp_path, monkeypatch):
    """SciPy stamps the time of writing into a .mat header; two writes a day apart give the same
    bytes, and SciPy reads the file back (provenance: scipy.io.loadmat)."""
    import time

    import scipy.io

    data = {"H": np.arange(9.0).reshape(3, 3), "pts": np.ones((4, 2))}
    io.write_mat(tmp_path / "a.mat", data)
    real = time.time
    monkeypatch.setattr(time, "time", lambda: real() + 86_400.0)
    monkeypatch.setattr(time, "asctime", lambda *a: "Tue Dec 15 12:00:00 2026")
    io.write_mat(tmp_path / "b.mat", data)
    assert (tmp_path / "a.mat").read_bytes() == (tmp_path / "b.mat").read_bytes()
    back = scipy.io.loadmat(tmp_path / "b.mat")
    np.testing.assert_array_equal(back["H"], data["H"])
    assert (tmp_path / "b.mat").read_bytes()[:19] == b"MATLAB 5.0 MAT-file"


def test_large_images_are_recorded_as_jpeg_and_small_ones_as_they_are(tmp_path):
    """A recording holds a photograph above record.ENCODE_ABOVE_PX as a JPEG that decodes to
    it within JPEG's error (OpenCV's decoder), and a 640 x 480 one as its raw pixels."""
    import cv2
    import rerun.chunk as rrc

    from pipeline import record

    rng = np.random.default_rng(0)
    big = cv2.GaussianBlur(rng.integers(0, 256, (1200, 2000, 3), dtype=np.uint8), (0, 0), 2)
    assert big.shape[0] * big.shape[1] > record.ENCODE_ABOVE_PX
    small = big[:480, :640].copy()
    with record.recording(tmp_path / "r.rrd", scene="s", stage="x") as rec:
        record.log_image(rec, "/x/big/image", big)
        record.log_image(rec, "/x/small/image", small)
    batches = {c.entity_path: c.to_record_batch() for c in rrc.RrdReader(tmp_path / "r.rrd").stream()}
    enc = batches["/x/big/image"]
    assert enc.column("EncodedImage:media_type").to_pylist() == [["image/jpeg"]]
    blob = np.frombuffer(bytes(enc.column("EncodedImage:blob").to_pylist()[0][0]), np.uint8)
    decoded = cv2.imdecode(blob, cv2.IMREAD_COLOR)[..., ::-1]
    assert decoded.shape == big.shape and np.abs(decoded.astype(int) - big).mean() < 2.0
    raw = batches["/x/small/image"]
    assert "Image:buffer" in raw.schema.names
    assert bytes(np.asarray(raw.column("Image:buffer").to_pylist()[0][0], np.uint8)) == small.tobytes()


def test_the_arm_motion_is_one_strip_per_time_step_in_its_plane(tmp_path):
    """A recorded arm motion reads back as the joints given, with z = 0, one strip per time step
    on its timeline, and its colour and width once, for every time."""
    import rerun.chunk as rrc

    from pipeline import record

    t = np.array([0.0, 0.02, 0.04, 0.06])
    joints = np.random.default_rng(1).normal(size=(len(t), 3, 2))
    with record.recording(tmp_path / "r.rrd", scene="s", stage="control") as rec:
        record.log_arm_motion(rec, "/control/a/arm", "sim_time", t, joints)
    chunks = [c.to_record_batch() for c in rrc.RrdReader(tmp_path / "r.rrd").stream() if c.entity_path == "/control/a/arm"]
    timed = [b for b in chunks if "sim_time" in b.schema.names]
    static = [b for b in chunks if "sim_time" not in b.schema.names]
    assert len(timed) == 1 and len(static) == 1
    times = [d.total_seconds() for d in timed[0].column("sim_time").to_pylist()]
    np.testing.assert_allclose(times, t, atol=1e-6)
    strips = np.array(timed[0].column("LineStrips3D:strips").to_pylist())  # (T, 1 strip, 3, 3)
    assert strips.shape == (len(t), 1, 3, 3)
    np.testing.assert_allclose(strips[:, 0, :, :2], joints, rtol=1e-6)  # stored in float32
    np.testing.assert_array_equal(strips[:, 0, :, 2], 0.0)
    assert static[0].column("LineStrips3D:radii").to_pylist() == [[pytest.approx(0.004 * np.ptp(joints[..., 0]))]]
    assert len(static[0].column("LineStrips3D:colors").to_pylist()) == 1
    with pytest.raises(ValueError, match=r"joints \(4, 3, 2\), times \(3,\)"):
        record.log_arm_motion(rec, "/control/b/arm", "sim_time", t[:3], joints)


def test_colour_maps_scale_values_like_the_clipped_formula(rng):
    """The recordings' 8-bit levels are ``clip(255 v / top, 0, 255)`` cast to uint8 (NumPy's
    own formula), in float64 and in float32."""
    from pipeline import record

    v = rng.normal(1.0, 1.0, (50, 60))
    np.testing.assert_array_equal(record._levels(v, 1.7), np.clip(255.0 * v / 1.7, 0, 255).astype(np.uint8))
    v32 = v.astype(np.float32)
    np.testing.assert_array_equal(record._levels(v32, 1.7), np.clip(255.0 * v32 / 1.7, 0, 255).astype(np.uint8))
