"""MPFB2 macro-slider combination (re-implemented from the documented rule, no code copied) and body sampling.

Each macro slider becomes piecewise-linear weights on its anchor names; a macro target's weight is
the product of the factors named in it (docs/default_model.md, recipe §4). Local modifiers add
``v * pos`` for ``v > 0`` and ``|v| * neg`` for ``v < 0``. Bodies are ``base + W @ D`` with a dense
target matrix ``D`` restricted to the vertices the build needs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .wheel import Wheel

RACES = ("african", "asian", "caucasian")
AGES = ("baby", "child", "young", "old")
AGE_ANCHORS = (0.0, 0.1875, 0.5, 1.0)


@dataclass
class Macro:
    """MPFB macro sliders (MPFB semantics: gender 0 = female, 1 = male; age 0.5 = 25 y, 1 = 90 y)."""

    gender: float = 0.5
    age: float = 0.5
    muscle: float = 0.5
    weight: float = 0.5
    height: float = 0.5
    proportions: float = 0.5
    cupsize: float = 0.5
    firmness: float = 0.5
    race: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3)
    # local modifiers: name -> value in [-1, 1]; name is a key of LOCAL_MODIFIERS
    local: dict[str, float] = field(default_factory=dict)


def _three(v: float, lo: str, mid: str, hi: str) -> dict[str, float]:
    v = float(np.clip(v, 0.0, 1.0))
    if v < 0.5:
        return {lo: 1.0 - v / 0.5, mid: v / 0.5}
    return {mid: 1.0 - (v - 0.5) / 0.5, hi: (v - 0.5) / 0.5}


def _one_sided(v: float, lo: str, hi: str) -> dict[str, float]:
    v = float(np.clip(v, 0.0, 1.0))
    if v < 0.5:
        return {lo: 1.0 - v / 0.5}
    if v > 0.5:
        return {hi: (v - 0.5) / 0.5}
    return {}


def slider_factors(m: Macro) -> dict[str, dict[str, float]]:
    age = float(np.clip(m.age, 0.0, 1.0))
    ages: dict[str, float] = {}
    for k in range(3):
        a0, a1 = AGE_ANCHORS[k], AGE_ANCHORS[k + 1]
        if a0 <= age <= a1:
            t = (age - a0) / (a1 - a0)
            ages = {AGES[k]: 1.0 - t, AGES[k + 1]: t}
            break
    race = np.clip(np.asarray(m.race, dtype=np.float64), 0.0, None)
    race = race / race.sum()
    return {
        "gender": {"female": 1.0 - float(np.clip(m.gender, 0, 1)), "male": float(np.clip(m.gender, 0, 1))},
        "age": ages,
        "muscle": _three(m.muscle, "minmuscle", "averagemuscle", "maxmuscle"),
        "weight": _three(m.weight, "minweight", "averageweight", "maxweight"),
        "height": _one_sided(m.height, "minheight", "maxheight"),
        "proportions": _one_sided(m.proportions, "uncommonproportions", "idealproportions"),
        "cupsize": _three(m.cupsize, "mincup", "averagecup", "maxcup"),
        "firmness": _three(m.firmness, "minfirmness", "averagefirmness", "maxfirmness"),
        "race": dict(zip(RACES, race.tolist())),
    }


def macro_target_weights(m: Macro) -> dict[str, float]:
    """Target path (relative to targets/) -> weight for the macro sliders of ``m``."""
    f = slider_factors(m)
    out: dict[str, float] = {}

    def put(name: str, w: float) -> None:
        if w > 1e-12:
            out[name] = out.get(name, 0.0) + w

    for r, wr in f["race"].items():
        for g, wg in f["gender"].items():
            for a, wa in f["age"].items():
                put(f"macrodetails/{r}-{g}-{a}", wr * wg * wa)
    for g, wg in f["gender"].items():
        for a, wa in f["age"].items():
            for mu, wm in f["muscle"].items():
                for we, ww in f["weight"].items():
                    base = wg * wa * wm * ww
                    put(f"macrodetails/universal-{g}-{a}-{mu}-{we}", base)
                    for h, wh in f["height"].items():
                        put(f"macrodetails/height/{g}-{a}-{mu}-{we}-{h}", base * wh)
                    if a != "baby":
                        for p, wp in f["proportions"].items():
                            put(f"macrodetails/proportions/{g}-{a}-{mu}-{we}-{p}", base * wp)
                    if g == "female":
                        for c, wc in f["cupsize"].items():
                            for fi, wf in f["firmness"].items():
                                if c == "averagecup" and fi == "averagefirmness":
                                    continue
                                put(f"breast/female-{a}-{mu}-{we}-{c}-{fi}", base * wc * wf)
    return out


# Local modifiers used for sampling: name -> (negative targets, positive targets). Sided modifiers
# list both the l- and r- targets so a sample stays symmetric.
def _lr(path: str, neg: str, pos: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    d, stem = path.rsplit("/", 1)
    return ((f"{d}/l-{stem}-{neg}", f"{d}/r-{stem}-{neg}"), (f"{d}/l-{stem}-{pos}", f"{d}/r-{stem}-{pos}"))


def _c(path: str, neg: str = "decr", pos: str = "incr") -> tuple[tuple[str, ...], tuple[str, ...]]:
    return ((f"{path}-{neg}",), (f"{path}-{pos}",))


LOCAL_MODIFIERS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # --- mostly skeletal (bone lengths, body-part sizes)
    "upperarm_length": _c("arms/measure-upperarm-length"),
    "lowerarm_length": _c("arms/measure-lowerarm-length"),
    "upperleg_length": _c("legs/upperlegs-height"),
    "lowerleg_length": _c("legs/lowerlegs-height"),
    "neck_length": _c("neck/neck-scale-vert"),
    "torso_length": _c("torso/torso-scale-vert"),
    "shoulder_width": _c("torso/measure-shoulder-dist"),
    "hand_scale": _lr("hands/hand-scale", "decr", "incr"),
    "finger_length": _lr("hands/hand-fingers-length", "decr", "incr"),
    "foot_scale": _lr("feet/foot-scale", "decr", "incr"),
    "head_scale_vert": _c("head/head-scale-vert"),
    "head_scale_horiz": _c("head/head-scale-horiz"),
    # --- soft tissue
    "waist": _c("torso/measure-waist-circ"),
    "hips": _c("torso/measure-hips-circ"),
    "belly": _c("stomach/stomach-pregnant"),
    "buttocks": _c("buttocks/buttocks-volume"),
    "upperarm_fat": _lr("arms/upperarm-fat", "decr", "incr"),
    "upperleg_fat": _lr("legs/upperleg-fat", "decr", "incr"),
    "calf": _c("legs/measure-calf-circ"),
    "neck_circ": _c("neck/measure-neck-circ"),
    "bust": _c("torso/measure-bust-circ"),
    "pectoral": _c("torso/torso-muscle-pectoral"),
    "torso_depth": _c("torso/torso-scale-depth"),
    "head_fat": _c("head/head-fat"),
}
SKELETAL_MODIFIERS = tuple(list(LOCAL_MODIFIERS)[:12])
SOFT_MODIFIERS = tuple(list(LOCAL_MODIFIERS)[12:])
# sampling sigma per modifier (value 1 = the MakeHuman slider at its end). Chosen so the body-part
# ratios vary like adult anthropometry (segment/height CV ~4-5 %): e.g. hand_scale at 1 makes the
# hand 28 % longer, so it gets sigma 0.14; upperarm_length at 1 is +13 %, sigma 0.3.
MODIFIER_SIGMA = {
    "upperarm_length": 0.30,
    "lowerarm_length": 0.30,
    "upperleg_length": 0.35,
    "lowerleg_length": 0.35,
    "neck_length": 0.35,
    "torso_length": 0.30,
    "shoulder_width": 0.35,
    "hand_scale": 0.14,
    "finger_length": 0.14,
    "foot_scale": 0.14,
    "head_scale_vert": 0.25,
    "head_scale_horiz": 0.30,
    **dict.fromkeys(SOFT_MODIFIERS, 0.3),
}


def local_target_weights(local: dict[str, float]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, v in local.items():
        neg, pos = LOCAL_MODIFIERS[name]
        for t in pos if v > 0 else neg:
            out[t] = out.get(t, 0.0) + abs(float(v))
    return out


def target_weights(m: Macro) -> dict[str, float]:
    w = macro_target_weights(m)
    for k, v in local_target_weights(m.local).items():
        w[k] = w.get(k, 0.0) + v
    return w


class TargetBank:
    """Dense delta matrix of a fixed list of targets on a fixed vertex subset (float32, Blender axes)."""

    def __init__(self, wheel: Wheel, names: list[str], vertices: np.ndarray, base_mh: np.ndarray):
        from .wheel import mh_to_blender

        self.names = list(names)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.vertices = np.asarray(vertices, dtype=np.int64)
        remap = -np.ones(base_mh.shape[0], dtype=np.int64)
        remap[self.vertices] = np.arange(self.vertices.size)
        self.base = mh_to_blender(base_mh[self.vertices])
        D = np.zeros((len(self.names), self.vertices.size, 3), dtype=np.float32)
        for i, n in enumerate(self.names):
            idx, d = wheel.target(n)
            r = remap[idx]
            keep = r >= 0
            D[i, r[keep]] = mh_to_blender(d[keep])
        self.deltas = D.reshape(len(self.names), -1)

    def weight_matrix(self, macros: list[Macro]) -> np.ndarray:
        W = np.zeros((len(macros), len(self.names)), dtype=np.float32)
        for b, m in enumerate(macros):
            for name, w in target_weights(m).items():
                i = self.index.get(name)
                if i is None:
                    if name.startswith(("macrodetails/", "breast/")) and ("-baby" in name or "-child" in name):
                        raise KeyError(f"target bank lacks {name} (children are not in the bank)")
                    continue  # a non-existent macro combination (MPFB skips those too)
                W[b, i] = w
        return W

    def bodies(self, macros: list[Macro]) -> np.ndarray:
        """(N, n_vertices, 3) float64 vertex positions, Blender axes."""
        W = self.weight_matrix(macros)
        X = (W @ self.deltas).astype(np.float64).reshape(len(macros), -1, 3)
        return X + self.base[None]


def adult_target_names(wheel: Wheel) -> list[str]:
    """All macro targets used for adults (young/old anchors) plus the local modifiers, sorted."""
    have = set(wheel.target_names())
    names = set()
    for n in have:
        if n.startswith(("macrodetails/", "breast/female-")) and ("-young" in n or "-old" in n):
            names.add(n)
    for neg, pos in LOCAL_MODIFIERS.values():
        for t in neg + pos:
            if t not in have:
                raise KeyError(f"local modifier target {t} is not in the wheel")
            names.add(t)
    return sorted(names)


def sample_macros(n: int, rng: np.random.Generator) -> list[Macro]:
    """Realistic adult bodies (MPFB semantics); see docs/default_model.md for the ranges."""
    out = []
    for _ in range(n):
        local = {k: float(np.clip(rng.normal(0.0, MODIFIER_SIGMA[k]), -1, 1)) for k in LOCAL_MODIFIERS}
        out.append(
            Macro(
                gender=float(rng.beta(0.7, 0.7)),
                age=float(rng.uniform(0.5, 0.875)),
                muscle=float(rng.uniform(0.15, 0.9)),
                weight=float(rng.uniform(0.1, 0.95)),
                height=float(rng.uniform(0.3, 0.7)),
                proportions=float(rng.uniform(0.3, 1.0)),
                cupsize=float(rng.uniform(0.2, 0.9)),
                firmness=float(rng.uniform(0.2, 0.9)),
                race=tuple(rng.dirichlet((1.0, 1.0, 1.0)).tolist()),
                local=local,
            )
        )
    return out
