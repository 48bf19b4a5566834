"""The driver plan: every Blender driver of a character, as plain data (no bpy).

A character's drivers turn its surface-shape and expression parameters into shape-key values: one
driver per key, ``value = a`` with ``a`` the parameter's entry in an array custom property of the
body's **Key** datablock (``key["atlas_shape"][i]``, ``key["atlas_expression"][m]``;
:data:`~atlas_addon.core.identity.MIRROR_PROPERTIES`). The add-on keeps those arrays equal to the
parameters on the armature object (``Object.atlas``, :data:`PARAM_PATHS`): when a slider changes,
when parameters are set, and from its handlers for animated parameters
(:mod:`atlas_addon.drivers.identity`).

Why the drivers do not read ``Object.atlas`` directly: Blender re-runs every driver of a datablock
when one of them reads an ID a pose change touches, and a pose change re-evaluates the armature
object (and its armature datablock) as a whole. Drivers reading the rig re-ran on every pose change,
and so did everything downstream: the Key, then the blend of every non-zero shape key (measured on the
default body: ~2 ms of drivers and ~4 ms of shape-key blending per pose change). A driver on the Key
that reads the Key runs only when the Key changes. Skeleton latents and skeletal attributes are not
driven at all: they become static pose-bone locations and scales (:mod:`atlas_addon.core.identity`),
for the same reason (drivers on the armature object re-run with every pose).

Every expression is in Blender's *simple expression* subset (``Driver.is_simple_expression``), so
files work with auto-run off and drivers cost no Python; :func:`is_simple_subset`,
:func:`evaluate_expression` and :func:`format_linear` check and print that subset.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable
from dataclasses import dataclass

from .identity import MIRROR_PROPERTIES, mirror_path
from .kinds import DriverFunction, DriverKind, DriverOwner, KeyKind, ParamGroup, VariableSource
from .rigplan import MeshSpec, plan_mesh

__all__ = [
    "MAX_EXPRESSION_LENGTH",
    "PARAM_PATHS",
    "SIMPLE_FUNCTIONS",
    "DriverPlan",
    "DriverSpec",
    "VariableSpec",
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
MAX_EXPRESSION_LENGTH = 255
# functions of Blender's simple-expression evaluator (BLI_expr_pylike_eval) that we allow
SIMPLE_FUNCTIONS = frozenset({"exp", "pow", "min", "max", "abs", "sqrt", "log", "clamp", "floor", "ceil"})


@dataclass(frozen=True)
class VariableSpec:
    """A driver variable (``SINGLE_PROP``). ``source`` (:class:`~.kinds.VariableSource`) says which
    datablock it reads: ``KEY_DATA`` = custom properties of the body's Key (the parameter mirror)."""

    name: str
    source: VariableSource
    data_path: str


@dataclass(frozen=True)
class DriverSpec:
    """One driven channel.

    ``owner`` (:class:`~.kinds.DriverOwner`) is the datablock holding the driven property: ``KEY``
    (the body mesh's shape keys). ``index`` is the array index (-1 = scalar).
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
    array_properties: tuple[tuple[str, int], ...] = ()  # (name, length) array custom properties on the Key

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


def _key_path(name: str) -> str:
    return f'key_blocks["{_escape(name)}"].value'


def _escape(name: str) -> str:
    return name.replace("\\", "\\\\").replace('"', '\\"')


def plan_drivers(model, mesh_spec: MeshSpec | None = None) -> DriverPlan:
    """All drivers of a character built from ``model`` (``mesh_spec`` gives the shape-key names;
    default :func:`atlas_addon.core.rigplan.plan_mesh`): one per surface-shape and expression key,
    whose value is the parameter's entry in the Key's mirror (:data:`~.identity.MIRROR_PROPERTIES`)."""
    mesh_spec = mesh_spec or plan_mesh(model)
    drivers = []
    for key in mesh_spec.shape_keys:
        if key.kind not in (KeyKind.SHAPE, KeyKind.EXPRESSION):
            continue
        group = ParamGroup(key.kind)
        var = VariableSpec("a", VariableSource.KEY_DATA, mirror_path(group, key.index))
        drivers.append(
            DriverSpec(
                DriverOwner.KEY,
                _key_path(key.name),
                -1,
                "a",
                (var,),
                0.0,
                (1.0,),
                DriverFunction.LINEAR,
                DriverKind(key.kind),
            )
        )
    sizes = ((ParamGroup.SHAPE, model.num_shape), (ParamGroup.EXPRESSION, model.num_expression))
    arrays = tuple((MIRROR_PROPERTIES[g], n) for g, n in sizes if n)
    return DriverPlan(tuple(drivers), arrays)


# ----------------------------------------------------------------------------------------------
# reference evaluation of a plan (what Blender will compute), used by tests and diagnostics
# ----------------------------------------------------------------------------------------------


def evaluate_plan(plan: DriverPlan, values: dict[str, float], use_expressions: bool = False) -> dict[tuple, float]:
    """Value of every driven channel given its variables' values by data path (``values[path]``,
    missing paths are 0). With ``use_expressions`` the expression text is evaluated (checking the
    printed form); otherwise the recorded coefficients."""
    out: dict[tuple, float] = {}
    for d in plan.drivers:
        vals = {v.name: float(values.get(v.data_path, 0.0)) for v in d.variables}
        if use_expressions:
            x = evaluate_expression(d.expression, vals)
        else:
            lin = d.constant + sum(c * vals[v.name] for c, v in zip(d.coefficients, d.variables))
            x = math.exp(lin) if d.function == DriverFunction.EXP else lin
        out[d.key] = x
    return out
