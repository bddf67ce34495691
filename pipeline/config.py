"""Configuration: the base of every stage's config model, the scenes, and the validation of a
whole config file.

Each stage declares the models of the config sections it reads (in its stage module); the
model of a whole ``config.yaml`` is built from those declarations
(:func:`build_config_model`, called by :mod:`pipeline.workflow.registry`) and validated before
any job runs. Any section may also be given under a scene (``scenes.<name>.<section>``): it is
merged over the global section and validated by the same model, so one config can hold scenes
with different settings. Each job then receives only the sections its stage reads, for its
scene, as canonical JSON (:func:`canonical_json`): keys sorted, numbers in the model's types,
defaults spelled out. So re-ordering keys, writing ``3`` for ``3.0`` or spelling out a default
changes no job's params and reruns nothing, while a real change reruns exactly the jobs that
read it.

Every model forbids unknown keys and is frozen; bounds and the reason for each default sit next
to the field.
"""

from __future__ import annotations

import difflib
import json
import re
import reprlib
import types
import typing
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

from pipeline.errors import ConfigError


class Section(BaseModel):
    """Base of every config model: unknown keys are refused, values are frozen, and booleans
    and integers are strict: a flag is ``true`` or ``false`` (not ``1``, ``"yes"`` or ``"on"``
    in quotes), a count is a whole number (not ``true``, which pydantic would take as 1)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @field_validator("*", mode="before")
    @classmethod
    def _strict_bool_and_int(cls, value, info):
        return _strict(cls, value, info)


def _strict(cls, value, info):
    field = cls.model_fields.get(info.field_name)
    kinds = _scalar_kinds(field.annotation) if field is not None else set()
    if bool in kinds and not isinstance(value, bool) and not (kinds - {bool, type(None)}):
        raise ValueError("expected a boolean (true or false)")
    if isinstance(value, bool) and bool not in kinds and kinds & {int, float}:
        raise ValueError(f"expected a number, got the boolean {str(value).lower()}")
    return value


def _scalar_kinds(annotation) -> set:
    """The plain types an annotation admits (``int | None`` -> {int, NoneType})."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (Union, types.UnionType):
        return set().union(*(_scalar_kinds(a) for a in args))
    if typing.get_origin(annotation) is Annotated:
        return _scalar_kinds(args[0])
    return {annotation} if isinstance(annotation, type) else set()




Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
#: JPEG quality of a stage's images (OpenCV's IMWRITE_JPEG_QUALITY)
JpegQuality = Annotated[int, Field(ge=10, le=100)]
#: the largest output raster a stage may allocate (a guard against runaway canvases)
MaxOutputPixels = Annotated[int, Field(ge=1000, le=2_000_000_000)]


def check_matrix_shape(value):
    """Before a 3 x 3 matrix is validated: refuse another shape in one message (pydantic's
    own names a missing element, ``h1.2: Field required``, for a matrix of two rows)."""
    if isinstance(value, (list, tuple)):
        rows = [len(r) if isinstance(r, (list, tuple)) else None for r in value]
        if len(rows) != 3 or any(n != 3 for n in rows):
            if any(n is None for n in rows):
                given = "a list of numbers, not of rows"
            elif len(rows) != 3:
                given = f"{len(rows)} row(s)"
            else:
                given = f"rows of {', '.join(map(str, rows))} numbers"
            raise ValueError(f"must be 3 rows of 3 numbers, [[a, b, c], [d, e, f], [g, h, i]]; got {given}")
    return value


def check_homography(H: Matrix3) -> Matrix3:
    arr = np.asarray(H, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError("must hold finite numbers only")
    # <=: an all-zero matrix (det 0, norm 0) is singular as well
    if abs(np.linalg.det(arr)) <= 1e-12 * np.linalg.norm(arr) ** 3:
        raise ValueError(f"is singular (det {np.linalg.det(arr):.3g}); a homography must be invertible")
    return H


# ---------------------------------------------------------------------------------------- scenes

SCENE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
SceneKind = Literal["floore", "worksheet"]


class _SceneEntry(BaseModel):
    """Base of a scene's entry: as strict as a :class:`Section` (its discriminator ``source``
    excepted, which pydantic does not let a validator touch)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @field_validator("seed", "tile_size_m", "max_input_pixels", mode="before", check_fields=False)
    @classmethod
    def _strict_bool_and_int(cls, value, info):
        return _strict(cls, value, info)


class SyntheticScene(_SceneEntry):
    """A scene rendered from the embedded world."""

    source: Literal["synthetic"]
    kind: SceneKind = "floore"
    #: seed of the renderer (textures, sensor noise, simulated clicks)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    #: side of a floor tile; the seed's floor has 0.31 m tiles
    tile_size_m: float = Field(0.31, gt=0.01, le=5.0)


class FolderScene(_SceneEntry):
    """A user's own folder in the scene-folder layout (see README, "Your own scene").
    ``kind: calibration`` is a folder of checkerboard photographs alone (intrinsics only);
    ``kind: panorama`` a folder holding one pair to mosaic."""

    source: Literal["folder"]
    kind: Literal["floore", "worksheet", "calibration", "panorama"] = "floore"
    path: Path
    tile_size_m: float = Field(0.31, gt=0.01, le=5.0)
    #: the largest image the scene may hold, checked from each file's header before any job
    #: decodes it (so no job exceeds the memory it declares); 50 MP holds a 48 MP phone's photograph
    max_input_pixels: int = Field(50_000_000, ge=10_000, le=1_000_000_000)
    #: build only these stages of the scene, and the stages they read from (default: every
    #: stage of its kind); only their files need to be in the folder. Names are checked against
    #: the stages of the scene's kind when the config is read (``registry.load_config``)
    stages: list[str] | None = Field(None, min_length=1)

    @field_validator("path")
    @classmethod
    def _path_is_dir(cls, p: Path) -> Path:
        p = p.expanduser()
        if not p.exists():
            raise ValueError(
                f"folder {str(p)!r} does not exist (a relative path is taken from the config file's folder, ~ is your home)"
            )
        if not p.is_dir():
            raise ValueError(f"{str(p)!r} is a file; expected a scene folder")
        return p.resolve()


Scene = Annotated[Union[SyntheticScene, FolderScene], Field(discriminator="source")]




def deep_merge(base: dict, extra: dict) -> dict:
    """``extra`` merged over ``base`` (nested mappings key by key), as a new mapping; neither
    argument is changed."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


class ConfigBase(Section):
    """Base of the whole config's model; :func:`build_config_model` adds ``scenes`` and one
    field per section."""

    def section(self, scene: str, name: str) -> Section:
        """Section ``name`` as it applies to ``scene``: its ``scenes.<scene>.<name>`` entry
        (already merged over the global section) or the global section."""
        own = getattr(self.scenes[scene], name, None)
        return own if own is not None else getattr(self, name)

    @field_validator("scenes", check_fields=False)
    @classmethod
    def _scene_names(cls, scenes):
        for name in scenes:
            if not SCENE_NAME.match(name):
                raise ValueError(
                    f"scene name {name!r} must start with a letter or digit and hold only letters, digits, '_' and '-'"
                )
        return scenes

    @model_validator(mode="before")
    @classmethod
    def _merge_scene_sections(cls, data):
        # a scene's section is the global section with the scene's keys merged over it
        if not isinstance(data, dict) or not isinstance(data.get("scenes"), dict):
            return data
        names = set(cls.model_fields) - {"scenes"}
        scenes = {}
        for scene_name, entry in data["scenes"].items():
            if isinstance(entry, dict):
                entry = dict(entry)
                for key in names & set(entry):
                    glob = data.get(key, {})
                    if isinstance(entry[key], dict) and isinstance(glob, dict):
                        entry[key] = deep_merge(glob, entry[key])
            scenes[scene_name] = entry
        return {**data, "scenes": scenes}


def build_config_model(sections: dict[str, type[Section]], folder_sections: set[str]):
    """The model of a whole config: ``scenes`` (each scene may hold any of ``sections``; a
    folder scene only those in ``folder_sections``) and one field per section, defaulting to
    the section model's defaults."""
    optional = {name: (model | None, None) for name, model in sections.items()}
    synthetic = create_model("SyntheticSceneConfig", __base__=SyntheticScene, **optional)
    folder = create_model(
        "FolderSceneConfig", __base__=FolderScene, **{n: f for n, f in optional.items() if n in folder_sections}
    )
    scene = Annotated[Union[synthetic, folder], Field(discriminator="source")]
    fields = {name: (model, model()) for name, model in sections.items()}
    model = create_model("PipelineConfig", __base__=ConfigBase, scenes=(dict[str, scene], Field(min_length=1)), **fields)
    return model


#: how much of a bad value a message echoes: enough to recognise it, never a huge expansion
_ECHO = reprlib.Repr()
_ECHO.maxstring = _ECHO.maxother = 120
_ECHO.maxlist = _ECHO.maxtuple = 8
_ECHO.maxdict, _ECHO.maxlevel = 6, 3


def _echo(value, limit: int = 160) -> str:
    text = _ECHO.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _missing_source(entry: dict) -> str:
    """What a scene entry without a ``source`` key lacks, with the key it may have misspelt."""
    close = difflib.get_close_matches("source", [str(k) for k in entry], n=1, cutoff=0.6)
    hint = f"; is {close[0]!r} a misspelling of it?" if close else ""
    return f"no 'source' key: every scene needs source: synthetic or source: folder{hint}"


def _format_errors(err: ValidationError, source: str) -> str:
    lines = [f"{source}: {err.error_count()} invalid value(s):"]
    for e in err.errors():
        parts = list(e["loc"])
        if len(parts) > 2 and parts[0] == "scenes" and parts[2] in ("synthetic", "folder"):
            del parts[2]  # the scene's union member, not a key the user wrote
        loc = ".".join(str(p) for p in parts)
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check its spelling; see config.yaml for the allowed keys)"
        got = e.get("input")
        if e["type"] == "union_tag_not_found" and isinstance(got, dict):  # a scene without its source
            msg = _missing_source(got)
        elif e["type"] == "union_tag_invalid" and isinstance(got, dict):
            got, loc = got.get("source"), loc + ".source"
            close = difflib.get_close_matches(str(got).lower(), ("synthetic", "folder"), n=1, cutoff=0.6)
            msg = "empty" if got is None else "neither synthetic nor folder"
            msg += f"; did you mean {close[0]}?" if close else ""
        shown = "" if e["type"] in ("missing", "extra_forbidden") else f" (got {_echo(got)})"
        lines.append(f"  {loc or '<top level>'}: {msg}{shown}")
    return "\n".join(lines)


def validate_config(model, data: dict, source: str = "config"):
    """Validate a parsed config mapping with the whole config's ``model``.

    Raises
    ------
    ConfigError
        Naming every offending key path, the bad value and what is allowed.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping at the top level, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_errors(err, source)) from None


def canonical_json(value) -> str:
    """Canonical JSON text: sorted keys, no whitespace variation."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def parse_section(model: type[Section], value, what: str) -> Section:
    """Validate a section handed to a stage (a mapping or JSON text) with its model."""
    try:
        return model.model_validate_json(value) if isinstance(value, str) else model.model_validate(value)
    except ValidationError as err:
        raise ConfigError(_format_errors(err, what)) from None
