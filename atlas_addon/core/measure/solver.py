"""A body by measurements: identity parameters that meet tape-measure targets (no bpy).

:func:`solve_measurements` takes the current identity and any subset of targets (metres) and
returns new identity parameters and a :class:`SolveReport`. It uses the model's decoupling:

* **length** targets (height, inseam, arm span, ...) are met by the **skeleton**: the skeleton
  latents β^k and, for what the latents cannot do alone, the direct attribute offsets ℓ_direct;
* **girth** targets (chest, waist, hip, ...) are met by the **surface shape** β^s, on the skeleton
  found for the lengths;
* everything else stays close to the current identity: each stage minimises the targets' squared
  error plus a small penalty on the parameter change in the prior's units (so the change is the
  smallest, most probable one), and every latent stays inside ±``bound`` σ of the prior
  (default 3), every direct attribute offset inside ±1 σ of that attribute's prior spread.
  ``hold`` optionally keeps named untargeted measurements at their current values.

Each stage is a bounded Gauss-Newton / Levenberg-Marquardt solve on the measurements' analytic
Jacobian (:meth:`Measurer.evaluate`); the two stages alternate until both are converged (the shape
changes the height by a millimetre or two through the scalp and soles, which the next skeleton
stage absorbs). A target the prior cannot reach is met as closely as the bounds allow and the
report says by how much it falls short and which parameters hit their bound. A target outside the
measurement's own prior range (:func:`measurement_ranges`: the mean body ± ``bound`` σ, e.g.
1.28-2.13 m for the default body's height) is aimed at that range's end instead — otherwise the
box corners would give absurd bodies (every latent at its extreme in the same direction).
"""

from __future__ import annotations

import numbers
import time
from dataclasses import dataclass, field

import numpy as np

from .. import caches
from ..errors import ParamsError
from ..params import Params
from . import definitions as defs
from .measurer import Measurements, Measurer, measurer_for

__all__ = ["SolveReport", "TargetResult", "measurement_ranges", "parse_targets", "solve_measurements"]

TOLERANCE = 0.005  # m: a target within this is "reached" (0.5 cm)
_TARGET_SCALE = 2e-4  # m: target residuals are weighted as if 0.2 mm mattered as much as ...
_HOLD_SCALE = 2e-3  # m: ... held measurements at 2 mm, against
_LATENT_STEP = 1.0  # ... a change of one prior standard deviation of a latent
_ATTRIBUTE_STEP = 0.33  # ... and a third of a standard deviation of a direct attribute offset
_ATTRIBUTE_BOUND = 1.0  # direct attribute offsets stay within this many attribute standard deviations
_ATTRIBUTE_SIGMA_FLOOR = 0.02  # for attributes no latent moves
_MAX_ROUNDS = 4
_MAX_ITERATIONS = 25
_DEBUG = False  # print the iterations (development aid)


@dataclass
class TargetResult:
    """One target: what was asked, where it started and ended (m)."""

    name: str
    target: float
    start: float
    achieved: float
    tolerance: float = TOLERANCE
    limit: float | None = None  # the target was outside the prior's range: what was aimed at instead
    range: tuple[float, float] | None = None  # the prior's ±bound σ range of this measurement

    @property
    def shortfall(self) -> float:
        """achieved − target (m): positive = still too large, negative = too small."""
        return self.achieved - self.target

    @property
    def reached(self) -> bool:
        return abs(self.shortfall) <= self.tolerance


@dataclass
class SolveReport:
    """Result of :func:`solve_measurements`."""

    params: Params  # the input parameters with the new identity (skeleton, attributes, shape)
    targets: dict[str, TargetResult]
    before: Measurements
    after: Measurements
    at_bound: list[str] = field(default_factory=list)  # parameters that hit their prior bound
    iterations: int = 0
    seconds: float = 0.0

    @property
    def all_reached(self) -> bool:
        return all(t.reached for t in self.targets.values())

    @property
    def unreached(self) -> list[TargetResult]:
        return [t for t in self.targets.values() if not t.reached]

    def lines(self) -> list[str]:
        """Human-readable summary, one line per target (cm)."""
        out = []
        for t in self.targets.values():
            status = "ok" if t.reached else f"short by {100 * t.shortfall:+.1f} cm"
            if t.limit is not None and t.range is not None:
                status += f" (outside the prior's range {100 * t.range[0]:.1f}-{100 * t.range[1]:.1f} cm)"
            out.append(
                f"{defs.label(t.name)}: {100 * t.target:.1f} cm -> {100 * t.achieved:.1f} cm "
                f"(was {100 * t.start:.1f}) {status}"
            )
        if self.unreached and self.at_bound:
            out.append(
                "limited by the prior: " + ", ".join(self.at_bound[:8]) + ("…" if len(self.at_bound) > 8 else "")
            )
        return out

    def message(self) -> str:
        """One line for an operator report."""
        n = len(self.targets)
        if self.all_reached:
            return f"{n} measurement{'s' if n != 1 else ''} reached ({1000 * self.seconds:.0f} ms)"
        miss = "; ".join(f"{defs.label(t.name)} {100 * t.shortfall:+.1f} cm" for t in self.unreached)
        return f"out of reach within the prior: {miss}"


def parse_targets(text: str, scale: float = 0.01) -> dict[str, float]:
    """``"height=180,waist=78"`` -> ``{"height": 1.8, "waist": 0.78}`` (``scale`` converts the
    numbers to metres; default: they are centimetres). Raises :class:`ParamsError`."""
    out: dict[str, float] = {}
    for part in (p.strip() for p in text.replace(";", ",").split(",")):
        if not part:
            continue
        name, sep, value = part.partition("=")
        name = name.strip().lower().replace("-", "_").replace(" ", "_")
        if not sep:
            raise ParamsError(f"measurement target {part!r} must look like name=value")
        if name not in defs.MEASUREMENT_NAMES:
            raise ParamsError(f"unknown measurement {name!r} (known: {', '.join(defs.MEASUREMENT_NAMES)})")
        try:
            v = float(value)
        except ValueError:
            raise ParamsError(f"measurement {name!r}: {value!r} is not a number") from None
        out[name] = v * scale
    return out


def _prior(model) -> tuple[np.ndarray, np.ndarray]:
    """(mean, standard deviation) of [skeleton latents, shape latents] under the model's prior."""
    K, S = model.num_skeleton, model.num_shape
    if "prior_mean" in model.arrays:
        mean = np.asarray(model.arrays["prior_mean"], dtype=np.float64)
        cov = np.asarray(model.arrays["prior_covariance"], dtype=np.float64)
        return mean, np.sqrt(np.clip(np.diag(cov), 1e-12, None))
    return np.zeros(K + S), np.ones(K + S)


def _attribute_sigma(model) -> np.ndarray:
    """Spread of each skeletal attribute under the prior over the skeleton latents."""
    K = model.num_skeleton
    B = np.asarray(model.skeleton_basis, dtype=np.float64)
    if K == 0:
        return np.full(model.num_attributes, _ATTRIBUTE_SIGMA_FLOOR)
    if "prior_covariance" in model.arrays:
        C = np.asarray(model.arrays["prior_covariance"], dtype=np.float64)[:K, :K]
    else:
        C = np.eye(K)
    var = np.einsum("ka,kl,la->a", B, C, B)
    return np.maximum(np.sqrt(np.clip(var, 0.0, None)), _ATTRIBUTE_SIGMA_FLOOR)


def measurement_ranges(measurer: Measurer, bound: float = 3.0) -> dict[str, tuple[float, float]]:
    """Range (m) of every measurement under the prior: the mean body's value ± ``bound`` standard
    deviations, the deviation propagated through the measurements' Jacobian with respect to the
    latents (first order). Targets outside are unreachable "within the prior"."""
    model = measurer.model
    per_model = _RANGES.setdefault(model, {})
    if float(bound) in per_model:
        return per_model[float(bound)]
    K, A = model.num_skeleton, model.num_attributes
    mean, _std = _prior(model)
    if "prior_covariance" in model.arrays:
        C = np.asarray(model.arrays["prior_covariance"], dtype=np.float64)
    else:
        C = np.eye(mean.size)
    ev = measurer.evaluate(Params(skeleton=mean[:K], shape=mean[K:]), jacobian=True)
    assert ev.jacobian is not None
    J = np.concatenate([ev.jacobian[:, :K], ev.jacobian[:, K + A :]], axis=1)
    sd = np.sqrt(np.clip(np.einsum("mi,ij,mj->m", J, C, J), 0.0, None))
    out = {n: (float(v - bound * s_), float(v + bound * s_)) for n, v, s_ in zip(ev.names, ev.values, sd)}
    per_model[float(bound)] = out
    return out


# Plausible targets (m): a height of 1e-9 cm or 1.8 "cm" (metres typed into centimetres) is a typing error to report,
# not a target to chase to the end of the prior range.
MIN_TARGET_M, MAX_TARGET_M = 0.05, 5.0

_RANGES = caches.model_cache("measurement_ranges", "each measurement's prior range (m) per model and bound")


def _validate_targets(measurer: Measurer, targets: dict[str, float]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, value in targets.items():
        if name not in defs.MEASUREMENT_NAMES:
            raise ParamsError(f"unknown measurement {name!r} (known: {', '.join(defs.MEASUREMENT_NAMES)})")
        if name not in measurer.names:
            raise ParamsError(f"the model '{measurer.model.name}' cannot measure {defs.label(name)!r}")
        if isinstance(value, bool) or not isinstance(value, numbers.Real):  # None, "180", 1j, arrays, True
            raise ParamsError(f"{defs.label(name)}: target must be a number, got {value!r}")
        v = float(value)
        if not np.isfinite(v) or not MIN_TARGET_M <= v <= MAX_TARGET_M:
            raise ParamsError(
                f"{defs.label(name)}: target {v!r} m is not a plausible body measurement "
                f"({MIN_TARGET_M * 100:g} cm – {MAX_TARGET_M:g} m)"
            )
        out[name] = v
    return out


def _hold_names(hold, measurer: Measurer, targets) -> set[str]:
    if hold in (None, (), [], "", "none"):
        names: set[str] = set()
    elif hold == "all":
        names = set(measurer.names)
    elif hold in ("girths", "lengths"):
        kind = hold[:-1]
        names = {n for n in measurer.names if defs.unit_kind(n) == kind}
    else:
        names = {hold} if isinstance(hold, str) else set(hold)  # one name, not its letters
        unknown = names - set(measurer.names)
        if unknown:
            raise ParamsError(f"cannot hold unknown measurement(s): {', '.join(sorted(unknown))}")
    return names - set(targets)


class _Problem:
    """The stacked parameter vector z = [β^k (K), ℓ_direct (A), β^s (S)] and its bounds/penalties."""

    def __init__(self, model, p: Params, bound: float):
        self.model = model
        K, A, S = model.num_skeleton, model.num_attributes, model.num_shape
        self.K, self.A, self.S = K, A, S
        self.z0 = np.concatenate([p.skeleton, p.skeletal_attributes, p.shape])
        mean, std = _prior(model)
        sig_a = _attribute_sigma(model)
        lat_lo = mean - bound * std
        lat_hi = mean + bound * std
        lo = np.concatenate([lat_lo[:K], -_ATTRIBUTE_BOUND * sig_a, lat_lo[K:]])
        hi = np.concatenate([lat_hi[:K], _ATTRIBUTE_BOUND * sig_a, lat_hi[K:]])
        # a current identity outside the bounds is not pulled in: its value widens the box
        self.lo = np.minimum(lo, self.z0)
        self.hi = np.maximum(hi, self.z0)
        # penalty weight per parameter: 1 / (the change that costs as much as one target residual step)
        self.penalty = 1.0 / np.concatenate([_LATENT_STEP * std[:K], _ATTRIBUTE_STEP * sig_a, _LATENT_STEP * std[K:]])
        self.skeleton_block = np.arange(K + A)
        self.shape_block = np.arange(K + A, K + A + S)

    def params(self, z: np.ndarray, base: Params) -> Params:
        out = base.copy()
        K, A = self.K, self.A
        out.skeleton = z[:K].copy()
        out.skeletal_attributes = z[K : K + A].copy()
        out.shape = z[K + A :].copy()
        return out

    def names(self, idx: np.ndarray) -> list[str]:
        out = []
        K, A = self.K, self.A
        for i in idx:
            i = int(i)
            if i < K:
                out.append(f"skeleton latent {i}")
            elif i < K + A:
                out.append(f"attribute {self.model.attribute_names[i - K]}")
            else:
                out.append(f"shape latent {i - K - A}")
        return out


def _bounded_step(H, g, x, lo, hi, fixed, mu) -> np.ndarray:
    """Damped Gauss-Newton step for min ½ dxᵀH dx + gᵀdx with lo ≤ x + dx ≤ hi: parameters whose
    step would leave the box are put on the bound and the others re-solved given them (an
    active-set step; a plain clipped step loses the descent direction and makes LM crawl)."""
    n = x.size
    dx = np.zeros(n)
    fixed = fixed.copy()
    Hd = H + mu * np.diag(np.diag(H) + 1e-12)
    for _ in range(n + 1):
        act = ~fixed
        if not act.any():
            break
        rhs = -(g[act] + Hd[np.ix_(act, fixed)] @ dx[fixed])
        dx[act] = np.linalg.solve(Hd[np.ix_(act, act)], rhs)
        xn = x + dx
        out = act & ((xn < lo - 1e-12) | (xn > hi + 1e-12))
        if not out.any():
            break
        dx[out] = np.clip(xn[out], lo[out], hi[out]) - x[out]
        fixed |= out
    return dx


def _stage(
    measurer: Measurer,
    prob: _Problem,
    base: Params,
    z: np.ndarray,
    free: np.ndarray,
    goals: dict[str, tuple[float, float]],
    max_iterations: int,
) -> tuple[np.ndarray, int, np.ndarray]:
    """Bounded Levenberg-Marquardt over ``z[free]`` for ``goals`` (name -> (value, scale)).
    Returns (z, iterations, mask of free parameters at a bound that blocks the descent)."""
    if not goals or free.size == 0:
        return z, 0, np.zeros(free.size, dtype=bool)
    rows = np.array([measurer.names.index(n) for n in goals])
    is_target = np.array([s_ <= _TARGET_SCALE for _, s_ in goals.values()])
    want = np.array([v for v, _ in goals.values()])
    wgt = 1.0 / np.array([s for _, s in goals.values()])
    pen = prob.penalty[free]
    lo, hi = prob.lo[free], prob.hi[free]
    ref = prob.z0[free]

    only = tuple(goals)

    def evaluate(zz, jac):
        ev = measurer.evaluate(prob.params(zz, base), jacobian=jac, only=only)
        r = (ev.values[rows] - want) * wgt
        return ev, r

    def cost(r, x):
        return float(r @ r + np.sum((pen * (x - ref)) ** 2))

    ev, r = evaluate(z, True)
    x = z[free].copy()
    c = cost(r, x)
    mu = 1e-3
    it = 0
    blocked = np.zeros(free.size, dtype=bool)
    for it in range(1, max_iterations + 1):
        Jf = ev.jacobian[rows][:, free] * wgt[:, None]
        g = Jf.T @ r + pen**2 * (x - ref)
        H = Jf.T @ Jf + np.diag(pen**2)
        # active set: parameters at a bound whose gradient pushes outwards stay fixed
        at_lo = (x <= lo + 1e-12) & (g > 0)
        at_hi = (x >= hi - 1e-12) & (g < 0)
        fixed = at_lo | at_hi
        step_ok = False
        for attempt in range(8):
            dx = _bounded_step(H, g, x, lo, hi, fixed, mu)
            xn = np.clip(x + dx, lo, hi)
            zn = z.copy()
            zn[free] = xn
            # the first try usually succeeds: evaluating its Jacobian right away saves a pass
            evn, rn = evaluate(zn, attempt == 0)
            cn = cost(rn, xn)
            if cn <= c:
                step_ok = True
                break
            mu *= 10.0
        if not step_ok:
            break
        rel = (c - cn) / max(c, 1e-30)
        if _DEBUG:
            worst = np.abs(evn.values[rows] - want).max() * 1000
            print(f"   it {it} cost {c:.4g} -> {cn:.4g} mu {mu:.1e} max resid {worst:.3f} mm")
        z, x, c = zn, xn, cn
        mu = max(mu / 10.0, 1e-7)
        blocked = (x <= lo + 1e-12) | (x >= hi - 1e-12)
        resid = np.abs(evn.values[rows] - want)[is_target]
        close = resid.max(initial=0.0) < 0.2 * TOLERANCE
        if rel < 1e-4 or (close and rel < 1e-2):
            break
        ev, r = (evn, rn) if evn.jacobian is not None else evaluate(z, True)
    return z, it, blocked


def solve_measurements(
    model,
    params: Params | None,
    targets: dict[str, float],
    hold=None,
    bound: float = 3.0,
    tolerance: float = TOLERANCE,
    max_iterations: int = _MAX_ITERATIONS,
) -> SolveReport:
    """Identity parameters meeting ``targets`` (name -> metres; any subset of
    :data:`~.definitions.MEASUREMENT_NAMES` the model can measure), starting from ``params``.

    ``hold``: None (default: only the parameters are kept close), ``"girths"``, ``"lengths"``,
    ``"all"`` or a list of names — untargeted measurements to keep at their current values.
    ``bound``: latents stay within ±bound prior standard deviations. Pose, expression and global
    transform of ``params`` are returned unchanged. Raises :class:`ParamsError` for unknown or
    implausible targets.
    """
    t0 = time.perf_counter()
    measurer = measurer_for(model)
    base = (params or Params()).resolved(model)
    targets = _validate_targets(measurer, targets)
    held = _hold_names(hold, measurer, targets)
    ranges = measurement_ranges(measurer, bound)
    asked = dict(targets)
    targets = {n: float(np.clip(v, *ranges[n])) for n, v in targets.items()}
    before = measurer.measure(base)
    start = before.to_dict()
    prob = _Problem(model, base, bound)
    z = prob.z0.copy()
    lengths_t = {n: v for n, v in targets.items() if defs.unit_kind(n) == "length"}
    girths_t = {n: v for n, v in targets.items() if defs.unit_kind(n) == "girth"}
    held_l = {n for n in held if defs.unit_kind(n) == "length"}
    held_g = {n for n in held if defs.unit_kind(n) == "girth"}
    iterations = 0
    blocked_names: set[str] = set()
    for _round in range(_MAX_ROUNDS):
        # skeleton stage: length targets (and held lengths)
        goals = {n: (v, _TARGET_SCALE) for n, v in lengths_t.items()}
        goals.update({n: (start[n], _HOLD_SCALE) for n in held_l})
        z, it1, blk = _stage(measurer, prob, base, z, prob.skeleton_block, goals, max_iterations)
        iterations += it1
        if lengths_t:
            blocked_names.update(prob.names(prob.skeleton_block[blk]))
        # shape stage: girth targets (and held girths) on the skeleton just found; the lengths stay
        # where the skeleton put them. Lengths are partly surface (scalp, soles, crotch): a length
        # target the skeleton alone left unmet is pursued here too.
        length_names = tuple(n for n in measurer.names if defs.unit_kind(n) == "length")
        now = measurer.evaluate(prob.params(z, base), only=length_names).values
        unmet = any(abs(now[measurer.names.index(n)] - v) > 0.2 * tolerance for n, v in lengths_t.items())
        if girths_t or held_g or unmet:
            goals = {n: (v, _TARGET_SCALE) for n, v in girths_t.items()}
            goals.update({n: (start[n], _HOLD_SCALE) for n in held_g})
            for n in length_names:
                if n in lengths_t:
                    goals[n] = (lengths_t[n], _TARGET_SCALE)
                elif n not in goals:  # the shape must not undo the lengths
                    goals[n] = (float(now[measurer.names.index(n)]), _HOLD_SCALE)
            z, it2, blk = _stage(measurer, prob, base, z, prob.shape_block, goals, max_iterations)
            iterations += it2
            if girths_t or unmet:
                blocked_names.update(prob.names(prob.shape_block[blk]))
        else:
            break
        if not lengths_t:  # nothing couples back into the skeleton
            break
        vals = measurer.evaluate(prob.params(z, base), only=tuple(lengths_t)).values
        if max(abs(vals[measurer.names.index(n)] - v) for n, v in lengths_t.items()) < 0.2 * tolerance:
            break
    out = prob.params(z, base)
    after = measurer.measure(out)
    res = {
        n: TargetResult(
            n,
            v,
            start[n],
            float(after.to_dict()[n]),
            tolerance,
            limit=targets[n] if targets[n] != v else None,
            range=ranges[n],
        )
        for n, v in asked.items()
    }
    report = SolveReport(out, res, before, after, iterations=iterations, seconds=time.perf_counter() - t0)
    if not report.all_reached:
        report.at_bound = sorted(blocked_names)
    return report
