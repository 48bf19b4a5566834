"""What is measured, as data: the measurement table and the joint roles it refers to (no bpy).

Every measurement is defined **on the template** (the model's mean body) in terms of joint *roles*
(found by name, so any model whose joints are named the usual way gets them) and surface landmarks
picked once per model on the template mesh; evaluating it on another identity uses the same joints
and landmark vertices, so the measurement follows the body (a waist stays at the waist of a tall,
heavy or petite body). The tables below are read by :class:`~atlas_addon.core.measure.Measurer`.

Kinds
-----
* ``length`` measurements come from the skeleton (and the surface at the crown, soles and crotch);
  the solver (:mod:`.solver`) reaches length targets through the skeleton latents and attributes.
* ``girth`` measurements are tape-measure circumferences of plane sections
  (:mod:`.geometry`); the solver reaches them through the surface shape.

Girth planes
------------
A girth is the convex-hull perimeter of the section of a *region* (the vertices whose dominant skin
weight belongs to a set of joints) by a plane:

* ``normal="up"`` — a horizontal plane through a **landmark vertex** (torso girths, as a tailor
  measures them standing): the level is chosen on the template (the front-most chest point for the
  bust, the narrowest level for the waist, the widest for the hips, ...), a region vertex on that
  level becomes the landmark, and on any identity the plane passes through that vertex.
* ``normal="axis"`` — a plane perpendicular to a bone segment ``axis`` at a fraction of its length
  (limb and neck girths): the fraction is chosen on the template (fullest thigh and calf, fullest
  upper arm, narrowest neck) and follows the skeleton on any identity.

Search ranges are fractions of the segment ``axis`` (for horizontal planes: of its vertical
extent), ``pick`` says what the template level is: ``min``/``max`` girth in the range, ``front``
(the front-most region vertex in the range, the bust point), ``between`` (a fraction of the way
between two other girths' landmark levels, the under-bust fold), ``at`` (the range centre).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "GIRTHS",
    "LENGTHS",
    "MEASUREMENT_NAMES",
    "ROLES",
    "Girth",
    "Length",
    "Role",
    "label",
    "unit_kind",
]


@dataclass(frozen=True)
class Role:
    """A joint found by name tokens (``naming.name_tokens``): any of ``words``, none of ``exclude``;
    ``sided`` roles are looked up once per side (L, R). ``lowest`` picks the first match in joint
    order (parents precede children) — e.g. the lowest neck joint."""

    words: tuple[str, ...]
    sided: bool = False
    exclude: tuple[str, ...] = ("twist", "end")


ROLES: dict[str, Role] = {
    "pelvis": Role(("pelvis", "hips")),
    "neck": Role(("neck",)),
    "head": Role(("head",)),
    "hip": Role(("hip", "thigh", "upleg", "upperleg", "femur"), sided=True),
    "knee": Role(("knee", "lowleg", "lowerleg", "shin", "tibia"), sided=True),
    "ankle": Role(("ankle", "talocrural"), sided=True),
    "shoulder": Role(("shoulder", "upperarm", "uparm", "humerus"), sided=True),
    "elbow": Role(("elbow", "forearm", "lowarm", "lowerarm"), sided=True),
}

#: region name -> the vertices (by dominant skin weight) a girth's section may use:
#:   ("except", subtrees...)  every body vertex except those of the listed joint subtrees
#:                            ("arms": each shoulder and below, "head": the head and below,
#:                            "lower_legs": each knee and below)
#:   ("path", a, b)           joint a and the joints between a and b on the chain (b excluded)
#: The tape then goes around the section loops that enclose the girth's axis point (a hand or the
#: chin tip cut by the same plane is a separate loop and is left out).
REGIONS: dict[str, tuple[str, ...]] = {
    "torso": ("except", "arms", "head", "lower_legs"),
    "neck": ("except", "arms", "lower_legs"),
    "thigh": ("path", "hip", "knee"),
    "calf": ("path", "knee", "ankle"),
    "upper_arm": ("path", "shoulder", "elbow"),
}


@dataclass(frozen=True)
class Girth:
    """A tape-measure circumference (see the module docstring)."""

    name: str
    label: str
    region: str
    normal: str  # "up" | "axis"
    axis: tuple[str, str]  # joint roles (a, b) of the segment that places the plane
    search: tuple[float, float]  # range of fractions along the segment, searched on the template
    pick: str  # "min" | "max" | "front" | "between" | "at"
    anchor: str = "side"  # landmark vertex of a horizontal plane: "side" | "front" | "back"
    between: tuple[str, str, float] = ("", "", 0.0)  # pick="between": (girth a, girth b, fraction)
    sided: bool = False  # measured on the left and right and averaged
    description: str = ""


@dataclass(frozen=True)
class Length:
    """A length measurement; ``kind`` selects how the Measurer computes it."""

    name: str
    label: str
    kind: str  # "stature" | "arm_span" | "hip_height" | "shoulder_width" | "crotch_height" | "inseam"
    description: str = ""


LENGTHS: tuple[Length, ...] = (
    Length("height", "Height", "stature", "crown to sole, standing (surface)"),
    Length("arm_span", "Arm span", "arm_span", "fingertip to fingertip, arms straight out (skeleton)"),
    Length("leg_length", "Leg length", "hip_height", "hip joint centres above the sole (skeleton)"),
    Length("shoulder_width", "Shoulder width", "shoulder_width", "between the shoulder joint centres (skeleton)"),
    Length("crotch_height", "Crotch height", "crotch_height", "crotch point above the floor (surface)"),
    Length(
        "inseam",
        "Inseam",
        "inseam",
        "crotch to the floor along the inside of the leg (surface; mean of both legs)",
    ),
)

GIRTHS: tuple[Girth, ...] = (
    Girth(
        "chest",
        "Chest / bust",
        "torso",
        "up",
        ("pelvis", "neck"),
        (0.5, 0.75),
        "front",
        anchor="front",
        description="horizontal, through the bust points (the front-most chest points)",
    ),
    Girth(
        "underbust",
        "Under-bust",
        "torso",
        "up",
        ("pelvis", "neck"),
        (0.4, 0.7),
        "between",
        anchor="front",
        between=("chest", "waist", 0.5),
        description="horizontal, just below the breasts (half way from the bust to the waist level)",
    ),
    Girth(
        "waist",
        "Waist",
        "torso",
        "up",
        ("pelvis", "neck"),
        (0.15, 0.5),
        "min",
        anchor="side",
        description="horizontal, at the natural waist (the narrowest level of the torso)",
    ),
    Girth(
        "hip",
        "Hip",
        "torso",
        "up",
        ("pelvis", "neck"),
        (-0.3, 0.1),
        "max",
        anchor="back",
        description="horizontal, around the buttocks at their fullest level",
    ),
    Girth(
        "thigh",
        "Thigh",
        "thigh",
        "axis",
        ("hip", "knee"),
        (0.2, 0.45),
        "max",
        sided=True,
        description="perpendicular to the thigh, at its fullest (just below the gluteal fold)",
    ),
    Girth(
        "calf",
        "Calf",
        "calf",
        "axis",
        ("knee", "ankle"),
        (0.15, 0.5),
        "max",
        sided=True,
        description="perpendicular to the shin, at the fullest calf",
    ),
    Girth(
        "upper_arm",
        "Upper arm",
        "upper_arm",
        "axis",
        ("shoulder", "elbow"),
        (0.5, 0.5),
        "at",
        sided=True,
        description="perpendicular to the upper arm, half way from the shoulder to the elbow joint (MUAC)",
    ),
    Girth(
        "neck",
        "Neck",
        "neck",
        "axis",
        ("neck", "head"),
        (0.1, 0.45),
        "min",
        description="perpendicular to the neck, at its narrowest level below the jaw",
    ),
)

MEASUREMENT_NAMES: tuple[str, ...] = tuple(m.name for m in LENGTHS) + tuple(g.name for g in GIRTHS)
_LABELS = {**{m.name: m.label for m in LENGTHS}, **{g.name: g.label for g in GIRTHS}}
_KINDS = {**{m.name: "length" for m in LENGTHS}, **{g.name: "girth" for g in GIRTHS}}


def label(name: str) -> str:
    """Human-readable label of a measurement ("Chest / bust")."""
    return _LABELS[name]


def unit_kind(name: str) -> str:
    """``"length"`` or ``"girth"``."""
    return _KINDS[name]
