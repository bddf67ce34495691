"""How a stage is declared: its name, config sections, named inputs and outputs, memory and run
function, stated once in its stage module as ``STAGE = Stage(...)``.

Everything else is derived from the declarations: the Snakemake rules (``rules/stages.smk``
loops over them), the targets of each scene, the fields of the pipeline's config model, the
job a rule hands to its stage (:mod:`pipeline.workflow.run`) and the outputs removed when a
stage fails.

Paths
-----
Every path is relative to Snakemake's working directory. A stage's outputs live under
``results/<scene>/`` (``deliverables/``, ``metrics/``, ``recordings/``, ``work/``, and
``scene/`` for the renderer); its scene inputs are files of the scene folder (the rendered
``results/<scene>/scene/`` or the user's own folder).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from pipeline.workflow.context import SceneContext

__all__ = [
    "Memory",
    "Output",
    "Stage",
    "deliverable",
    "inputs_from",
    "metrics",
    "recording",
    "scene_file",
    "scene_files",
    "scene_output",
    "truth",
    "upstream",
    "work",
    "Work",
]

#: the names a path pattern may carry; ``{scene}`` stays a Snakemake wildcard
RESULTS = "results/{scene}"


# ----------------------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class Input:
    """One named input of a stage: ``paths(ctx)`` gives its files for one scene.

    ``many`` inputs reach the stage as a list of paths, the others as one path (or ``None``
    where ``optional`` and absent for that scene, as truth is for a folder scene).
    """

    resolve: Callable[[SceneContext], list[str]]
    many: bool = False
    optional: bool = False
    #: a photograph or image whose pixel count sizes the job's memory
    image: bool = False
    #: a file of the scene folder (a user's own file in a folder scene: tracked by content)
    scene: bool = False
    #: the setting that replaces the file (named where the file is missing)
    instead: str | None = None

    def paths(self, ctx: SceneContext) -> list[str]:
        return list(self.resolve(ctx))


def scene_file(name: str | Callable[[SceneContext], str], *, image: bool | None = None) -> Input:
    """A file of the scene folder, by its layout name or a function of the scene's context
    (the mosaic's pair, named in its config)."""

    def resolve(ctx):
        return [ctx.scene_path(name(ctx) if callable(name) else name)]

    is_image = image if image is not None else (not callable(name) and name.lower().endswith((".jpg", ".png")))
    return Input(resolve, image=is_image, scene=True)


def scene_files(names: Callable[[SceneContext], list[str]], *, image: bool = True) -> Input:
    """Several files of the scene folder (the calibration views), as a list."""
    return Input(lambda ctx: [ctx.scene_path(n) for n in names(ctx)], many=True, image=image, scene=True)


def inputs_from(
    resolve: Callable[[SceneContext], list[str]], *, many: bool = True, scene: bool = False, instead: str | None = None
) -> Input:
    """Files found by a function of the scene's context (the metrics of every stage); with
    ``scene``, files of the scene folder that only some scenes or settings need (check_ext.jpg,
    a clicked pairs file), and ``instead``, the setting that replaces such a file."""
    return Input(resolve, many=many, scene=scene, instead=instead)


def truth(name: str) -> Input:
    """A truth file of a rendered scene; ``None`` for a folder scene, which has no truth."""
    return Input(lambda ctx: [ctx.scene_path(name)] if ctx.synthetic else [], optional=True)


def upstream(stage: str, output: str, *, optional: bool = False, when: Callable | None = None) -> Input:
    """A named output of another stage for the same scene (an edge of the DAG). With ``when``,
    only for the scenes where ``when(ctx)`` holds (``None`` elsewhere)."""

    def resolve(ctx):
        if when is not None and not when(ctx):
            return []
        return ctx.output_of(stage, output)

    return Input(resolve, optional=optional or when is not None)


# ---------------------------------------------------------------------------------------- outputs


@dataclass(frozen=True)
class Output:
    """One named output: a path pattern under ``results/{scene}/`` (a list of them where
    ``names`` depends on the scene's config), with its report caption where it is shown."""

    folder: str
    names: Callable[[SceneContext], list[str]] | str | None = None
    caption: str | None = None
    section: str | None = None
    #: ``None``: the name given; otherwise the stage's own name with this suffix
    suffix: str | None = None
    #: a name that depends on the scene but is one file (or none): a path, not a list
    single: bool = False

    def patterns(self, ctx: SceneContext, stage: str) -> list[str]:
        if self.names is None:
            names = [f"{stage}{self.suffix}"]
        elif callable(self.names):
            names = list(self.names(ctx))
        else:
            names = [self.names]
        return [f"{RESULTS}/{self.folder}/{n}" for n in names]

    @property
    def many(self) -> bool:
        return callable(self.names) and not self.single


def deliverable(
    name: str | Callable[[SceneContext], list[str]],
    *,
    caption: str | None = None,
    section: str | None = None,
    single: bool = False,
) -> Output:
    """A deliverable (the seeds' file names) in ``results/<scene>/deliverables/``; with a
    ``caption`` (a file in ``report/``) and its seed ``section`` it is shown in the report.
    ``name`` may be a function of the scene's context giving the list of names (``single``:
    at most one, passed on as one path)."""
    return Output("deliverables", name, caption=caption, section=section, single=single)


def work(name: str) -> Output:
    """An intermediate file for other stages, in ``results/<scene>/work/``."""
    return Output("work", name)


def metrics(name: str | None = None, *, caption: str | None = None, section: str | None = None) -> Output:
    """The stage's metrics, ``results/<scene>/metrics/<stage>.json`` unless named."""
    return Output("metrics", name, caption=caption, section=section, suffix=".json" if name is None else None)


def recording(name: str | None = None) -> Output:
    """The stage's Rerun recording, ``results/<scene>/recordings/<stage>.rrd`` unless named."""
    return Output("recordings", name, suffix=".rrd" if name is None else None)


def scene_output(name: str | Callable[[SceneContext], list[str]]) -> Output:
    """A file the renderer writes into the scene folder ``results/<scene>/scene/``."""
    return Output("scene", name)


# ----------------------------------------------------------------------------------------- memory


@dataclass(frozen=True)
class Memory:
    """A job's declared memory: ``base_mb`` plus ``per_mpx_mb`` for every megapixel of the
    largest image among its inputs, or (``of_render``) of the samples the renderer traces."""

    base_mb: int
    per_mpx_mb: float = 0.0
    of_render: bool = False

    def mb(self, megapixels: float) -> int:
        return int(round(self.base_mb + self.per_mpx_mb * max(megapixels, 0.0)))


@dataclass(frozen=True)
class Work:
    """A job's expected CPU time on one core: ``base_s`` plus ``per_mpx_s`` for every megapixel
    of the largest image among its inputs, or (``of_render``) for every million samples the
    renderer traces. It only ranks the jobs ready at one time (:meth:`Plan.priority`): an
    estimate that is off costs time, never a result."""

    base_s: float
    per_mpx_s: float = 0.0
    of_render: bool = False

    def seconds(self, megapixels: float) -> float:
        return self.base_s + self.per_mpx_s * max(megapixels, 0.0)


# ------------------------------------------------------------------------------------------ stage


@dataclass(frozen=True)
class Stage:
    """The one declaration of a stage.

    Parameters
    ----------
    name : str
        The rule's name, the log's name (``logs/<scene>/<name>.log``) and the one-line
        failure's prefix.
    run : str
        ``"module:function"`` called with the :class:`~pipeline.workflow.job.Job`.
    config : dict
        Config sections the stage reads, name -> model; the first is its own. A section may be
        read by several stages (``arm``); every reader names the same model.
    kinds, sources : tuple of str
        The scenes it applies to (scene ``kind`` and ``source``).
    inputs, outputs : dict
        Named inputs (:func:`scene_file`, :func:`upstream`, :func:`truth`, ...) and outputs
        (:func:`deliverable`, :func:`metrics`, :func:`recording`, ...).
    scene_fields : tuple of str
        Fields of the scene's own entry the stage reads (``seed``, ``tile_size_m``).
    memory : Memory
    work : Work
        Its expected CPU time. The job's scheduling priority is derived from it: the expected
        time of the longest chain of the scene's jobs that starts with this one
        (:meth:`~pipeline.workflow.plan.Plan.priority`), so that of the jobs ready at the same
        time, the one that the most work waits for starts first.
    summary : bool
        A run-level stage (the metrics table, the blueprint) whose inputs are other stages'
        outputs of the same scene; it is not itself a part of the targets it collects.
    """

    name: str
    run: str
    config: dict[str, type] = field(default_factory=dict)
    kinds: tuple[str, ...] = ("floore",)
    sources: tuple[str, ...] = ("synthetic", "folder")
    inputs: dict[str, Input] = field(default_factory=dict)
    outputs: dict[str, Output] = field(default_factory=dict)
    scene_fields: tuple[str, ...] = ()
    memory: Memory = Memory(400)
    work: Work = Work(0.2)
    summary: bool = False
    #: extra condition on the scene entry
    applies: Callable[[Any], bool] | None = None
    #: values for the job computed from the scene's context (``job.params``)
    params: Callable[[SceneContext], dict] | None = None

    @property
    def module(self) -> str:
        return self.run.split(":")[0]

    @property
    def log(self) -> str:
        """The pattern of its jobs' logs, ``{scene}`` a Snakemake wildcard."""
        return f"logs/{{scene}}/{self.name}.log"

    def applies_to(self, scene) -> bool:
        if scene.kind not in self.kinds or scene.source not in self.sources:
            return False
        return self.applies is None or self.applies(scene)
