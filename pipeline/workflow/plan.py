"""The plan of a run: which stage applies to which scene, with which files, settings and memory.

The Snakefile builds one :class:`Plan` from the validated config and derives every rule from it
(``rules/stages.smk``); tests and benchmarks use the same plan to find a scene's targets or to
start one job by hand (:meth:`Plan.job`).
"""

from __future__ import annotations

import difflib
import glob
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from pipeline.config import canonical_json
from pipeline.errors import InputFileError
from pipeline.headers import image_size
from pipeline.workflow import registry
from pipeline.workflow.closure import external_imports, import_closure
from pipeline.workflow.declare import Stage
from pipeline.workflow.fingerprints import Fingerprints

__all__ = ["Plan", "RuleGroup", "SceneContext"]

#: the seed-001 webcam photograph's size (fixed by its printed pixel coordinates)
WORKSHEET_PIXELS = 1280 * 720
#: the entry point every rule runs
RUNNER = "pipeline.workflow.run"


_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff")
#: formats a user's files come in that the pipeline does not read: a phone's HEIC or AVIF, a
#: camera's raw files, a spreadsheet's own formats (or MATLAB's, for cpselect's points)
_UNREAD_SUFFIXES = (".heic", ".heif", ".avif", ".dng", ".cr2", ".cr3", ".nef", ".arw", ".orf", ".rw2", ".raf",
                    ".xlsx", ".xls", ".ods", ".numbers", ".mat")  # fmt: skip


def _missing_hint(path: Path, folder: Path, instead: str | None = None, required: frozenset = frozenset()) -> str:
    """``path`` relative to the scene folder, with what is there instead where only the case
    differs, else the setting that replaces the file (``instead``) or a name that is close
    (not one that stands for another of the scene's ``required`` paths, whatever its suffix:
    floor7.jpg is no misspelling of floor3.jpg)."""
    name = str(path.relative_to(folder)) if path.is_relative_to(folder) else str(path)
    if glob.has_magic(path.name):
        return f"{name} (no file matches this pattern)"
    try:
        there = sorted(p.name for p in path.parent.iterdir())
    except OSError:
        return f"{name} (its folder {path.parent} does not exist" + (f"; or set {instead})" if instead else ")")
    same_case = [n for n in there if n.lower() == path.name.lower()]
    if same_case:
        return f"{name} (there is {same_case[0]}: file names are case-sensitive)"
    if path.suffix.lower() in _IMAGE_SUFFIXES:
        other = [n for n in there if Path(n).stem == path.stem and Path(n).suffix.lower() in _IMAGE_SUFFIXES]
        if other:
            return (
                f"{name} (there is {other[0]}: rename it {path.name}; an image is read by what it holds, "
                "whatever its name ends with)"
            )
    # the same name in a format that is not read: a phone's HEIC, a camera's raw file, a spreadsheet
    unread = [n for n in there if Path(n).stem.lower() == path.stem.lower() and Path(n).suffix.lower() in _UNREAD_SUFFIXES]
    if unread:
        fmt = "JPEG or PNG" if path.suffix.lower() in _IMAGE_SUFFIXES else "CSV text"
        other = f"; or set {instead}" if instead else ""
        return f"{name} (there is {unread[0]}, a format the pipeline does not read: save it as {fmt}, named {path.name}{other})"
    if instead:
        return f"{name} (or set {instead})"
    # floor6.jpeg stands for floor6.jpg; floor3.jgp may well be a misspelt floor3.jpg
    taken = {Path(r).stem.lower() for r in required if Path(r).parent == path.parent} - {path.stem.lower()}
    others = [n for n in there if Path(n).stem.lower() not in taken]
    close = difflib.get_close_matches(path.name, others, n=1, cutoff=0.8)
    return f"{name} (did you mean {close[0]}?)" if close else name


class SceneContext:
    """What a stage's declaration may ask about one scene: its entry, its settings, its folder."""

    def __init__(self, plan: Plan, name: str):
        self.plan, self.name = plan, name
        self.scene = plan.cfg.scenes[name]

    @property
    def synthetic(self) -> bool:
        return self.scene.source == "synthetic"

    @property
    def kind(self) -> str:
        return self.scene.kind

    def section(self, name: str):
        """Config section ``name`` as it applies to this scene."""
        return self.plan.cfg.section(self.name, name)

    @cached_property
    def scene_dir(self) -> str:
        """The scene folder, relative to the working directory where it can be."""
        if self.synthetic:
            return f"results/{self.name}/scene"
        return self.plan.relative(Path(self.scene.path))

    def scene_path(self, name: str) -> str:
        return f"{self.scene_dir}/{name}"

    def output_of(self, stage: str, output: str) -> list[str]:
        """The paths of another stage's named output for this scene."""
        return [p.format(scene=self.name) for p in self.plan.stages[stage].outputs[output].patterns(self, stage)]

    def megapixels(self, files: list[str]) -> float:
        """The largest image among ``files``: the rendered size for a rendered scene (its files
        do not exist yet when the run is planned), the file header's for a user's photograph."""
        if self.synthetic:
            if self.kind == "worksheet":
                return WORKSHEET_PIXELS / 1e6
            render = self.section("render")
            return render.image_width * render.image_height / 1e6
        sizes = [self.plan.image_size(f) for f in files]
        return max([w * h for w, h in filter(None, sizes)] or [0]) / 1e6

    def render_megapixels(self) -> float:
        """Samples the renderer traces: the rendered size times the supersampling."""
        section = "render_worksheet" if self.kind == "worksheet" else "render"
        return self.megapixels([]) * self.section(section).supersample ** 2


@dataclass(frozen=True)
class RuleGroup:
    """The scenes of one stage whose outputs have the same names: one Snakemake rule."""

    rule: str
    scenes: tuple[str, ...]
    outputs: dict[str, list[str]]  # name -> path patterns with {scene}


class Plan:
    """The run a validated config asks for.

    Parameters
    ----------
    cfg : the validated whole config
    basedir : the folder holding the Snakefile and the ``pipeline`` package
    workdir : Snakemake's working directory (every path of a rule is relative to it)
    """

    def __init__(self, cfg, basedir: Path, workdir: Path | None = None):
        self.cfg = cfg
        self.basedir = Path(basedir).resolve()
        self.workdir = Path(workdir or os.getcwd()).resolve()
        self.stages: dict[str, Stage] = registry.stages()
        self.contexts = {name: SceneContext(self, name) for name in cfg.scenes}
        self._inputs: dict[tuple[str, str], dict[str, list[str]]] = {}
        self._checked: set[str] = set()  # folder scenes whose files were checked
        self._sizes: dict[str, tuple[int, int] | None] = {}
        self._chains: dict[tuple[str, str], float] | None = None  # (stage, scene) -> priority
        self._closures: dict[str, list[str]] = {}  # module -> its import closure
        self._code_root: str | None = None  # the workflow's folder, relative
        self._built: dict[str, frozenset[str]] = {}  # scene -> the stages it builds

    def image_size(self, path: str) -> tuple[int, int] | None:
        """A scene image's ``(width, height)`` from its header, read once per plan (the memory
        of its jobs and the scene's pixel limit both ask)."""
        if path not in self._sizes:
            self._sizes[path] = image_size(Path(path))
        return self._sizes[path]

    def relative(self, path: Path) -> str:
        """``path`` relative to the working directory (so that a moved project still matches
        its recorded inputs), or absolute where it lies on another drive."""
        try:
            return os.path.relpath(Path(path).resolve(), self.workdir)
        except ValueError:  # pragma: no cover - Windows, another drive
            return str(Path(path).resolve())

    # ---------------------------------------------------------------------------- per stage

    def scenes_of(self, stage: Stage) -> list[str]:
        return [n for n in self.contexts if self.applies(stage, n)]

    def applies(self, stage: Stage, scene: str) -> bool:
        """Whether ``scene`` builds ``stage``: a stage of its kind and source, and, where the
        scene names its ``stages``, one of them or one they read from."""
        return stage.name in self.built(scene)

    def built(self, scene: str) -> frozenset[str]:
        """The stages ``scene`` builds: every stage of its kind, or those its ``stages`` names
        with the stages whose outputs they read (transitively), and the run-level summaries."""
        if scene not in self._built:
            ctx = self.contexts[scene]
            own = [st for st in self.stages.values() if st.applies_to(ctx.scene)]
            chosen = getattr(ctx.scene, "stages", None)
            if chosen is None:
                self._built[scene] = frozenset(st.name for st in own)
            else:
                made_by = {p: st.name for st in own for p in self.job_outputs(st.name, scene)}
                todo, seen = list(chosen), set()
                while todo:
                    name = todo.pop()
                    if name not in seen:
                        seen.add(name)
                        # the scene's own files are no stage's outputs
                        reads = (f for i in self.stages[name].inputs.values() if not i.scene for f in i.paths(ctx))
                        todo += [made_by[f] for f in reads if f in made_by]
                self._built[scene] = frozenset(seen | {st.name for st in own if st.summary})
        return self._built[scene]

    def outputs(self, stage: Stage, scene: str) -> dict[str, list[str]]:
        """Named output patterns (with ``{scene}``) of ``stage`` for ``scene``; outputs that
        a scene does not have (the extrinsics of a calibration-only folder) are left out."""
        ctx = self.contexts[scene]
        out = {name: o.patterns(ctx, stage.name) for name, o in stage.outputs.items()}
        return {k: v for k, v in out.items() if v}

    def rule_groups(self, stage: Stage) -> list[RuleGroup]:
        """One group per distinct set of output names among the stage's scenes, in scene
        order; the first keeps the stage's name, the others add their first scene's."""
        groups: dict[str, list[str]] = {}
        outs: dict[str, dict] = {}
        for scene in self.scenes_of(stage):
            o = self.outputs(stage, scene)
            key = canonical_json(o)
            groups.setdefault(key, []).append(scene)
            outs[key] = o
        result = []
        for k, (key, scenes) in enumerate(groups.items()):
            rule = stage.name if k == 0 else f"{stage.name}_{scenes[0].replace('-', '_')}"
            result.append(RuleGroup(rule, tuple(scenes), outs[key]))
        return result

    def inputs(self, stage: Stage, scene: str) -> dict[str, list[str]]:
        """Named input files of ``stage`` for ``scene``.

        Raises
        ------
        InputFileError
            For a folder scene with missing files: every missing file of the scene (of every
            stage, so that one run lists them all), with a hint where only the case or the
            extension differs.
        """
        key = (stage.name, scene)
        if key not in self._inputs:  # asked once per input name when the DAG is built
            ctx = self.contexts[scene]
            self._inputs[key] = {name: i.paths(ctx) for name, i in stage.inputs.items()}
            if not ctx.synthetic:
                self.check_scene_files(scene)
        return self._inputs[key]

    def scene_files(self, scene: str) -> dict[str, str | None]:
        """Every file of the scene folder that the scene's stages read, in stage order, with
        the setting that would replace it (``None`` where none does)."""
        ctx = self.contexts[scene]
        files: dict[str, str | None] = {}
        for stage in self.stages.values():
            if self.applies(stage, scene):
                for i in stage.inputs.values():
                    if i.scene:
                        for f in i.paths(ctx):
                            files.setdefault(f, i.instead)
        return files

    def check_scene_files(self, scene: str) -> None:
        """Refuse a folder scene with missing files (all listed at once) or with an image above
        the scene's ``max_input_pixels`` (read from its header, before any job decodes it)."""
        if scene in self._checked:
            return
        ctx = self.contexts[scene]
        folder = Path(ctx.scene_dir)
        missing, large = [], []
        files = self.scene_files(scene)
        required = frozenset(str(Path(f)) for f in files)
        for f, instead in files.items():
            path = Path(f)
            if not path.is_file():
                missing.append(_missing_hint(path, folder, instead, required))
                continue
            size = self.image_size(f) if path.suffix.lower() in _IMAGE_SUFFIXES else None
            if size and size[0] * size[1] > ctx.scene.max_input_pixels:
                large.append(f"{path.relative_to(folder)}: {size[0]} x {size[1]} = {size[0] * size[1] / 1e6:.1f} MP")
        problems = []
        if missing:
            problems.append(f"{len(missing)} file(s) missing from {folder}:\n" + "\n".join(f"  {m}" for m in missing))
            own = registry.selectable_stages(ctx.scene)
            if getattr(ctx.scene, "stages", None) is None and len(own) > 1:
                example = ["warps", "homography"] if {"warps", "homography"} <= set(own) else own[:1]
                problems.append(
                    f"  (to build only some of its stages, name them: scenes.{scene}.stages: [{', '.join(example)}, ...]; "
                    f"a {ctx.kind} scene's stages: {', '.join(own)})"
                )
        if large:
            problems.append(
                f"{len(large)} image(s) above scenes.{scene}.max_input_pixels = {ctx.scene.max_input_pixels} "
                "(shrink them or raise the limit):\n" + "\n".join(f"  {m}" for m in large)
            )
        if problems:
            raise InputFileError(f"scene {scene!r}: " + "\n".join(problems))
        self._checked.add(scene)

    def code(self, stage: Stage) -> list[str]:
        """The job's code inputs: the import closure, within ``pipeline``, of the runner and of
        the stage's module, relative to the working directory."""
        files = sorted(set(self._closure(RUNNER)) | set(self._closure(stage.module)))
        if self._code_root is None:  # the package's files lie under it: one resolve for them all
            self._code_root = self.relative(self.basedir)
        return [os.path.normpath(os.path.join(self._code_root, f)) for f in files]

    def _closure(self, module: str) -> list[str]:
        """``module``'s import closure, found once per plan (every rule's code inputs hold the
        runner's, and the warm-start server's packages are read from them all)."""
        if module not in self._closures:
            self._closures[module] = import_closure(module, self.basedir)
        return self._closures[module]

    def imported_packages(self) -> set[str]:
        """The top-level packages from outside ``pipeline`` that the code of this run's jobs
        imports (the runner's and the import closures of the stages with a scene): what the
        warm-start server needs to import for them."""
        modules = {RUNNER} | {st.module for st in self.stages.values() if self.scenes_of(st)}
        return external_imports(sorted(set().union(*(self._closure(m) for m in modules))), self.basedir)

    def _megapixels(self, stage: Stage, scene: str, of_render: bool) -> float:
        """What a job's memory and work scale with: the largest image among its inputs, or
        (``of_render``) the samples the renderer traces, in millions."""
        ctx = self.contexts[scene]
        if of_render:
            return ctx.render_megapixels()
        images = [f for name, i in stage.inputs.items() if i.image for f in i.paths(ctx)]
        return ctx.megapixels(images) if images else 0.0

    def mem_mb(self, stage: Stage, scene: str) -> int:
        return stage.memory.mb(self._megapixels(stage, scene, stage.memory.of_render))

    def work_s(self, stage: Stage, scene: str) -> float:
        """The job's expected CPU time (s), from its declared :class:`~pipeline.workflow.declare.Work`."""
        return stage.work.seconds(self._megapixels(stage, scene, stage.work.of_render))

    def priority(self, stage: Stage, scene: str) -> float:
        """The job's scheduling priority: the expected CPU time (s) of the longest chain of jobs
        that starts with it and follows what reads its outputs (in its own scene, or in a folder
        scene made of its rendered files). Of the jobs ready at one time, Snakemake starts those
        with the highest first, so that the work that waits longest for its inputs is started
        soonest and both cores stay busy to the end (longest-path-first list scheduling). It
        follows the scenes' image sizes: at 12 MP the objects and the calibration start first,
        then the mosaic, before the short stages; on the default world the renders, then the
        chain each feeds."""
        if self._chains is None:
            self._chains = self._chain_lengths()
        return self._chains[(stage.name, scene)]

    @cached_property
    def readers(self) -> dict[tuple[str, str], set[tuple[str, str]]]:
        """Every job of the run, ``(stage, scene)``, -> the jobs that read one of its outputs
        (in its own scene, or in a folder scene made of its rendered files)."""
        jobs = [
            (st, name) for name in self.contexts for st in self.stages.values() if self.applies(st, name)
        ]
        producer = {p: (st.name, scene) for st, scene in jobs for p in self.job_outputs(st.name, scene)}
        readers: dict[tuple[str, str], set[tuple[str, str]]] = {(st.name, scene): set() for st, scene in jobs}
        for st, scene in jobs:
            ctx = self.contexts[scene]
            for i in st.inputs.values():
                for f in i.paths(ctx):
                    made_by = producer.get(f)
                    if made_by is not None and made_by != (st.name, scene):
                        readers[made_by].add((st.name, scene))
        return readers

    def downstream(self, stage: str, scene: str) -> list[tuple[str, str]]:
        """The jobs built, directly or not, from the outputs of ``stage``'s job for ``scene``."""
        found: set[tuple[str, str]] = set()
        todo = list(self.readers.get((stage, scene), ()))
        while todo:
            job = todo.pop()
            if job not in found:
                found.add(job)
                todo += self.readers[job]
        return sorted(found)

    def job_outputs(self, stage: str, scene: str) -> list[str]:
        """The output files of ``stage``'s job for ``scene``."""
        return [p.format(scene=scene) for ps in self.outputs(self.stages[stage], scene).values() for p in ps]

    def _chain_lengths(self) -> dict[tuple[str, str], float]:
        """:meth:`priority` of every job of the run, ``(stage, scene)`` -> seconds."""
        readers = self.readers
        jobs = [(self.stages[name], scene) for name, scene in readers]
        work = {(st.name, scene): self.work_s(st, scene) for st, scene in jobs}
        chain: dict[tuple[str, str], float] = {}

        def length(job: tuple[str, str]) -> float:  # the reads form a DAG (Snakemake checks it)
            if job not in chain:
                chain[job] = round(work[job] + max((length(r) for r in readers[job]), default=0.0), 3)
            return chain[job]

        for job in readers:
            length(job)
        return chain

    @cached_property
    def fingerprints(self) -> Fingerprints:
        return Fingerprints(self.workdir)

    def job(self, stage: Stage, scene: str) -> str:
        """The canonical JSON a rule hands to :mod:`pipeline.workflow.run`: the stage, the scene,
        its sections for this scene, the scene fields it reads, and its named files. For a
        folder scene also the scene's input limit and the content fingerprint of each scene
        file the job reads, so that a replaced file reruns the job whatever its mtime."""
        ctx = self.contexts[scene]
        job = {
            "stage": stage.name,
            "module": stage.module,
            "scene": scene,
            "config": {name: ctx.section(name).model_dump(mode="json") for name in stage.config},
            "scene_fields": {f: getattr(ctx.scene, f) for f in stage.scene_fields},
            "params": stage.params(ctx) if stage.params else {},
            "inputs": {
                name: (fs if stage.inputs[name].many else (fs[0] if fs else None))
                for name, fs in self.inputs(stage, scene).items()
            },
            "outputs": {
                name: ([p.format(scene=scene) for p in ps] if stage.outputs[name].many else ps[0].format(scene=scene))
                if ps
                else None
                for name, ps in ((n, self.outputs(stage, scene).get(n, [])) for n in stage.outputs)
            },
        }
        if not ctx.synthetic:
            files = [f for name, i in stage.inputs.items() if i.scene for f in self.inputs(stage, scene)[name]]
            job["fingerprints"] = {f: self.fingerprints.of(f) for f in files}
            job["max_input_pixels"] = ctx.scene.max_input_pixels
        return canonical_json(job)

    # ---------------------------------------------------------------------------- per scene

    def scene_targets(self, scene: str, *, folder: str | None = None, suffix: str = "") -> list[str]:
        """Every output of every stage that applies to ``scene`` (optionally only those in
        ``results/<scene>/<folder>/`` ending in ``suffix``)."""
        out = [p for stage in self.stages.values() if self.applies(stage, scene) for p in self.job_outputs(stage.name, scene)]
        if folder is not None:
            out = [p for p in out if p.startswith(f"results/{scene}/{folder}/")]
        return [p for p in out if p.endswith(suffix)]

    def targets(self) -> list[str]:
        return [t for scene in self.contexts for t in self.scene_targets(scene)]

    def recorded_stages(self, scene: str) -> list[str]:
        """Stage names with a recording for ``scene``, in target order (the blueprint's tabs)."""
        return [Path(p).stem for p in self.scene_targets(scene, folder="recordings", suffix=".rrd")]

