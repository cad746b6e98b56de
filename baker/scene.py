"""The scene model: every parameter of a bake, declared once with its default, unit and doc.

The CLI's `--set`, the docs (`capilla scene-docs`), the JSON schema (`capilla scene-schema`, which
the Blender panel is generated from) read the declarations below; nothing else restates a default.
Reading files, error messages, overrides and writing live in baker/scene_io.py.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    StrictInt,
    StrictStr,
    ValidationInfo,
    field_validator,
    model_serializer,
    model_validator,
)

from baker.limits import MAX_FRAME, NAME_BYTES, long_name

# Strict scalars: a string "0.5" where a number belongs is a mistake to report, not to guess.
Float = StrictFloat | StrictInt
Vec3 = tuple[Float, Float, Float]


def _fits_a_file_system(path: str) -> str:
    if "\0" in path:
        raise ValueError("holds a NUL character, which no file or folder name may hold")
    if (part := long_name(path)) is not None:
        raise ValueError(
            f"the name {part[:40]!r}... in this path is longer than the {NAME_BYTES} bytes a file "
            "or folder name may have"
        )
    return path


# A path the bake opens or creates: each of its names fits in a folder entry.
PathStr = Annotated[StrictStr, AfterValidator(_fits_a_file_system)]


def _param(
    default: Any,
    doc: str,
    unit: str = "",
    excludes: tuple[str, ...] = (),
    note: str = "",
    **limits: Any,
) -> Any:
    """One declaration: default, doc line (a tooltip in Blender) and unit, with pydantic limits
    (gt, ge, lt, ...); `excludes` names sibling keys that may not be given beside this one (the
    schema carries it, so the Blender export leaves them out); `note` is the longer story, which
    docs/scene.md prints under Notes."""
    extra: dict[str, Any] = {"unit": unit}
    if excludes:
        extra["excludes"] = list(excludes)
    if note:
        extra["note"] = note
    return Field(default, description=doc, json_schema_extra=extra, **limits)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class Domain(_Model):
    min: Vec3 = _param(
        (-4.0, -4.0, 0.0), "lower corner; fluid that leaves the domain is removed", "m"
    )
    max: Vec3 = _param((4.0, 4.0, 8.0), "upper corner", "m")

    @model_validator(mode="after")
    def _ordered(self) -> Domain:
        if any(lo >= hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("domain.min must be below domain.max on every axis")
        return self


class SceneSection(_Model):
    name: StrictStr = _param("untitled", "scene name, shown in progress and in the cache manifest")
    fps: Float = _param(24.0, "output frames per second", "1/s", gt=0, le=10000)
    frames: tuple[StrictInt, StrictInt] = _param(
        (1, 48),
        f"first and last frame, inclusive, from 0 to {MAX_FRAME} (Blender's last); the first "
        "frame is the state at t = 0",
    )
    gravity: Vec3 = _param((0.0, 0.0, -9.81), "gravitational acceleration (Z up)", "m/s^2")
    domain: Domain = _param(Domain(), "simulation bounds; particles that leave are removed")

    @field_validator("frames")
    @classmethod
    def _frames_ordered(cls, frames: tuple[int, int]) -> tuple[int, int]:
        if frames[0] > frames[1]:
            raise ValueError(f"frames {list(frames)} are reversed: first must be <= last")
        if frames[0] < 0:
            raise ValueError("frame numbers must be >= 0")
        if frames[1] > MAX_FRAME:
            raise ValueError(f"frame numbers go up to {MAX_FRAME} (got {frames[1]})")
        return frames


SIGMA_EXCLUDES = ("cohesion", "curvature")  # the coefficients sigma sets


class SurfaceTension(_Model):
    cohesion: Float = _param(
        5.0,
        "delta of Liu et al. eq. (1): Akinci 2013 cohesion coefficient; 0 disables",
        "m^4/(kg s^2)",
        note="The default pair 5 / 5 is the same at every particle size, and so is what it does "
        "(a drop of a given particle count behaves alike); its surface tension grows as r^2 (by "
        "the oscillation fit of Akinci's spline, docs/method.md): about 0.24 N/m at r = 0.5 mm, "
        "0.96 at 1 mm, 24 at 5 mm, 2,400 at 5 cm (water is 0.072: `sigma`). With it a "
        "515-particle drop falling up to twice its radius onto a board stays on it, calm, at "
        "r = 0.5 mm to 5 cm; with 1 / 1 it splashes off (docs/method.md).",
        ge=0,
    )
    curvature: Float = _param(
        5.0,
        "chi of Liu et al. eq. (3): surface-area minimisation coefficient; 0 disables",
        "m/s^2",
        ge=0,
    )
    normal_scale: Float | None = _param(
        None,
        "mu of Liu et al. eq. (4), scaling the surface normals; default: the support radius h",
        "m",
        gt=0,
    )
    sigma: Float | None = _param(
        None,
        "surface tension (water 0.072); sets cohesion and curvature, which it excludes",
        "N/m",
        note="sigma sets cohesion and curvature from the model's measured surface tension "
        "(baker/tension.py, docs/method.md), on the density spline: a resting drop's pressure is "
        "then 2 sigma / R within 14 % and its l = 2 period 6-13 % longer than Rayleigh's, from 10 "
        "to 16 particle radii across. On a board a drop of water's tension spreads further than "
        "on Akinci's spline and may run off; the coefficient defaults keep drops on boards "
        "(docs/method.md).",
        excludes=SIGMA_EXCLUDES,
        ge=0,
    )
    spline: Literal["auto", "akinci2013", "density"] = _param(
        "auto",
        "the cohesion force's shape; auto: density with sigma, akinci2013 with the coefficients",
        note="akinci2013 is Akinci's spline (seed eq. 2); density is the density kernel's slope "
        "(h / 24) abs(dW/dr), which the pressure solve absorbs in the bulk, so a settled drop "
        "flows (Akinci's makes it a soft solid whose pressure is not 2 sigma / R: "
        "docs/method.md).",
    )

    solver: Literal["explicit", "implicit"] = _param(
        "explicit",
        "how cohesion, curvature and adhesion are stepped: explicit, or implicit (linearised "
        "backward Euler)",
        note="implicit solves the three forces at the step's end positions, linearised (Jeske et "
        "al. 2023's approach on capilla's own forces and calibration; docs/method.md, \"Implicit "
        'surface tension"), with one correction about the predicted positions: no capillary '
        "time-step bound, so 1.8-2.9 times fewer steps where it set dt, and the Laplace, Rayleigh "
        "and contact-angle checks hold; but each step costs more, 0.68-0.95 times explicit's "
        "speed per simulated second, which is why explicit is the default.",
    )

    @model_validator(mode="after")
    def _sigma_or_coefficients(self) -> SurfaceTension:
        given = sorted(set(SIGMA_EXCLUDES) & self.model_fields_set)
        if self.sigma is not None and given:
            keys = " and ".join(f"fluid.surface_tension.{k}" for k in given)
            raise ValueError(
                f"fluid.surface_tension.sigma and {keys} exclude each other: give the surface "
                "tension in N/m or Akinci's coefficients, not both"
            )
        if self.sigma is not None and self.spline == "akinci2013":
            raise ValueError(
                "fluid.surface_tension.sigma and fluid.surface_tension.spline = 'akinci2013' "
                "exclude each other: sigma is fitted on the density spline (docs/method.md); "
                "give Akinci's coefficients for his spline"
            )
        return self

    @model_serializer(mode="wrap")
    def _dump_what_was_chosen(self, handler: Any) -> dict:
        """With sigma, the resolved scene keeps sigma alone, so that it loads again. A scene that
        leaves the spline to auto and gets Akinci's resolves as it did before the key existed,
        so the scene hash of its cache, and --resume, stay."""
        data = handler(self)
        if self.sigma is not None:
            for key in SIGMA_EXCLUDES:
                data.pop(key, None)
        if self.spline == "auto" and self.cohesion_spline == "akinci2013":
            data.pop("spline", None)
        # The solver's default stays out of the dump, so caches baked before it keep their hash.
        if self.solver == "explicit":
            data.pop("solver", None)
        return data

    @property
    def cohesion_spline(self) -> str:
        """The spline cohesion acts along: `spline`, with auto resolved."""
        if self.spline != "auto":
            return self.spline
        return "density" if self.sigma is not None else "akinci2013"

    def model_sigma(self, rest_density: float, h: float) -> float:
        """N/m: sigma as given, or the surface tension the coefficients give (baker/tension.py)."""
        if self.sigma is not None:
            return float(self.sigma)
        from baker.tension import sigma_of_coefficients

        mu = self.normal_scale or h
        return sigma_of_coefficients(
            self.cohesion, self.curvature, rest_density, h, mu, self.cohesion_spline
        )

    def coefficients(self, rest_density: float, h: float) -> tuple[float, float]:
        """(cohesion delta, curvature chi) to use: as given, or from sigma (baker/tension.py)."""
        if self.sigma is None:
            return float(self.cohesion), float(self.curvature)
        from baker.tension import coefficients

        return coefficients(self.sigma, rest_density, h, self.normal_scale or h)


# The colour of a source or emitter that sets none: a light water blue (linear RGB).
WATER_COLOR = (0.25, 0.55, 0.9)


class _Coloured(_Model):
    """A source or emitter: its liquid's colour, which particles and mesh vertices carry."""

    color: Vec3 = _param(
        WATER_COLOR,
        "colour of this liquid (linear RGB, each in [0, 1]), carried by its particles and mixed "
        "on the surface mesh",
        "RGB",
        note="Particles keep their source's colour. A mesh vertex gets the kernel-weighted mean "
        "of the colours of the particles within the meshing kernel's radius (4 r; the same "
        "weights as its velocity), so colours blend where liquids meet, over a few particle "
        "spacings; the liquids themselves do not mix.",
    )

    @field_validator("color")
    @classmethod
    def _unit_range(cls, color: tuple) -> tuple:
        if not all(0.0 <= c <= 1.0 for c in color):
            raise ValueError(f"color {list(color)}: each of red, green, blue must be in [0, 1]")
        return color

    @model_serializer(mode="wrap")
    def _color_when_set(self, handler: Any) -> dict:
        """The default colour stays out of the resolved scene, so caches baked before the key
        existed keep their scene hash (and --resume)."""
        data = handler(self)
        if tuple(float(c) for c in self.color) == WATER_COLOR:
            data.pop("color", None)
        return data


class _Source(_Coloured):
    velocity: Vec3 = _param((0.0, 0.0, 0.0), "initial velocity of this fluid", "m/s")


class BoxSource(_Source):
    shape: Literal["box"]
    min: Vec3 = _param(..., "lower corner of the fluid block", "m")
    max: Vec3 = _param(..., "upper corner of the fluid block", "m")

    @model_validator(mode="after")
    def _ordered(self) -> BoxSource:
        if any(lo >= hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("min must be below max on every axis")
        return self


class SphereSource(_Source):
    shape: Literal["sphere"]
    center: Vec3 = _param(..., "centre of the fluid ball", "m")
    radius: Float = _param(..., "radius of the fluid ball", "m", gt=0)


class MeshSource(_Source):
    shape: Literal["mesh"]
    path: PathStr = _param(..., "watertight mesh (any format trimesh reads), filled with fluid")


Source = Annotated[BoxSource | SphereSource | MeshSource, Field(discriminator="shape")]


class Keyframe(_Model):
    time: Float = _param(..., "time of this pose", "s")
    translation: Vec3 = _param((0.0, 0.0, 0.0), "translation t of world = R x + t", "m")
    rotation_euler: Vec3 = _param(
        (0.0, 0.0, 0.0), "rotation R as XYZ Euler angles (Blender's default order)", "degrees"
    )


def _keys_in_order(cls, keys: list[Keyframe]) -> list[Keyframe]:
    """A `keyframe` list's check (boundaries and emitters): keys in increasing time."""
    for i in range(1, len(keys)):
        if keys[i].time <= keys[i - 1].time:
            raise ValueError(
                f"keyframe[{i}].time ({keys[i].time}) must be later than keyframe[{i - 1}]"
                f".time ({keys[i - 1].time}): keys go in increasing time"
            )
    return keys


DRYING_TIME = 1.0  # s, boundary[].drying_time's default


class _Boundary(_Model):
    name: StrictStr = _param("", "name shown in messages and kept in boundary.npz")
    adhesion: Float = _param(
        0.0,
        "gamma of Liu et al. eq. (6): adhesion of fluid to this boundary",
        "m^4/(kg s^2)",
        ge=0,
    )
    friction: Float = _param(
        0.0,
        "kinematic viscosity between fluid and this boundary; 0 is free slip",
        "m^2/s",
        note="A no-slip wall (friction = fluid.viscosity) puts a dam break's front 15 % behind "
        "Martin & Moyce's, free slip 2 % (docs/method.md).",
        ge=0,
    )
    contact_angle: Float | None = _param(
        None,
        "equilibrium contact angle of the liquid on this solid (Young), 30-155; excludes adhesion",
        "degrees",
        excludes=("adhesion",),
        note="contact_angle sets the solid's weight in the surface normals and an adhesion from a "
        "calibration on sessile drops (baker/wetting.py, docs/method.md): a drop of 10 or 16 "
        "particle radii settles within 5 degrees of it (below 45 degrees, of 16 or more: smaller "
        "ones settle to whole particle layers). It needs surface tension (sigma or the "
        "coefficients), and is calibrated with sigma.",
        ge=30,
        le=155,
    )
    contact_angle_hysteresis: Float = _param(
        0.0,
        "advancing minus receding contact angle: pins drops below Furmidge's tilt; needs "
        "contact_angle",
        "degrees",
        note="Each drop's wetted base is held in place as one body (Coulomb's law) up to "
        "sigma (cos theta_R - cos theta_A) / pi per unit length of its contact line, theta_A "
        "and theta_R half the hysteresis either side of contact_angle, which a round base of "
        "width w sums to Furmidge's w sigma (cos theta_R - cos theta_A): a drop on an incline "
        "stays below Furmidge's angle and slides above it (measured between 0.8 and 1.25 times "
        "it, docs/method.md). A base held this way spreads only as liquid reaches the wall at "
        "its rim: a drop set down settles steeper than the advancing angle (109 degrees at "
        "90 +- 10).",
        ge=0,
        le=180,
    )
    drying_time: Float = _param(
        DRYING_TIME,
        "time the wetness map of this obstacle takes to fade from 1 (touched) to 0 (dry)",
        "s",
        note="Each boundary particle is wet (1) while fluid lies within the support radius h of "
        "it, checked at every frame, and dries linearly to 0 over drying_time after the fluid "
        "leaves. The USD export maps it to the collider's mesh vertices as the time-sampled "
        "vertex primvar `wetness`.",
        gt=0,
    )
    inside: StrictBool = _param(False, "true: a container whose inside holds the fluid (a tank)")
    keyframe: list[Keyframe] = _param(
        [],
        "rigid motion (baker/motion.py): the shape is in the boundary's own space, world = R x + "
        "translation; linear translation and slerp rotation between keys, the pose holds outside",
    )

    @model_validator(mode="after")
    def _one_wetting_model(self) -> _Boundary:
        if self.contact_angle is not None and "adhesion" in self.model_fields_set:
            raise ValueError(
                "contact_angle and adhesion exclude each other: give the contact angle in degrees "
                "or the seed's adhesion coefficient, not both"
            )
        if self.contact_angle is None and self.contact_angle_hysteresis > 0:
            raise ValueError(
                "contact_angle_hysteresis needs contact_angle: the hysteresis is the spread of "
                "angles around it"
            )
        if self.contact_angle is not None:
            half = 0.5 * self.contact_angle_hysteresis
            if self.contact_angle - half < 0 or self.contact_angle + half > 180:
                raise ValueError(
                    f"contact_angle {self.contact_angle:g} +- half the hysteresis "
                    f"({half:g}) leaves 0-180 degrees: lower contact_angle_hysteresis"
                )
        return self

    @model_serializer(mode="wrap")
    def _dump_wetting_when_set(self, handler: Any) -> dict:
        """The wetting and wetness keys stay out of the resolved scene while unset (at their
        defaults), so caches baked before they existed keep their scene hash (and --resume)."""
        data = handler(self)
        if self.contact_angle is None:
            data.pop("contact_angle", None)
            if self.contact_angle_hysteresis == 0:
                data.pop("contact_angle_hysteresis", None)
        else:
            # The angle sets the adhesion (baker/wetting.py): the default's value is not the
            # one used, and a dump carrying it would not validate again (the bake re-reads it).
            data.pop("adhesion", None)
        if float(self.drying_time) == DRYING_TIME:
            data.pop("drying_time", None)
        return data

    _keys_in_order = field_validator("keyframe")(classmethod(_keys_in_order))


class BoxBoundary(_Boundary):
    shape: Literal["box"]
    min: Vec3 = _param(..., "lower corner of the box", "m")
    max: Vec3 = _param(..., "upper corner of the box", "m")

    @model_validator(mode="before")
    @classmethod
    def _no_deform(cls, data: Any) -> Any:
        if isinstance(data, dict) and "deform" in data:
            raise ValueError(
                'deform is for mesh boundaries only (shape = "mesh"): a box has no vertices '
                "to animate; give the deforming solid as a mesh"
            )
        return data

    @model_validator(mode="after")
    def _ordered(self) -> BoxBoundary:
        if any(lo >= hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("min must be below max on every axis")
        return self


class MeshBoundary(_Boundary):
    shape: Literal["mesh"]
    path: PathStr = _param(
        ..., "mesh file (any format trimesh reads), sampled into boundary particles"
    )
    deform: PathStr | None = _param(
        None,
        "vertex-animation file (.npz of times, points, faces) the mesh follows from its rest pose",
        excludes=("keyframe",),
        note="The file (baker/deform_file.py) gives every vertex's world position at each of its "
        "times, linear between them; it must have the vertex count of the mesh at `path` as read "
        "without merging vertices, in the file's order, and as many triangles, whose indices it "
        "gives. The boundary particles ride on the triangles, resampled where a triangle "
        'stretches (docs/method.md, "Deforming obstacles"). Excludes keyframe.',
    )

    @model_validator(mode="after")
    def _deform_or_keyframes(self) -> MeshBoundary:
        if self.deform is not None and self.keyframe:
            raise ValueError(
                "deform and keyframe exclude each other: a deforming mesh's file gives its "
                "vertices in the world at every time, rigid motion included"
            )
        return self

    @model_serializer(mode="wrap")
    def _dump_deform_when_set(self, handler: Any) -> dict:
        """deform stays out of the resolved scene while unset, so caches baked before it existed
        keep their scene hash (and --resume); the wetting keys as _Boundary leaves them out."""
        data = self._dump_wetting_when_set(handler)
        if self.deform is None:
            data.pop("deform", None)
        return data


Boundary = Annotated[BoxBoundary | MeshBoundary, Field(discriminator="shape")]


def _ends_after_start(cls, end: float | None, info: ValidationInfo) -> float | None:
    """An emitter's `end` check: after its start."""
    start = info.data.get("start", 0.0)
    if end is not None and end <= start:
        raise ValueError(f"end ({end}) must be after start ({start})")
    return end


EMITTER_KEYFRAME_NOTE = (
    "An emitter with keys is a rigid body like a keyframed boundary: its geometry (a disk's "
    "center and normal, a mesh's vertices) is in its own space, world = R x + translation. A "
    "disk's layer k is laid at the pose of its own time t_k and moves on with the nozzle's "
    "velocity (speed along the posed normal plus the nozzle's rigid velocity at each node); a "
    "particle is left out where fluid lies nearer than 3/4 of a spacing, and while it emits a "
    "moving nozzle moves at most time_step.cfl h a step (docs/moving.md)."
)


class _Emitter(_Coloured):
    """What every emitter shape checks (its fields are its shape's own, declared in the order
    its resolved scene keeps): end after start, keys in order."""

    _end_after_start = field_validator("end", check_fields=False)(classmethod(_ends_after_start))
    _keys_in_order = field_validator("keyframe", check_fields=False)(classmethod(_keys_in_order))

    @model_serializer(mode="wrap")
    def _color_when_set(self, handler: Any) -> dict:
        """Without the keyframe list while it is empty, so that scenes written before emitters
        moved keep their resolved scene and hash (and --resume)."""
        data = _Coloured._color_when_set(self, handler)
        if not self.keyframe:
            data.pop("keyframe", None)
        return data


class DiskEmitter(_Emitter):
    shape: Literal["disk"]
    center: Vec3 = _param(..., "centre of the nozzle", "m")
    normal: Vec3 = _param(..., "flow direction (normalised; must not be zero)")
    radius: Float = _param(..., "nozzle radius", "m", gt=0)
    speed: Float = _param(
        ..., "speed of the fluid leaving the nozzle along the normal", "m/s", gt=0
    )
    start: Float = _param(0.0, "time the flow starts", "s", ge=0)
    end: Float | None = _param(None, "time the flow stops; default: it runs to the end", "s")
    keyframe: list[Keyframe] = _param(
        [],
        "rigid motion of the nozzle (baker/motion.py): center and normal in its own space, world "
        "= R x + translation, keyed like a boundary's",
        note=EMITTER_KEYFRAME_NOTE,
    )

    @field_validator("normal")
    @classmethod
    def _normal_nonzero(cls, n: tuple) -> tuple:
        if sum(c * c for c in n) < 1e-24:
            raise ValueError("the normal has zero length: give the flow direction")
        return n


class MeshEmitter(_Emitter):
    shape: Literal["mesh"]
    path: PathStr = _param(
        ..., "watertight mesh (any format trimesh reads) whose volume fills with fluid"
    )
    rate: Float = _param(
        ...,
        "volume of fluid this emitter adds a second (particle count times (2r)^3)",
        "m^3/s",
        note="A mesh emitter puts new particles on the particle lattice inside its (posed) mesh, "
        "where no fluid lies nearer than 0.9 spacings and no boundary particle nearer than a "
        "spacing, nearest the mesh's middle first, so that its particle count times (2r)^3 "
        "follows rate times the time since start; while the mesh is full the count falls "
        "behind and catches up when fluid leaves it (docs/moving.md).",
        gt=0,
    )
    velocity: Vec3 = _param(
        (0.0, 0.0, 0.0),
        "initial velocity of the fluid it adds (world axes); a moving emitter adds its own",
        "m/s",
    )
    start: Float = _param(0.0, "time the flow starts", "s", ge=0)
    end: Float | None = _param(None, "time the flow stops; default: it runs to the end", "s")
    keyframe: list[Keyframe] = _param(
        [],
        "rigid motion of the mesh (baker/motion.py): world = R x + translation, keyed like a "
        "boundary's",
        note=EMITTER_KEYFRAME_NOTE,
    )


Emitter = Annotated[DiskEmitter | MeshEmitter, Field(discriminator="shape")]


def default_viscosity(particle_radius: float) -> float:
    """nu = 0.01 m^2/s (r / 0.05 m)^1.5: the particle-scale Reynolds number h sqrt(g h) / nu of the
    examples' 0.01 at r = 5 cm, at every size. With it (and Akinci's coefficients, whose surface
    tension scales as h^2) a scene scaled with its particles is the same simulation in units of h
    and sqrt(h / g), and the viscous bound stays twice the force bound of fluid at rest."""
    return 0.01 * (particle_radius / 0.05) ** 1.5


class Fluid(_Model):
    particle_radius: Float = _param(
        0.05, "particle radius r; spacing is 2r and the kernel support h = 4r", "m", gt=0, le=10
    )
    rest_density: Float = _param(1000.0, "rest density rho0", "kg/m^3", gt=0)
    viscosity: Float | None = _param(
        None,
        "kinematic viscosity nu (water is 1e-6); unset: 0.01 (r / 0.05 m)^1.5",
        "m^2/s",
        note="The unset default is what SPH needs to stay smooth, and it keeps a scene's "
        "behaviour the same at every particle size (docs/method.md).",
        ge=0,
    )
    viscosity_form: Literal["monaghan", "morris"] = _param(
        "monaghan",
        "the viscosity between fluid particles: monaghan (along x_ij) or morris (along v_ij)",
        note="morris has no grad div (bulk) part and damps a rigid spin; neither form rings a "
        "water drop down at Lamb's rate at 10-20 r (docs/method.md, "
        '"Damping of a ringing drop"). Boundary friction keeps monaghan\'s form.',
    )
    surface_tension: SurfaceTension = _param(SurfaceTension(), "Akinci 2013 surface tension")
    # Before `source`, whose validator sees the emitters: a scene may start empty and fill.
    emitter: list[Emitter] = _param(
        [],
        "inflow during the bake (baker/emitters.py): disk (center, normal, radius, speed), mesh "
        "(path, rate)",
    )
    source: list[Source] = _param(
        [],
        "initial fluid volumes: box (min, max), sphere (center, radius), mesh (path)",
        validate_default=True,
    )

    @model_validator(mode="before")
    @classmethod
    def _viscosity_for_the_radius(cls, data: Any) -> Any:
        """Fill an unset viscosity from the particle radius, so that the resolved scene shows it."""
        if isinstance(data, dict) and data.get("viscosity") is None:
            field = cls.model_fields["particle_radius"]
            r = data.get("particle_radius", field.default)
            # Only a radius the model accepts; a bad one is reported as such by its own check.
            largest = next(m.le for m in field.metadata if getattr(m, "le", None) is not None)
            if isinstance(r, int | float) and not isinstance(r, bool) and 0 < r <= largest:
                data = {**data, "viscosity": default_viscosity(r)}
        return data

    @field_validator("source")
    @classmethod
    def _has_fluid(cls, sources: list, info: ValidationInfo) -> list:
        if not sources and not info.data.get("emitter"):
            raise ValueError(
                "the scene has no fluid; add at least one [[fluid.source]] or [[fluid.emitter]]"
            )
        return sources


class Solver(_Model):
    max_density_error: Float = _param(
        0.001, "IISPH stops when the mean density error is below this fraction", "", gt=0, lt=1
    )
    min_iterations: StrictInt = _param(2, "fewest pressure iterations a step", "", ge=1)
    max_iterations: StrictInt = _param(100, "most pressure iterations a step", "", ge=1, le=100000)
    relaxation: Float = _param(0.5, "relaxed Jacobi factor omega of IISPH", "", gt=0, le=1)

    @model_validator(mode="after")
    def _iterations_ordered(self) -> Solver:
        if self.min_iterations > self.max_iterations:
            raise ValueError("min_iterations must be <= max_iterations")
        return self


class TimeStep(_Model):
    mode: Literal["adaptive", "fixed"] = _param(
        "adaptive", "adaptive (Liu et al. eq. 10) or fixed dt"
    )
    cfl: Float = _param(
        0.2, "lambda_v of Liu et al. eq. (8): dt <= cfl * h / v_max", "", gt=0, le=1
    )
    force: Float = _param(
        0.25,
        "lambda_f of Liu et al. eq. (9), Monaghan's form: dt <= force * sqrt(h / a_max)",
        "",
        gt=0,
        le=1,
    )
    capillary: Float = _param(
        1.0,
        "safety factor of the capillary bound dt <= capillary / omega_c; 0 disables",
        "",
        note="omega_c is the fastest cohesion/curvature oscillation of the rest lattice "
        "(baker/timestep.py); a fixed dt goes unstable near omega_c dt = 2.5.",
        ge=0,
        le=1,
    )
    viscous: Float = _param(
        1.0,
        "safety factor of the viscous bound dt <= viscous / omega_v; 0 disables",
        "",
        note="omega_v = 57 nu / h^2 is the fastest viscous decay of the rest lattice, nu the "
        "largest of fluid.viscosity and any boundary friction (baker/timestep.py); forward "
        "Euler's limit is omega_v dt = 2.",
        ge=0,
        le=1,
    )
    dt_max: Float = _param(0.005, "largest time step", "s", gt=0)
    dt_min: Float = _param(
        1e-7, "a step below this means the bake became unstable (exit 3)", "s", gt=0
    )
    dt: Float = _param(0.001, "the time step when mode = fixed", "s", gt=0)

    @model_validator(mode="after")
    def _floor_below_ceiling(self) -> TimeStep:
        if self.dt_min >= self.dt_max:
            raise ValueError("dt_min must be below dt_max")
        # A step below dt_min counts as unstable; a fixed one far below would also never end
        # (1e-300 s: 4e297 steps a frame).
        if self.mode == "fixed" and self.dt < self.dt_min:
            raise ValueError(
                f"time_step.dt ({self.dt:g} s) is below time_step.dt_min ({self.dt_min:g} s), "
                "under which a step counts as unstable: give a longer fixed step"
            )
        return self


class Output(_Model):
    cache: PathStr = _param(
        "cache", "cache folder, relative to the scene file unless --cache is given"
    )
    checkpoint_every: StrictInt = _param(
        10,
        "frames between kept checkpoints, which `capilla bake --from-frame` re-bakes from",
        "frames",
        note="A resume continues from the last frame baked whatever this is (that checkpoint is "
        "overwritten every frame); every this many frames the state is also kept, at full "
        "precision: about 100 bytes a particle each (position, velocity, pressure acceleration "
        "and pressure in float64, id, age, source), so 10 kept checkpoints of 100,000 particles "
        "take 100 MB. `capilla info` shows the checkpoints' size. This key does not change the "
        "simulation: a resume may change it.",
        ge=1,
    )


class Scene(_Model):
    scene: SceneSection = _param(SceneSection(), "scene-wide settings")
    fluid: Fluid = _param(..., "the liquid")
    boundary: list[Boundary] = _param([], "solids and containers, sampled into boundary particles")
    solver: Solver = _param(Solver(), "IISPH pressure solver")
    time_step: TimeStep = _param(TimeStep(), "time stepping, Liu et al. section 3")
    output: Output = _param(Output(), "cache output")

    @model_validator(mode="after")
    def _wetting_needs_tension(self) -> Scene:
        tension = self.fluid.surface_tension
        without = tension.sigma == 0 or (
            tension.sigma is None and tension.cohesion == 0 and tension.curvature == 0
        )
        for i, b in enumerate(self.boundary):
            if b.contact_angle is not None and without:
                raise ValueError(
                    f"boundary[{i}].contact_angle needs surface tension: the liquid has none "
                    "(fluid.surface_tension), so it has no angle to keep"
                )
        return self

    @property
    def support_radius(self) -> float:
        return 4.0 * self.fluid.particle_radius

    @property
    def spacing(self) -> float:
        return 2.0 * self.fluid.particle_radius

    def frame_time(self, frame: int) -> float:
        """Simulated time of an output frame: t = (frame - first) / fps."""
        return (frame - self.scene.frames[0]) / self.scene.fps
