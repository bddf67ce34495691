"""Config validation and the canonical per-stage slices that drive Snakemake's reruns."""

from __future__ import annotations

import pytest
import yaml

from pipeline.config import ConfigError, canonical_json
from pipeline.workflow.registry import load_config
from tests.conftest import ROOT

MINIMAL = {"scenes": {"s": {"source": "synthetic"}}}


def stage_params(cfg, section: str, scene: str = "s") -> str:
    """What a job of ``scene`` receives of ``section``: its canonical JSON."""
    return canonical_json(cfg.section(scene, section).model_dump(mode="json"))


def scene_params(cfg, scene: str) -> str:
    return canonical_json(cfg.scenes[scene].model_dump(mode="json"))


def test_shipped_config_validates():
    cfg = load_config(yaml.safe_load((ROOT / "config.yaml").read_text()))
    assert list(cfg.scenes) == ["floore", "worksheet"]
    assert cfg.scenes["floore"].tile_size_m == 0.31  # seed 000 §3.3


@pytest.mark.parametrize(
    "patch, key, expected",
    [
        ({"homography": {"refine": "maybe"}}, "homography.refine", "boolean"),
        ({"homography": {"refnie": True}}, "homography.refnie", "unknown key"),
        ({"render": {"supersample": 0}}, "render.supersample", "greater than or equal to 1"),
        # a limit under the sharpness search's step (0.5 px) could never refuse
        ({"objects": {"max_blur_px": 0.2}}, "objects.max_blur_px", "greater than or equal to 0.5"),
        ({"heights": {"max_blur_px": 0}}, "heights.max_blur_px", "greater than or equal to 0.5"),
        ({"objects": {"match_sharpness": "maybe"}}, "objects.match_sharpness", "boolean"),
        ({"warps": {"h1": [[1, 0, 0], [0, 1, 0]]}}, "warps.h1", "must be 3 rows of 3 numbers"),
        ({"warps": {"h1": [[1, 0], [0, 1], [0, 0]]}}, "warps.h1", "got rows of 2, 2, 2 numbers"),
        ({"warps": {"h1": [1, 0, 0, 0, 1, 0, 0, 0, 1]}}, "warps.h1", "a list of numbers, not of rows"),
        ({"warps": {"h2": [[1, 0, 0], [0, 1, 0], [0, 0, 0]]}}, "warps.h2", "singular"),
        # det 0 and norm 0: it used to pass (0 < 0 is false) and fail in the warps stage
        ({"warps": {"h2": [[0, 0, 0], [0, 0, 0], [0, 0, 0]]}}, "warps.h2", "singular"),
        ({"scenes": {"s": {"source": "synthetic", "seed": -1}}}, "scenes.s.seed", "greater than or equal to 0"),
        ({"scenes": {"s": {"source": "tape"}}}, "scenes.s.source", "neither synthetic nor folder (got 'tape')"),
        ({"scenes": {"s": {"source": "folde"}}}, "scenes.s.source", "did you mean folder?"),
        ({"scenes": {"s": {"source": "SYNTHETIC"}}}, "scenes.s.source", "did you mean synthetic?"),
        ({"scenes": {"s": {"source": None}}}, "scenes.s.source", "empty (got None)"),
        ({"scenes": {"s": {"sorce": "folder", "path": "."}}}, "scenes.s", "no 'source' key: every scene needs source"),
        ({"scenes": {"s": {"sorce": "folder", "path": "."}}}, "scenes.s", "is 'sorce' a misspelling of it?"),
        ({"scenes": {"s": {"path": "."}}}, "scenes.s", "no 'source' key"),
        ({"scenes": {}}, "scenes", "at least 1"),
        ({"scenes": {"bad name": {"source": "synthetic"}}}, "scenes", "scene name"),
        # the sheet's axes in the photograph: a direction, and two that are not one line
        ({"worksheet": {"x_dir_px": [0, 0]}}, "worksheet.x_dir_px", "no direction"),
        ({"worksheet": {"y_dir_px": [-1, 0.2]}}, "worksheet.y_dir_px", "at least 30 degrees apart"),
        ({"worksheet": {"reference_circles_cm": [[1.0, 1.3]] * 2 + [[4.0 * k, 12.0] for k in range(7)]}},
         "worksheet.reference_circles_cm", "at least 1 cm apart"),
        # the seed's circles typed in millimetres: a sheet 3 m across
        ({"worksheet": {"reference_circles_cm": [[252, 13], [132, 13], [10, 13], [252, 120], [128, 124], [13, 120],
                                                 [252, 205], [120, 207], [14, 205]]}},
         "worksheet.reference_circles_cm", "up to 308.9 cm apart, more than a printed sheet"),
        # a barrel this strong folds back inside the image at 200 px focal length: it has no inverse there
        ({"render": {"distortion": [-0.25, 0, 0, 0, 0], "focal_px": 200.0}}, "render.distortion", "cannot be inverted"),
    ],
)
def test_bad_values_name_the_key_path(patch, key, expected):
    data = {**MINIMAL, **patch}
    with pytest.raises(ConfigError) as err:
        load_config(data, "test.yaml")
    text = str(err.value)
    assert text.startswith("test.yaml:")
    assert f"  {key}" in text
    assert expected in text


def test_folder_scene_paths_are_checked(tmp_path):
    missing = tmp_path / "nope"
    with pytest.raises(ConfigError, match="does not exist"):
        load_config({"scenes": {"s": {"source": "folder", "path": str(missing)}}})
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        load_config({"scenes": {"s": {"source": "folder", "path": str(f)}}})
    cfg = load_config({"scenes": {"s": {"source": "folder", "path": str(tmp_path)}}})
    assert cfg.scenes["s"].path == tmp_path.resolve()


def test_slices_are_canonical():
    a = load_config(
        {"scenes": {"s": {"source": "synthetic"}}, "warps": {"max_output_pixels": 40000000, "keep_frame": True}}
    )
    b = load_config({"warps": {"keep_frame": True}, "scenes": {"s": {"seed": 0, "source": "synthetic"}}})
    c = load_config({**MINIMAL, "overhead": {"px_per_m": 400}})
    d = load_config({**MINIMAL, "overhead": {"px_per_m": 400.0}})
    assert stage_params(a, "warps") == stage_params(b, "warps")
    assert scene_params(a, "s") == scene_params(b, "s")
    assert stage_params(c, "overhead") == stage_params(d, "overhead")
    e = load_config({**MINIMAL, "overhead": {"px_per_m": 401}})
    assert stage_params(e, "overhead") != stage_params(c, "overhead")
    assert stage_params(e, "warps") == stage_params(c, "warps")


def test_models_are_frozen():
    cfg = load_config(MINIMAL)
    with pytest.raises(Exception):
        cfg.homography.refine = False


def test_a_scene_section_is_merged_over_the_global_one(tmp_path):
    cfg = load_config(
        {
            "scenes": {
                "a": {"source": "synthetic", "mosaic": {"left": "l.jpg"}},
                "b": {"source": "synthetic"},
            },
            "mosaic": {"left": "x.jpg", "blending": "none"},
        }
    )
    assert cfg.section("a", "mosaic").left == "l.jpg"
    assert cfg.section("a", "mosaic").blending == "none"  # from the global section
    assert cfg.section("b", "mosaic").left == "x.jpg"
    assert stage_params(cfg, "warps", "a") == stage_params(cfg, "warps", "b")


@pytest.mark.parametrize(
    "scene, key",
    [
        ({"source": "synthetic", "mosaic": {"blending": "smear"}}, "scenes.pair2.mosaic.blending"),
        ({"source": "synthetic", "mosaic": {"lefft": "a.jpg"}}, "scenes.pair2.mosaic.lefft"),
        ({"source": "synthetic", "calibration": {"squares_x": 1}}, "scenes.pair2.calibration.squares_x"),
    ],
)
def test_a_bad_scene_section_names_its_full_key_path(scene, key):
    with pytest.raises(ConfigError) as err:
        load_config({"scenes": {"pair2": scene}}, "test.yaml")
    assert f"  {key}" in str(err.value)


def test_a_folder_scene_cannot_set_the_renderer(tmp_path):
    with pytest.raises(ConfigError, match=r"scenes\.f\.render: .*unknown key"):
        load_config({"scenes": {"f": {"source": "folder", "path": str(tmp_path), "render": {"supersample": 1}}}})
