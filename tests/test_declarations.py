"""The stage declarations and the package's layers: every stage is declared once and complete,
and the layers import only what they may (meta-tests over the whole package, as
python-control's ``kwargs_test`` does for its keyword arguments)."""

from __future__ import annotations

import ast
import importlib
import os
import tomllib

import pytest
import yaml

from pipeline.workflow.closure import external_imports, import_closure
from pipeline.workflow.registry import config_model, load_config, sections, stages
from tests.conftest import ROOT

PACKAGES = ("common", "vision", "arm", "render", "stages", "workflow")
#: what each layer may import within the package (besides itself)
ALLOWED = {
    "common": {"errors"},
    "vision": {"common", "errors"},
    "arm": {"common", "vision", "errors"},
    "render": {"common", "errors"},
}


def _imports(path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return {m for m in out if m.startswith("pipeline")}


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_layers_import_only_what_they_may(layer):
    bad = []
    for path in sorted((ROOT / "pipeline" / layer).glob("*.py")):
        for module in _imports(path):
            parts = module.split(".")
            top = parts[1] if len(parts) > 1 else ""
            if top != layer and top not in ALLOWED[layer]:
                bad.append(f"{path.relative_to(ROOT)} imports {module}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", PACKAGES)
def test_every_subpackage_lists_its_modules(package):
    pkg = importlib.import_module(f"pipeline.{package}")
    modules = {p.stem for p in (ROOT / "pipeline" / package).glob("*.py") if not p.stem.startswith("_")}
    if package == "stages":  # the registry lists the stages; the package exports nothing
        return
    assert set(pkg.__all__) == modules


def test_every_stage_declaration_is_complete():
    for name, stage in stages().items():
        module = importlib.import_module(stage.module)
        func = stage.run.split(":")[1]
        assert callable(getattr(module, func)), name
        assert "metrics" in stage.outputs or "rrd" in stage.outputs or stage.summary, name
        for section in stage.config:
            assert section in config_model().model_fields, (name, section)


def test_the_shipped_config_has_a_section_for_every_declared_one():
    shipped = yaml.safe_load((ROOT / "config.yaml").read_text())
    assert set(sections()) == set(shipped) - {"scenes"}
    load_config(shipped, "config.yaml")


def test_a_stage_module_imports_nothing_heavy_at_its_top():
    """The registry imports every stage module when a run is planned: their top levels import
    only what the declaration needs (the computing imports sit inside ``run``)."""
    heavy = ("cv2", "rerun", "scipy", "matplotlib", "skimage", "control", "pipeline.vision", "pipeline.arm", "pipeline.render", "pipeline.io", "pipeline.record")
    bad = []
    for path in sorted((ROOT / "pipeline" / "stages").glob("[!_]*.py")):
        tree = ast.parse(path.read_text())
        for node in tree.body:
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            bad += [f"{path.name}: {n}" for n in names if n.startswith(heavy)]
    assert not bad, bad


def _package(root, files: dict[str, str]) -> None:
    """A ``pipeline`` package under ``root``: its files (relative to the package) and sources."""
    for rel, text in files.items():
        path = root / "pipeline" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_closure_follows_nested_and_package_imports(tmp_path):
    _package(tmp_path, {
        "__init__.py": "", "sub/__init__.py": "", "a.py": "def f():\n    from pipeline.sub import b\n",
        "sub/b.py": "from . import c\nimport numpy\n", "sub/c.py": "", "unused.py": "",
    })  # fmt: skip
    assert import_closure("pipeline.a", tmp_path) == [
        "pipeline/__init__.py",
        "pipeline/a.py",
        "pipeline/sub/__init__.py",
        "pipeline/sub/b.py",
        "pipeline/sub/c.py",
    ]


def test_external_imports_are_those_of_the_whole_closure(tmp_path):
    """What a module's closure imports from outside the package, top-level names only: nested
    and relative imports followed, modules outside the closure left out."""
    _package(tmp_path, {
        "__init__.py": "import json\n", "sub/__init__.py": "",
        "a.py": "def f():\n    from pipeline.sub import b\n    import cv2\n",
        "sub/b.py": "from . import c\nfrom scipy.optimize import least_squares\n",
        "sub/c.py": "import skimage.morphology as morph\n", "unused.py": "import control\n",
    })  # fmt: skip
    closure = import_closure("pipeline.a", tmp_path)
    assert external_imports(closure, tmp_path) == {"json", "cv2", "scipy", "skimage"}


def test_the_runs_jobs_import_only_what_their_stages_need():
    """The warm-start server imports the packages the run's stages import: python-control for
    the shipped config (its worksheet scene drives the arm), not for a folder scene alone."""
    from pipeline.workflow.configfiles import read_config
    from pipeline.workflow.plan import Plan

    shipped = Plan(read_config([ROOT / "config.yaml"]), ROOT, ROOT)
    assert {"numpy", "cv2", "rerun", "control", "matplotlib", "scipy", "skimage"} <= shipped.imported_packages()
    raw = yaml.safe_load((ROOT / "config.yaml").read_text())
    raw["scenes"] = {"own": {"source": "folder", "path": str(ROOT / "tests")}}  # no file is read
    only_floor = Plan(load_config(raw, "config"), ROOT, ROOT).imported_packages()
    assert "control" not in only_floor and {"numpy", "cv2", "rerun", "skimage", "matplotlib"} <= only_floor


def test_the_import_scan_finds_what_pythons_parser_finds_in_every_module():
    """import_statements reads imports line by line; in every module of the package it finds
    exactly the import statements ``ast`` parses, it reads parenthesised lists over lines with
    comments, and relative imports, and it hands the forms it does not read to ast."""
    from pipeline.workflow.closure import import_statements

    def parsed(source):
        out = []
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.Import):
                out += [(None, a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                out += [("." * node.level + (node.module or ""), a.name) for a in node.names]
        return sorted(out, key=str)

    files = sorted((ROOT / "pipeline").rglob("*.py"))
    assert len(files) > 50
    for path in files:
        source = path.read_text()
        assert sorted(import_statements(source), key=str) == parsed(source), path
    source = "import a.b as c, d\nfrom .. import (\n    e,  # one (of two)\n    f as g,\n)\ndef h():\n    from .i import j\n"
    assert sorted(import_statements(source), key=str) == parsed(source)
    assert len(parsed(source)) == 5
    # forms read by ast instead: after ";" or ":" on one line, continued by a backslash
    for unusual in ("import os; import pipeline.x\n", "if X: from pipeline.x import y\n", "from pipeline.a import \\\n    b, c\n"):
        assert sorted(import_statements(unusual), key=str) == parsed(unusual) and "pipeline" in str(parsed(unusual))


def test_the_conda_environment_pins_the_projects_dependencies():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    env = yaml.safe_load((ROOT / "envs" / "pipeline.yaml").read_text())
    pip = next(d["pip"] for d in env["dependencies"] if isinstance(d, dict))
    assert sorted(pip) == sorted(deps)


def test_the_projects_install_has_what_snakemakes_report_needs():
    """The README's `snakemake --report` needs Snakemake's "reports" extra (as Snakemake's own
    metadata lists it), which the README's install (`pip install -e .`, without the tests'
    extra, whose pytest brings Pygments) must give."""
    import re
    from importlib.metadata import requires

    def name(req: str) -> str:
        return re.split(r"[ ;<>=!~\[]", req, maxsplit=1)[0].lower()

    deps = {name(d) for d in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]}
    reports = {name(r) for r in requires("snakemake") if re.search(r"extra\s*==\s*['\"]reports['\"]", r)}
    assert reports, "Snakemake's metadata names no 'reports' extra"
    assert reports <= deps, reports - deps


def _folder_plan(tmp_path, **entry):
    from pipeline.workflow.plan import Plan

    raw = yaml.safe_load((ROOT / "config.yaml").read_text())
    raw["scenes"] = {"own": {"source": "folder", "path": str(tmp_path), **entry}}
    return Plan(load_config(raw, "config"), ROOT, tmp_path)


@pytest.mark.parametrize(
    "chosen, built",
    [
        (["warps"], {"warps"}),
        (["homography"], {"correspondences", "homography"}),
        (["overhead"], {"overhead"}),
        (["heights"], {"heights", "objects", "calibration"}),
        (["hummingbird", "mosaic"], {"hummingbird", "objects", "calibration", "mosaic"}),
    ],
)
def test_a_scene_that_names_its_stages_builds_them_and_what_they_read(tmp_path, chosen, built):
    """Each stage's upstream inputs, followed from the declarations: the homography reads the
    correspondences, the heights the objects' blobs and the calibrated camera; the run-level
    summaries are every scene's."""
    plan = _folder_plan(tmp_path, stages=chosen)
    summaries = {s.name for s in stages().values() if s.summary}
    assert plan.built("own") == frozenset(built | summaries)
    every = _folder_plan(tmp_path).built("own")
    assert plan.built("own") < every and {"objects", "calibration", "mosaic"} <= every
    assert {t.split("/")[-1] for t in plan.scene_targets("own", folder="metrics", suffix=".json")} == {f"{s}.json" for s in built}
    assert {t.split("/")[-1] for t in plan.scene_targets("own", folder="recordings", suffix=".rrd")} == {f"{s}.rrd" for s in built}


def test_a_scene_without_the_overhead_view_needs_no_tile_corners(tmp_path):
    """floor2_tiles.csv is the overhead stage's: a scene that builds the homography alone
    needs floor2, floor3 and their clicks, one that builds the overhead view floor2 and its
    tile corners."""
    only = _folder_plan(tmp_path, stages=["homography"])
    files = {os.path.normpath(f) for f in only.scene_files("own")}
    assert files == {"floor2.jpg", "floor3.jpg", os.path.join("correspondences", "floor2_floor3.csv")}
    top = _folder_plan(tmp_path, stages=["overhead"])
    assert {os.path.normpath(f) for f in top.scene_files("own")} == {"floor2.jpg", os.path.join("correspondences", "floor2_tiles.csv")}
    assert top.built("own") == frozenset({"overhead"} | {s.name for s in stages().values() if s.summary})


@pytest.mark.parametrize(
    "chosen, message",
    [
        (["homograpy"], r"scenes\.own\.stages\.0: 'homograpy' is not a stage of a floore scene; did you mean 'homography'\?"),
        (["warps", "control"], r"scenes\.own\.stages\.1: 'control' is not a stage of a floore scene; its stages: calibration, "),
        (["warps", "warps"], r"scenes\.own\.stages: a stage is named twice"),
        (["metrics_table"], r"'metrics_table' is not a stage of a floore scene"),
        ([], r"scenes\.own\.stages: List should have at least 1 item"),
    ],
    ids=["misspelt", "another kind's", "twice", "a summary", "empty"],
)
def test_a_scenes_stages_must_be_its_kinds(tmp_path, chosen, message):
    from pipeline.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        _folder_plan(tmp_path, stages=chosen)
