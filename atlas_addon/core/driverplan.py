"""The driver plan: every Blender driver of a character, as plain data (no bpy).

Drivers are built from the parameters stored on the armature object (``Object.atlas``, see
:data:`PARAM_PATHS`), in two levels:

1. **attributes**: ``ℓ_a = ℓ̄_a + Σ_k B_ka β^k + ℓ_direct,a`` (exactly :meth:`Model.skeletal_attributes`)
   for every attribute, written to the array custom property ``["atlas_attributes"]`` of the
   *body's Key datablock* (:data:`ATTRIBUTE_PROPERTY`);
2. **bones and keys**:
   * pose-bone ``location`` <- bone-length attributes in the bone's rest frame,
     ``loc_j = PreRot_jᵀ · t_attr(j)`` with ``t_attr = attribute_translation · ℓ`` (1-3 terms);
   * pose-bone ``scale`` <- ``2^σ_j``, ``σ = attribute_scale · ℓ`` (uniform: the three channels alike);
   * shape-key values (the body's Key datablock) <- surface shape and expression parameters.

Every channel is linear in its inputs: the plan precomputes the coefficients and writes one *simple
expression* per channel (``c0 + c1*a + c2*b ...``, inside ``exp(...)`` for scales), which Blender
evaluates without Python (``Driver.is_simple_expression``), so files work with auto-run off. Pose
rotations are never driven.

Why two levels: a bone channel then reads 1-3 attribute values instead of K latents + the direct
attributes (the 77-joint default body: ~1.7k driver variables instead of ~5.7k, about 3x less driver
time per update and at build). The intermediate values live on the **body's Key datablock** (owner
token ``"KEY_DATA"``): Blender re-runs every driver of an armature object *and of its armature
datablock* on each pose change, but not the drivers of the Key, so hosting level 1 there keeps
posing cheap (measured on the default body: pose change 5.2 -> 4.2 ms). Driving a property of the
armature object from the same object's parameters would be a dependency cycle.

Blender stores at most 255 characters of a driver expression. Coefficients are printed with 8
significant digits (float32 exact), fewer if needed (down to a precision that still keeps the
channel within ``1e-7`` at |β| = 10). If a channel still does not fit (models with many latents)
its terms are split into *partial sums*: drivers on scalar custom properties of the Key
datablock (``["atlas_partial_N"]``), read back by the channel's driver.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .kinds import DriverFunction, DriverKind, DriverOwner, KeyKind, ParamGroup, VariableSource
from .rigplan import MeshSpec, plan_mesh

__all__ = [
    "ATTRIBUTE_PROPERTY",
    "MAX_EXPRESSION_LENGTH",
    "PARAM_PATHS",
    "PARTIAL_PROPERTY",
    "SIMPLE_FUNCTIONS",
    "DriverPlan",
    "DriverSpec",
    "VariableSpec",
    "attribute_path",
    "evaluate_expression",
    "evaluate_plan",
    "format_linear",
    "is_simple_subset",
    "plan_drivers",
    "variable_names",
]

# Paths of the parameters on the armature object (props.py defines them), by parameter group.
PARAM_PATHS = {
    ParamGroup.SHAPE: "atlas.shape[{i}].value",
    ParamGroup.EXPRESSION: "atlas.expression[{i}].value",
    ParamGroup.SKELETON: "atlas.skeleton[{i}].value",
    ParamGroup.ATTRIBUTES: "atlas.attributes[{i}].value",
}
PARTIAL_PROPERTY = "atlas_partial_{i}"
ATTRIBUTE_PROPERTY = "atlas_attributes"  # (A,) array on the body's Key datablock: the skeletal attributes ℓ
MAX_EXPRESSION_LENGTH = 255
# functions of Blender's simple-expression evaluator (BLI_expr_pylike_eval) that we allow
SIMPLE_FUNCTIONS = frozenset({"exp", "pow", "min", "max", "abs", "sqrt", "log", "clamp", "floor", "ceil"})
_ZERO = 1e-12  # coefficients below this (m or log2 per unit) are dropped
_ERROR_BUDGET = 1e-7  # max error per channel from coefficient rounding at |variable| = 10
_LN2 = math.log(2.0)


@dataclass(frozen=True)
class VariableSpec:
    """A driver variable (``SINGLE_PROP``). ``source`` (:class:`~.kinds.VariableSource`) is ``RIG``
    (the armature object) or ``KEY_DATA`` (custom properties of the body's Key datablock: attributes,
    partial sums)."""

    name: str
    source: VariableSource
    data_path: str


@dataclass(frozen=True)
class DriverSpec:
    """One driven channel.

    ``owner`` (:class:`~.kinds.DriverOwner`) is ``RIG`` (armature object: pose bones), ``KEY`` (the
    body mesh's shape keys) or ``KEY_DATA`` (custom properties of the body's Key: attributes, partial
    sums). ``index`` is the array index (-1 = scalar).
    The channel's value is ``constant + Σ coefficients[i] · variables[i]``, passed through ``exp``
    when ``function`` is :attr:`~.kinds.DriverFunction.EXP`; ``expression`` is the same thing as
    Blender text. ``kind`` (:class:`~.kinds.DriverKind`) says what the channel computes.
    """

    owner: DriverOwner
    data_path: str
    index: int
    expression: str
    variables: tuple[VariableSpec, ...]
    constant: float
    coefficients: tuple[float, ...]
    function: DriverFunction
    kind: DriverKind
    joint: int = -1

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.owner, self.data_path, self.index)


@dataclass(frozen=True)
class DriverPlan:
    drivers: tuple[DriverSpec, ...]
    partial_properties: tuple[str, ...]  # scalar custom properties to create on the Key datablock
    array_properties: tuple[tuple[str, int], ...] = ()  # (name, length) array custom properties there

    def of_kind(self, kind: DriverKind | str) -> list[DriverSpec]:
        return [d for d in self.drivers if d.kind == kind]

    def find(self, owner: DriverOwner | str, data_path: str, index: int = -1) -> DriverSpec:
        for d in self.drivers:
            if d.key == (owner, data_path, index):
                return d
        raise KeyError((owner, data_path, index))


# ----------------------------------------------------------------------------------------------
# expression text
# ----------------------------------------------------------------------------------------------


def variable_names(n: int) -> list[str]:
    """Short, unique variable names: a..z, then a0, b0, ... (never a function or constant name)."""
    letters = "abcdefghijklmnopqrstuvwxyz"
    out: list[str] = []
    k = 0
    while len(out) < n:
        name = letters[k % 26] + ("" if k < 26 else str(k // 26 - 1))
        out.append(name)
        k += 1
    return out


def _num(x: float, digits: int) -> str:
    s = f"{x:.{digits}g}"
    if "e" in s:
        mant, exp = s.split("e")
        s = f"{mant}e{int(exp)}"
    if s.startswith("0."):
        s = s[1:]
    elif s.startswith("-0."):
        s = "-" + s[2:]
    return s


def format_linear(
    constant: float, terms: list[tuple[float, str]], digits: int = 8, function: str = DriverFunction.LINEAR
) -> str:
    """``c0+c1*a-c2*b...`` (optionally inside ``exp(...)``), compact."""
    parts: list[str] = []
    if constant != 0.0 or not terms:
        parts.append(_num(constant, digits))
    for c, name in terms:
        if c == 1.0:
            t = name
        elif c == -1.0:
            t = "-" + name
        else:
            t = f"{_num(c, digits)}*{name}"
        if parts and not t.startswith("-"):
            t = "+" + t
        parts.append(t)
    body = "".join(parts) if parts else "0"
    return f"exp({body})" if function == DriverFunction.EXP else body


def _rounding_error(constant: float, coefs: list[float], digits: int, function: str) -> float:
    rel = 0.5 * 10.0 ** (1 - digits)
    err = rel * (abs(constant) + 10.0 * sum(abs(c) for c in coefs))
    return err if function == DriverFunction.LINEAR else err * 2.0  # exp: relative error of a scale near 1..2


# ----------------------------------------------------------------------------------------------
# simple-expression subset checker and a reference evaluator (for tests and verification)
# ----------------------------------------------------------------------------------------------

_ALLOWED_NODES = (
    ast.Expression,
    ast.BinOp,
    ast.UnaryOp,
    ast.Add,
    ast.Sub,
    ast.Mult,
    ast.Div,
    ast.USub,
    ast.UAdd,
    ast.Constant,
    ast.Name,
    ast.Load,
    ast.Call,
)


def is_simple_subset(expression: str) -> bool:
    """True if ``expression`` only uses numbers, variable names, ``+ - * /`` and the functions in
    :data:`SIMPLE_FUNCTIONS` (all accepted by Blender's simple-expression evaluator; ``**`` is not)."""
    try:
        tree = ast.parse(expression, mode="eval")
    except SyntaxError:
        return False
    for node in ast.walk(tree):
        if not isinstance(node, _ALLOWED_NODES):
            return False
        if isinstance(node, ast.Constant) and not isinstance(node.value, (int, float)):
            return False
        if isinstance(node, ast.Call) and (
            not isinstance(node.func, ast.Name) or node.func.id not in SIMPLE_FUNCTIONS or node.keywords
        ):
            return False
    return len(expression) <= MAX_EXPRESSION_LENGTH


def evaluate_expression(expression: str, values: dict[str, float]) -> float:
    """Evaluate a simple-subset expression (no Python eval)."""
    funcs: dict[str, Callable[..., float]] = {
        "exp": math.exp,
        "pow": math.pow,
        "min": min,
        "max": max,
        "abs": abs,
        "sqrt": math.sqrt,
        "log": math.log,
        "floor": math.floor,
        "ceil": math.ceil,
        "clamp": lambda x, lo=0.0, hi=1.0: min(max(x, lo), hi),
    }

    def ev(n: ast.AST) -> float:
        if isinstance(n, ast.Expression):
            return ev(n.body)
        if isinstance(n, ast.Constant) and isinstance(n.value, (int, float)):
            return float(n.value)
        if isinstance(n, ast.Name):
            return float(values[n.id])
        if isinstance(n, ast.UnaryOp):
            v = ev(n.operand)
            return -v if isinstance(n.op, ast.USub) else v
        if isinstance(n, ast.BinOp):
            a, b = ev(n.left), ev(n.right)
            if isinstance(n.op, ast.Add):
                return a + b
            if isinstance(n.op, ast.Sub):
                return a - b
            if isinstance(n.op, ast.Mult):
                return a * b
            if isinstance(n.op, ast.Div):
                return a / b
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name):
            return float(funcs[n.func.id](*[ev(a) for a in n.args]))
        raise ValueError(f"not a simple expression: {ast.dump(n)}")

    if not is_simple_subset(expression):
        raise ValueError(f"not in the simple subset: {expression!r}")
    return ev(ast.parse(expression, mode="eval"))


# ----------------------------------------------------------------------------------------------
# planning
# ----------------------------------------------------------------------------------------------


class _Builder:
    def __init__(self) -> None:
        self.drivers: list[DriverSpec] = []
        self.partials: list[str] = []

    def channel(
        self,
        owner: DriverOwner,
        path: str,
        index: int,
        constant: float,
        terms: list[tuple[float, VariableSource, str]],
        function: DriverFunction,
        kind: DriverKind,
        joint: int = -1,
    ) -> None:
        """terms: (coefficient, variable source, data path). Zero coefficients are dropped."""
        terms = [(float(c), src, p) for c, src, p in terms if abs(c) > _ZERO]
        if abs(constant) <= _ZERO:
            constant = 0.0
        coefs = [c for c, _, _ in terms]
        for digits in (8, 7, 6, 5, 4):
            if _rounding_error(constant, coefs, digits, function) > _ERROR_BUDGET and digits < 8:
                break
            names = variable_names(len(terms))
            expr = format_linear(constant, list(zip(coefs, names)), digits, function)
            if len(expr) <= MAX_EXPRESSION_LENGTH:
                self._add(
                    owner,
                    path,
                    index,
                    expr,
                    names,
                    [(src, p) for _, src, p in terms],
                    constant,
                    coefs,
                    function,
                    kind,
                    joint,
                    digits,
                )
                return
        # too long: split the terms into partial sums on the Key datablock
        chunk = 14
        new_terms: list[tuple[VariableSource, str]] = []
        for start in range(0, len(terms), chunk):
            prop = PARTIAL_PROPERTY.format(i=len(self.partials))
            self.partials.append(prop)
            self.channel(
                DriverOwner.KEY_DATA,
                f'["{prop}"]',
                -1,
                0.0,
                terms[start : start + chunk],
                DriverFunction.LINEAR,
                DriverKind.PARTIAL,
                joint,
            )
            new_terms.append((VariableSource.KEY_DATA, f'["{prop}"]'))
        names = variable_names(len(new_terms))
        expr = format_linear(constant, [(1.0, n) for n in names], 8, function)
        self._add(
            owner, path, index, expr, names, new_terms, constant, [1.0] * len(new_terms), function, kind, joint, 8
        )

    def _add(self, owner, path, index, expr, names, sources, constant, coefs, function, kind, joint, digits) -> None:
        variables = tuple(VariableSpec(n, src, p) for n, (src, p) in zip(names, sources))
        # the coefficients recorded are the ones Blender will actually use (as printed)
        rc = tuple(float(_num(c, digits)) if c not in (1.0, -1.0) else c for c in coefs)
        r0 = float(_num(constant, digits)) if constant else 0.0
        self.drivers.append(DriverSpec(owner, path, index, expr, variables, r0, rc, function, kind, joint))


def attribute_path(a: int) -> str:
    """Variable path of attribute ``a``'s value ℓ_a on the Key datablock."""
    return f'["{ATTRIBUTE_PROPERTY}"][{a}]'


def _bone_path(name: str, channel: str) -> str:
    return f'pose.bones["{_escape(name)}"].{channel}'


def _key_path(name: str) -> str:
    return f'key_blocks["{_escape(name)}"].value'


def _escape(name: str) -> str:
    return name.replace("\\", "\\\\").replace('"', '\\"')


def plan_drivers(model, mesh_spec: MeshSpec | None = None) -> DriverPlan:
    """All drivers of a character built from ``model`` (``mesh_spec`` gives the shape-key names;
    default :func:`atlas_addon.core.rigplan.plan_mesh`)."""
    mesh_spec = mesh_spec or plan_mesh(model)
    b = _Builder()
    # --- shape keys
    for key in mesh_spec.shape_keys:
        if key.kind in (KeyKind.SHAPE, KeyKind.EXPRESSION):
            b.channel(
                DriverOwner.KEY,
                _key_path(key.name),
                -1,
                0.0,
                [(1.0, VariableSource.RIG, PARAM_PATHS[ParamGroup(key.kind)].format(i=key.index))],
                DriverFunction.LINEAR,
                DriverKind(key.kind),
            )
    J, A, K = model.num_joints, model.num_attributes, model.num_skeleton
    mean = np.asarray(model.skeleton_mean, dtype=np.float64)
    basis = np.asarray(model.skeleton_basis, dtype=np.float64).reshape(K, A)
    trans = np.asarray(model.attribute_translation, dtype=np.float64).reshape(J, 3, A)
    scale = np.asarray(model.attribute_scale, dtype=np.float64).reshape(J, A)
    prerot = np.asarray(model.prerotation_matrices, dtype=np.float64)
    loc_coef = np.einsum("jba,jbn->jan", prerot, trans)  # (J, 3, A): PreRotᵀ · attribute translation
    used = (np.abs(loc_coef).max(axis=(0, 1), initial=0.0) > _ZERO) | (np.abs(scale).max(axis=0, initial=0.0) > _ZERO)
    # --- level 1: ℓ_a = mean_a + Σ_k B_ka β_k + d_a on the Key datablock
    for a in np.nonzero(used)[0]:
        terms = [
            (float(basis[k, a]), VariableSource.RIG, PARAM_PATHS[ParamGroup.SKELETON].format(i=k)) for k in range(K)
        ]
        terms.append((1.0, VariableSource.RIG, PARAM_PATHS[ParamGroup.ATTRIBUTES].format(i=int(a))))
        b.channel(
            DriverOwner.KEY_DATA,
            f'["{ATTRIBUTE_PROPERTY}"]',
            int(a),
            float(mean[a]),
            terms,
            DriverFunction.LINEAR,
            DriverKind.ATTRIBUTE,
        )
    # --- level 2: bones from ℓ
    for j in range(J):
        name = model.joint_names[j]
        for c in range(3):
            row = loc_coef[j, c]
            nz = np.nonzero(np.abs(row) > _ZERO)[0]
            if nz.size:
                terms = [(float(row[a]), VariableSource.KEY_DATA, attribute_path(int(a))) for a in nz]
                b.channel(
                    DriverOwner.RIG,
                    _bone_path(name, "location"),
                    c,
                    0.0,
                    terms,
                    DriverFunction.LINEAR,
                    DriverKind.LOCATION,
                    j,
                )
        w = scale[j]
        nz = np.nonzero(np.abs(w) > _ZERO)[0]
        if nz.size:
            terms = [(float(w[a]) * _LN2, VariableSource.KEY_DATA, attribute_path(int(a))) for a in nz]
            for c in range(3):
                b.channel(
                    DriverOwner.RIG, _bone_path(name, "scale"), c, 0.0, terms, DriverFunction.EXP, DriverKind.SCALE, j
                )
    arrays = ((ATTRIBUTE_PROPERTY, A),) if used.any() else ()
    return DriverPlan(tuple(b.drivers), tuple(b.partials), arrays)


# ----------------------------------------------------------------------------------------------
# reference evaluation of a plan (what Blender will compute), used by tests and diagnostics
# ----------------------------------------------------------------------------------------------


def _output_path(d: DriverSpec) -> str:
    return f"{d.data_path}[{d.index}]" if d.index >= 0 else d.data_path


def evaluate_plan(plan: DriverPlan, values: dict[str, float], use_expressions: bool = False) -> dict[tuple, float]:
    """Value of every driven channel given parameter values by path (``values[path]``).

    Datablock drivers are evaluated first (partial sums, then attributes). With ``use_expressions``
    the expression text is evaluated (checking the printed form); otherwise the recorded coefficients."""
    out: dict[tuple, float] = {}
    data_values: dict[str, float] = {}
    rank = {DriverKind.PARTIAL: 0, DriverKind.ATTRIBUTE: 1}
    ordered = sorted(plan.drivers, key=lambda d: rank.get(d.kind, 2) if d.owner == DriverOwner.KEY_DATA else 3)
    for d in ordered:
        vals = {}
        for v in d.variables:
            vals[v.name] = (
                data_values[v.data_path] if v.source == VariableSource.KEY_DATA else values.get(v.data_path, 0.0)
            )
        if use_expressions:
            x = evaluate_expression(d.expression, vals)
        else:
            lin = d.constant + sum(c * vals[v.name] for c, v in zip(d.coefficients, d.variables))
            x = math.exp(lin) if d.function == DriverFunction.EXP else lin
        if d.owner == DriverOwner.KEY_DATA:
            data_values[_output_path(d)] = x
        out[d.key] = x
    return out
