# Helpers shared by the rules: the validated config, the scene folders, the per-stage params.
import shlex
import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError

BASE = Path(workflow.basedir)
sys.path.insert(0, str(BASE))

from pipeline import layout
from pipeline.config import STAGES, load_config, scene_params, stage_params
from pipeline.errors import ConfigError, InputFileError
from pipeline.io import read_yaml

#: the interpreter running Snakemake, so stages run with the same installed packages
PY = sys.executable

# Stages import the `pipeline` package beside this Snakefile, whatever copy of it is installed,
# so that the code a rule depends on (its `code` inputs) is the code it runs. (Snakemake formats
# the prefix, hence the doubled braces; the default prefix is `set -euo pipefail; `.)
shell.prefix(f"set -euo pipefail; export PYTHONPATH={shlex.quote(str(BASE))}${{{{PYTHONPATH:+:$PYTHONPATH}}}}; ")


def _deep_update(base, extra):
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _deep_update(base[key], value)
        else:
            base[key] = value
    return base


def _load():
    # With --configfile, the config is exactly those files (so their scenes replace the
    # defaults); otherwise config.yaml beside this Snakefile, with any --config overrides.
    if workflow.overwrite_configfiles:
        source = ", ".join(str(f) for f in workflow.overwrite_configfiles)
        raw = dict(config)
    else:
        default = BASE / "config.yaml"
        source = str(default)
        raw = _deep_update(read_yaml(default), dict(config))
    try:
        return load_config(raw, source)
    except (ConfigError, InputFileError) as err:
        raise WorkflowError(str(err)) from None


CFG = _load()
SCENES = dict(CFG.scenes)
SYNTHETIC = [name for name, s in SCENES.items() if s.source == "synthetic"]
FLOORE = [name for name, s in SCENES.items() if s.kind == "floore"]
CALIBRATION_ONLY = [name for name, s in SCENES.items() if s.kind == "calibration"]
#: scenes with a panorama pair: every Floor-E scene, and folder scenes of kind panorama
MOSAIC = FLOORE + [name for name, s in SCENES.items() if s.kind == "panorama"]
WORKSHEET = [name for name, s in SCENES.items() if s.kind == "worksheet"]
NONE_MATCHES = "(?!x)x"


def one_of(names):
    """A wildcard constraint matching exactly these scene names (or nothing)."""
    return "|".join(sorted(names)) or NONE_MATCHES



wildcard_constraints:
    scene=one_of(SCENES),

#: per-stage config slices as canonical JSON strings (tracked by Snakemake's params trigger)
P = {stage: stage_params(CFG, stage) for stage in STAGES}

#: the code each stage runs, as inputs, so that editing a stage reruns it and its dependents
SHARED_CODE = [str(BASE / "pipeline" / f) for f in ("__init__.py", "config.py", "errors.py", "io.py", "record.py", "layout.py", "stages/_cli.py")]


def code(*modules):
    return SHARED_CODE + [str(BASE / "pipeline" / m) for m in modules]


def scene_dir(scene):
    s = SCENES[scene]
    return Path(f"results/{scene}/scene") if s.source == "synthetic" else Path(s.path)


def scene_files(*names):
    """Input function: the named files of the wildcard scene's folder."""

    def files(wildcards):
        return [str(scene_dir(wildcards.scene) / n) for n in names]

    return files


def scene_dir_param(wildcards):
    return str(scene_dir(wildcards.scene))


def scene_param(wildcards):
    return scene_params(CFG, wildcards.scene)


def tile_size_param(wildcards):
    return SCENES[wildcards.scene].tile_size_m


TRUTH = {"floore": layout.TRUTH_FLOORE, "worksheet": layout.TRUTH_WORKSHEET}


def truth_files(wildcards):
    """The scene's truth file, for synthetic scenes only (a folder scene has none)."""
    s = SCENES[wildcards.scene]
    if s.source == "synthetic":
        return [f"results/{wildcards.scene}/scene/{TRUTH[s.kind]}"]
    return []


def truth_arg(wildcards):
    files = truth_files(wildcards)
    return f"--truth {files[0]}" if files else ""


def mask_files(wildcards):
    if SCENES[wildcards.scene].source == "synthetic":
        return [f"results/{wildcards.scene}/scene/{layout.TRUTH_MASKS}"]
    return []


def mask_arg(wildcards):
    files = mask_files(wildcards)
    return f"--masks {files[0]}" if files else ""


TARGET_NAMES = [t.name for t in CFG.worksheet.targets]
CONTROL_SCENARIOS = ["seed_untuned", "seed_designed"] + [f"target_{t}" for t in TARGET_NAMES]


def floore_targets(scene):
    d = f"results/{scene}/deliverables"
    targets = [
        f"{d}/sec2_3.mat", f"{d}/floor_2_to_3.jpg",
        f"{d}/floor1_h1.jpg", f"{d}/floor1_h2.jpg", f"{d}/floor1_h3.jpg",
        f"{d}/floor2_to_top.jpg",
    ]
    targets += [f"{d}/{f}" for f in ("floor6_to_7.jpg", "floor7_to_6.jpg", "diffImage.jpg", "binaryDiffImage.jpg", "worldmap.jpg", "sec3_3.mat")]
    stages = ("correspondences", "homography", "warps", "overhead", "objects")
    targets += [f"results/{scene}/metrics/{s}.json" for s in stages]
    targets += [f"results/{scene}/recordings/{s}.rrd" for s in stages]
    return targets


def worksheet_targets(scene):
    d = f"results/{scene}/deliverables"
    files = [f"{d}/{f}" for f in ("sheet_homography.txt", "shapes.csv", "joint_angles.csv", "paper_comparison.md")]
    files += [f"{d}/arm_{t}.png" for t in TARGET_NAMES]
    files += [f"{d}/control_{s}.png" for s in CONTROL_SCENARIOS]
    files += [f"results/{scene}/metrics/{s}.json" for s in ("worksheet", "control")]
    return files + [f"results/{scene}/recordings/{s}.rrd" for s in ("worksheet", "control")]


def calibration_targets(scene, full):
    d = f"results/{scene}/deliverables"
    files = [f"{d}/sec4_1.mat", f"results/{scene}/metrics/calibration.json", f"results/{scene}/recordings/calibration.rrd"]
    return files + ([f"{d}/sec4_2.mat", f"{d}/sec4_3.mat"] if full else [])


def mosaic_targets(scene):
    return [f"results/{scene}/deliverables/pittsburgh_panorama.jpg", f"results/{scene}/metrics/mosaic.json",
            f"results/{scene}/recordings/mosaic.rrd"]


def scene_targets(scene):
    s = SCENES[scene]
    if s.kind == "floore":
        targets = floore_targets(scene) + calibration_targets(scene, full=True) + mosaic_targets(scene)
    elif s.kind == "worksheet":
        targets = worksheet_targets(scene)
    elif s.kind == "panorama":
        targets = mosaic_targets(scene)
    else:
        targets = calibration_targets(scene, full=False)
    if s.source == "synthetic":
        targets.append(f"results/{scene}/recordings/scene.rrd")
        if s.kind == "floore":
            targets += [f"results/{scene}/recordings/scene_checks.rrd", f"results/{scene}/recordings/scene_panorama.rrd"]
    return targets


def mosaic_inputs(wildcards):
    d = scene_dir(wildcards.scene)
    files = [str(d / CFG.mosaic.left), str(d / CFG.mosaic.right)]
    if CFG.mosaic.correspondences == "manual":
        files.append(str(d / layout.LEFT_RIGHT))
    return files


def mosaic_truth(wildcards):
    if SCENES[wildcards.scene].source == "synthetic":
        d = f"results/{wildcards.scene}/scene"
        return [f"{d}/{layout.TRUTH_PANORAMA}", f"{d}/{layout.TRUTH_PANORAMA_IDEAL}"]
    return []


def mosaic_truth_args(wildcards):
    files = mosaic_truth(wildcards)
    return f"--truth {files[0]} --ideal {files[1]}" if files else ""


def calibration_images(wildcards):
    """The checkerboard photographs: the rendered check1..8, or the folder's glob matches."""
    s = SCENES[wildcards.scene]
    if s.source == "synthetic":
        return [f"results/{wildcards.scene}/scene/{n}" for n in layout.CHECKS]
    files = sorted(str(p) for p in Path(s.path).glob(CFG.calibration.images_glob))
    # nothing matches: name the pattern itself, so Snakemake's missing-input message shows it
    return files or [str(Path(s.path) / CFG.calibration.images_glob)]


def calibration_truth(wildcards):
    if SCENES[wildcards.scene].source == "synthetic":
        return [f"results/{wildcards.scene}/scene/{layout.TRUTH_CALIBRATION}"]
    return []


def calibration_truth_args(wildcards):
    if SCENES[wildcards.scene].source != "synthetic":
        return ""
    d = f"results/{wildcards.scene}/scene"
    return f"--truth-calibration {d}/{layout.TRUTH_CALIBRATION} --truth-floore {d}/{layout.TRUTH_FLOORE} --masks {d}/{layout.TRUTH_MASKS}"


def all_targets():
    run = [f"results/{scene}/{f}" for scene in SCENES for f in ("metrics/summary.tsv", "recordings/blueprint.rbl")]
    return [t for scene in SCENES for t in scene_targets(scene)] + run
