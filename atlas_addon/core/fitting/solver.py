"""Single-image fitting: camera, skeleton and pose from 2D keypoints, surface shape from the mask.

The decoupling of the ATLAS paper (§3.4): the skeleton latents β^k come from the keypoints only
(stage 2) and the surface shape β^s from the silhouette only (stage 3), so keypoints never
"hallucinate" soft tissue and the silhouette never bends bones.

1. **camera**: focal length given, or the best of a small grid (each candidate runs stages 1–2
   briefly); global rotation and translation from the torso (and head) keypoints, started from
   several headings so front and back views are told apart by the left/right labels.
2. **skeleton**: Levenberg–Marquardt on global transform + pose + β^k with a Geman–McClure
   keypoint loss, the joint prior on β^k, an L2 pose prior scaled by each joint's range and soft
   pose limits, annealed from a strong to a weak pose prior (as SMPLify-X does).
3. **silhouette**: the body is rendered (a callback: Blender Workbench in the add-on) with triangle
   ids at the image resolution; outline pixel pairs become surface points; their micro-edge
   positions are pulled onto the target outline (point-to-line distance along the target normal)
   and target outline points pull the nearest rendered outline point (both robust). Gauss–Newton on
   β^s (prior: the model's joint prior conditioned on the fitted β^k) with a small pose/global
   refinement that keeps the keypoints; then re-render and repeat.

:func:`iter_fit` is a generator yielding :class:`FitProgress` (the modal operator and the headless
job share it) and returning the :class:`FitResult`; :func:`fit` runs it to the end.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import FitMaskError, FocalLengthError
from ..params import Params
from ..rotation import axis_angle_to_matrix, euler_xyz_to_matrix, matrix_to_euler_xyz
from .blas import single_threaded_blas
from .camera import Camera, default_camera_matrix, focal_mm_to_px
from .keypoint_maps import TORSO, Keypoints2D, model_points, validate_keypoints
from .points import BodyPoints, evaluate_body
from .silhouette import Outline, iou, mask_outline, nearest, surface_outline

__all__ = [
    "FitInputs",
    "FitProgress",
    "FitResult",
    "FitSettings",
    "Renderer",
    "fit",
    "fit_pose_joints",
    "iter_fit",
]

# render(vertices (V, 3) float32 world, camera) -> triangle ids (H, W) int (−1 = background)
Renderer = Callable[[np.ndarray, Camera], np.ndarray]

_NOT_POSED = re.compile(r"(thumb|index|middle|ring|pinky|jaw|eye|tongue|teeth)", re.IGNORECASE)


@dataclass
class FitSettings:
    """Solver settings (defaults tuned on ``benchmarks/fit_synthetic.py``)."""

    focal_grid_mm: tuple[float, ...] = (28.0, 35.0, 50.0, 70.0, 100.0)
    camera_iterations: int = 12
    headings: int = 8  # stage-1 starts, evenly spaced around the vertical axis
    hypotheses: int = 2  # distinct stage-1 solutions taken through stage 2 (the best final cost wins)
    pose_prior: tuple[float, ...] = (3.0, 1.0, 1.0)  # annealed L2 pose-prior weights
    pose_iterations: tuple[int, ...] = (12, 12, 20)
    focal_search_iterations: tuple[int, ...] = (8, 8)
    pose_prior_asymmetry: float = 1.0  # 0 = symmetric σ = half the range; 1 = σ± = the limit on that side
    adaptive_priors: bool = True  # scale the priors with the keypoint residual (noisy detectors)
    noise_reference: float = 0.15  # residual RMS (% of height) up to which keypoints count as exact
    max_prior_scale: float = 4.0
    limb_flips: bool = True  # try the depth-flipped alternative of each upper limb after stage 2
    flip_iterations: int = 10
    skeleton_prior: float = 0.25
    limit_weight: float = 30.0
    robust_sigma: float = 8.0  # Geman–McClure scale, % of the person's height
    shape_prior: float = 0.3
    silhouette_rounds: int = 6
    silhouette_inner: int = 3
    silhouette_weight: float = 40.0
    silhouette_sigma_px: float = 6.0
    inside_weight: float = 1.0  # < 1 when clothing/hair inflate the mask
    reverse_weight: float = 0.5  # target-outline -> model term (catches missed regions)
    pose_refine_prior: float = 3.0  # stage 3 keeps the pose near stage 2
    refine_pose: bool = True
    max_outline_points: int = 3000
    shape_from_keypoints: bool = False  # ablation: "everything jointly from keypoints" (no decoupling)
    use_mask: bool = True
    correctives: bool = True

    @classmethod
    def for_photos(cls, **overrides) -> FitSettings:
        """Settings for real photos: clothing and hair make the person mask larger than the body,
        so a model inside the mask costs less than one outside it, the target-to-model pull is
        weaker and the surface-shape prior stronger (the add-on's default; the synthetic benchmark
        uses the plain defaults, its masks are the body's own)."""
        base: dict[str, Any] = {"inside_weight": 0.3, "reverse_weight": 0.2, "shape_prior": 0.6}
        base.update(overrides)
        return cls(**base)


@dataclass
class FitInputs:
    """What the solver fits: keypoints of one person, the image size, optional mask, focal."""

    keypoints: Keypoints2D
    width: int
    height: int
    mask: np.ndarray | None = None  # (H, W) bool, person = True
    focal_px: float | None = None  # None = estimate over the grid
    expression: np.ndarray | None = None  # kept as is (the fit never changes the expression)
    start: Params | None = None  # optional start (identity is ignored unless given)


@dataclass
class FitProgress:
    stage: str  # "camera", "skeleton", "silhouette", "done"
    fraction: float  # 0..1 over the whole fit
    message: str


@dataclass
class FitResult:
    params: Params
    camera: Camera
    keypoint_error_px: float
    mask_iou: float | None
    seconds: float
    projected_keypoints: np.ndarray  # (N, 2) fitted keypoints in the photo (NaN: no model point)
    target: Keypoints2D
    focal_estimated: bool
    renders: int = 0
    stage_seconds: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    history: list[dict[str, Any]] = field(default_factory=list)
    fitted_mask: np.ndarray | None = None  # (H, W) bool: the renderer's final mask (set by the add-on)
    applied_to: Any = None  # the Blender armature the fit was written to (set by the add-on)

    def to_json(self, model) -> dict[str, Any]:
        """The ``fit.json`` document (schema in docs/fitting.md)."""
        from ..rigplan import rig_fingerprint

        return {
            "params": self.params.to_dict(),
            "camera": self.camera.to_dict(),
            "seconds": float(self.seconds),
            "keypoint_error_px": float(self.keypoint_error_px),
            "mask_iou": None if self.mask_iou is None else float(self.mask_iou),
            "model": {"name": model.name, "fingerprint": rig_fingerprint(model)},
        }


# ---------------------------------------------------------------------- parameter layout
def fit_pose_joints(model) -> np.ndarray:
    """Joints whose pose the fitter estimates: all but the roots (the global transform covers
    them), fingers, jaw, eyes (no keypoints see them; they stay as they are)."""
    parents = model.joint_parents
    out = []
    for j, name in enumerate(model.joint_names):
        if parents[j] < 0:
            continue
        p = parents[j]
        if parents[p] < 0 and np.count_nonzero(parents == p) == 1:  # the single child of a root (pelvis)
            continue
        if _NOT_POSED.search(name):
            continue
        out.append(j)
    return np.asarray(out, dtype=np.int64)


class _Layout:
    """Packs the active parameter blocks into one vector."""

    def __init__(self, model, pose_joints: np.ndarray, blocks: tuple[str, ...]):
        self.blocks = blocks
        self.pose_joints = pose_joints
        size = {
            "grot": 3,
            "gtrans": 3,
            "pose": 3 * pose_joints.size,
            "skel": model.num_skeleton,
            "shape": model.num_shape,
        }
        self.slices: dict[str, slice] = {}
        o = 0
        for b in blocks:
            self.slices[b] = slice(o, o + size[b])
            o += size[b]
        self.size = o

    def pack(self, p: Params) -> np.ndarray:
        x = np.zeros(self.size)
        for b, s in self.slices.items():
            x[s] = self._get(p, b)
        return x

    def _get(self, p: Params, b: str) -> np.ndarray:
        if b == "grot":
            return p.global_rotation
        if b == "gtrans":
            return p.global_translation
        if b == "pose":
            return p.pose[self.pose_joints].reshape(-1)
        if b == "skel":
            return p.skeleton
        return p.shape

    def unpack(self, x: np.ndarray, base: Params) -> Params:
        p = base.copy()
        for b, s in self.slices.items():
            v = x[s]
            if b == "grot":
                p.global_rotation = v.copy()
            elif b == "gtrans":
                p.global_translation = v.copy()
            elif b == "pose":
                p.pose[self.pose_joints] = v.reshape(-1, 3)
            elif b == "skel":
                p.skeleton = v.copy()
            else:
                p.shape = v.copy()
        return p

    def matrix(self, jac: dict[str, np.ndarray], n_rows: int) -> np.ndarray:
        """Stack (M, 3, n_b) blocks into (M, 3, size)."""
        out = np.zeros((n_rows, 3, self.size))
        for b, s in self.slices.items():
            if b in jac:
                out[:, :, s] = jac[b]
        return out


def _heading(p: Params) -> float:
    f = euler_xyz_to_matrix(p.global_rotation) @ np.array([0.0, -1.0, 0.0])
    return math.atan2(f[0], -f[1])


def _gm(e2: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Geman–McClure cost ``σ² e² / (σ² + e²)`` and its IRLS weight ``σ⁴ / (σ² + e²)²``."""
    s2 = sigma * sigma
    return s2 * e2 / (s2 + e2), (s2 / (s2 + e2)) ** 2


# ---------------------------------------------------------------------- the solver
class _Fitter:
    def __init__(self, model, inputs: FitInputs, settings: FitSettings, render: Renderer | None):
        self.model = model
        self.inp = inputs
        self.cfg = settings
        self.render = render
        self.notes: list[str] = list(inputs.keypoints.notes)
        kp = inputs.keypoints
        validate_keypoints(kp, (inputs.width, inputs.height))
        if inputs.focal_px is not None and not (math.isfinite(inputs.focal_px) and inputs.focal_px > 0):
            raise FocalLengthError(f"focal length must be a positive number of pixels, got {inputs.focal_px!r}")
        if inputs.mask is not None:
            m = np.asarray(inputs.mask)
            if m.shape != (inputs.height, inputs.width):
                raise FitMaskError(
                    f"the mask is {m.shape[1]}×{m.shape[0]} px but the image is {inputs.width}×{inputs.height} px"
                )
            if not m.any():
                raise FitMaskError("the mask is empty (no non-zero pixel)")
        self.pose_joints = fit_pose_joints(model)
        expr = np.zeros(model.num_expression) if inputs.expression is None else inputs.expression
        self.base = Params(expression=expr).resolved(model)
        if inputs.start is not None:  # joints the fit does not estimate (fingers, jaw, eyes) keep their pose
            start = inputs.start.resolved(model)
            keep = np.setdiff1d(np.arange(model.num_joints), self.pose_joints)
            self.base.pose[keep] = start.pose[keep]
        self.base_rest = model.rest_surface(Params(expression=expr), correctives=False)[0].astype(np.float64)
        self.kp_points, self.kp_weight, missing = model_points(model, kp.format, self.base_rest)
        if missing:
            self.notes.append(f"model has no point for: {', '.join(missing)} (ignored)")
        self.target = kp.xy
        self.w = kp.confidence * self.kp_weight
        if not (self.w > 0).any():
            from ..errors import NoVisibleKeypointsError

            raise NoVisibleKeypointsError("none of the visible keypoints has a point on this model")
        self.height_px = max(kp.height_px(), 1.0)
        self.kscale = 100.0 / self.height_px  # px -> % of the person's height
        lo = model.arrays.get("pose_limit_min")
        hi = model.arrays.get("pose_limit_max")
        pj = self.pose_joints
        if lo is not None:
            self.lim_lo = np.asarray(lo, dtype=np.float64)[pj].reshape(-1)
            self.lim_hi = np.asarray(hi, dtype=np.float64)[pj].reshape(-1)
        else:
            self.lim_lo = np.full(3 * pj.size, -np.pi)
            self.lim_hi = np.full(3 * pj.size, np.pi)
        # asymmetric range-scaled pose prior: a joint that bends far one way (hip flexion) and little
        # the other (extension) is cheap to bend that way and dear the other; this is what tells a
        # leg swung forward from one swung back when the view cannot (monocular depth flips)
        a = self.cfg.pose_prior_asymmetry
        sym = 0.5 * (self.lim_hi - self.lim_lo)
        self.sigma_pos = np.clip((1 - a) * sym + a * np.maximum(self.lim_hi, 0.0), 0.05, 2.5)
        self.sigma_neg = np.clip((1 - a) * sym + a * np.maximum(-self.lim_lo, 0.0), 0.05, 2.5)
        self._prior_setup()
        self.renders = 0
        self.history: list[dict[str, Any]] = []

    # -------------------------------------------------------------- priors
    def _prior_setup(self) -> None:
        m = self.model
        K, S = m.num_skeleton, m.num_shape
        if "prior_mean" in m.arrays:
            mu = np.asarray(m.arrays["prior_mean"], dtype=np.float64)
            cov = np.asarray(m.arrays["prior_covariance"], dtype=np.float64)
        else:
            mu, cov = np.zeros(K + S), np.eye(K + S)
        cov = cov + 1e-6 * np.eye(K + S)
        self.mu_k, self.mu_s = mu[:K], mu[K:]
        ckk, cks, css = cov[:K, :K], cov[:K, K:], cov[K:, K:]
        self.wk = np.linalg.inv(np.linalg.cholesky(ckk)) if K else np.zeros((0, 0))
        gain = np.linalg.solve(ckk, cks).T if K else np.zeros((S, 0))  # Σ_sk Σ_kk⁻¹
        self.shape_gain = gain
        cond = css - gain @ cks if K else css
        self.ws = np.linalg.inv(np.linalg.cholesky(cond + 1e-6 * np.eye(S))) if S else np.zeros((0, 0))
        # unconditional (the ablation fits β^s and β^k together: use the joint prior)
        self.w_joint = np.linalg.inv(np.linalg.cholesky(cov))
        self.mu_joint = mu

    def shape_mean(self, skeleton: np.ndarray) -> np.ndarray:
        """Mean surface shape given the skeleton latents (the joint prior's conditional)."""
        if not self.model.num_shape:
            return np.zeros(0)
        if not self.model.num_skeleton:
            return self.mu_s.copy()
        return self.mu_s + self.shape_gain @ (skeleton - self.mu_k)

    # -------------------------------------------------------------- residual terms
    def _keypoints(self, body, cam: Camera, layout: _Layout | None, sel: np.ndarray, no_shape: bool = False):
        if layout is None:
            pos = self.kp_points.positions(body)
            jac = None
        else:
            blocks = tuple(b for b in layout.blocks if not (no_shape and b == "shape"))
            pos, jac = self.kp_points.jacobian(body, self.pose_joints, blocks)
        pos = pos[sel]
        uv, dp, _ = cam.project_jacobian(pos)
        e = (uv - self.target[sel]) * self.kscale
        cost, irls = _gm((e * e).sum(axis=1), self.cfg.robust_sigma)
        w = self.w[sel]
        sw = np.sqrt(w * irls)
        r = (sw[:, None] * e).reshape(-1)
        total = float((w * cost).sum())
        if layout is None:
            return total, r, None
        assert jac is not None
        J3 = layout.matrix({k: v[sel] for k, v in jac.items()}, int(sel.sum()))
        Jm = np.einsum("nij,njp->nip", dp, J3) * (self.kscale * sw)[:, None, None]
        return total, r, Jm.reshape(-1, layout.size)

    def _priors(
        self,
        p: Params,
        layout: _Layout,
        pose_ref: np.ndarray,
        pose_w: float,
        joint_prior: bool,
        skel_scale: float = 1.0,
    ):
        rs, js = [], []
        n = layout.size
        if "pose" in layout.slices:
            s = layout.slices["pose"]
            th = p.pose[self.pose_joints].reshape(-1)
            d = th - pose_ref
            sig = np.where(d >= 0, self.sigma_pos, self.sigma_neg)
            r = pose_w * d / sig
            J = np.zeros((r.size, n))
            J[np.arange(r.size), np.arange(s.start, s.stop)] = pose_w / sig
            rs.append(r)
            js.append(J)
            over = np.maximum(th - self.lim_hi, 0.0) + np.minimum(th - self.lim_lo, 0.0)
            active = over != 0
            r = self.cfg.limit_weight * over / 0.05
            J = np.zeros((r.size, n))
            J[np.arange(r.size), np.arange(s.start, s.stop)] = np.where(active, self.cfg.limit_weight / 0.05, 0.0)
            rs.append(r)
            js.append(J)
        if joint_prior and "skel" in layout.slices and "shape" in layout.slices:
            z = np.concatenate([p.skeleton, p.shape]) - self.mu_joint
            lam = np.concatenate(
                [
                    np.full(self.model.num_skeleton, skel_scale * self.cfg.skeleton_prior),
                    np.full(self.model.num_shape, 1.0),
                ]
            )
            W = self.w_joint * lam[:, None]
            rs.append(W @ z)
            J = np.zeros((z.size, n))
            ks, ss = layout.slices["skel"], layout.slices["shape"]
            J[:, ks] = W[:, : self.model.num_skeleton]
            J[:, ss] = W[:, self.model.num_skeleton :]
            js.append(J)
        else:
            if "skel" in layout.slices:
                s = layout.slices["skel"]
                W = skel_scale * self.cfg.skeleton_prior * self.wk
                rs.append(W @ (p.skeleton - self.mu_k))
                J = np.zeros((W.shape[0], n))
                J[:, s] = W
                js.append(J)
            if "shape" in layout.slices:
                s = layout.slices["shape"]
                W = self.cfg.shape_prior * self.ws
                rs.append(W @ (p.shape - self.shape_mean(p.skeleton)))
                J = np.zeros((W.shape[0], n))
                J[:, s] = W
                js.append(J)
        if not rs:
            return 0.0, np.zeros(0), np.zeros((0, n))
        r = np.concatenate(rs)
        return float(r @ r), r, np.vstack(js)

    # -------------------------------------------------------------- Levenberg–Marquardt
    def _lm(self, p0: Params, layout: _Layout, objective, iterations: int):
        """Minimise ``objective(params, layout_or_None) -> (cost, r, J)``. Yields after every step."""
        x = layout.pack(p0)
        p = p0
        cost, r, J = objective(p, layout)
        lam = 1e-3
        for _ in range(iterations):
            JtJ = J.T @ J
            g = J.T @ r
            improved = False
            for _try in range(10):
                A = JtJ + lam * (np.diag(np.diag(JtJ)) + 1e-6 * np.eye(layout.size))
                try:
                    dx = -np.linalg.solve(A, g)
                except np.linalg.LinAlgError:
                    lam *= 10
                    continue
                xn = x + dx
                pn = layout.unpack(xn, p)
                cn = objective(pn, None)[0]
                if cn < cost:
                    x, p = xn, pn
                    lam = max(lam / 3.0, 1e-7)
                    improved = True
                    break
                lam *= 10.0
            if not improved:
                break
            cost, r, J = objective(p, layout)
            yield cost
            if np.abs(dx).max() < 1e-6:
                break
        return p, cost

    def run_lm(self, p0, layout, objective, iterations):
        return (yield from self._lm(p0, layout, objective, iterations))

    # -------------------------------------------------------------- stage 1: camera
    def _sel(self, names) -> np.ndarray:
        fmt_names = self.inp.keypoints.names
        sel = np.zeros(len(fmt_names), dtype=bool)
        for n in names:
            if n in fmt_names:
                sel[fmt_names.index(n)] = True
        return sel & (self.w > 0)

    def _init_global(self, cam: Camera, heading: float) -> Params:
        """Body at rest turned by ``heading`` about the vertical, placed so its visible keypoints
        have the 2D spread and centroid of the targets."""
        p = self.base.copy()
        p.skeleton = self.mu_k.copy()
        p.shape = self.shape_mean(p.skeleton)
        p.global_rotation = np.array([0.0, 0.0, heading])
        p.global_translation = np.zeros(3)
        body = evaluate_body(self.model, p, correctives=False)
        pos = self.kp_points.positions(body)
        sel = self._sel(TORSO + ("nose", "left_ear", "right_ear", "neck", "mid_hip"))
        if sel.sum() < 3:
            sel = self.w > 0
        pc = cam.to_camera(pos[sel])
        s3 = np.sqrt(((pc[:, :2] - pc[:, :2].mean(0)) ** 2).sum(axis=1).mean())
        t2 = self.target[sel]
        s2 = np.sqrt(((t2 - t2.mean(0)) ** 2).sum(axis=1).mean())
        depth = cam.focal_px * s3 / max(s2, 1e-6) if s3 > 1e-6 else 3.0
        depth = float(np.clip(depth, 0.3, 200.0))
        centre_world = cam.ray_point(t2.mean(0), depth)
        offset = pos[sel].mean(0)  # centroid of the model points at zero translation
        p.global_translation = centre_world - offset
        return p

    def _camera_stage(self, cam: Camera):
        layout = _Layout(self.model, self.pose_joints, ("grot", "gtrans"))
        sel = self._sel(TORSO + ("nose", "left_ear", "right_ear", "left_eye", "right_eye", "neck", "mid_hip"))
        if sel.sum() < 3:
            sel = self.w > 0

        def objective(p, lay):
            body = evaluate_body(self.model, p, correctives=False)
            return self._keypoints(body, cam, lay, sel)

        found = []
        for h in range(self.cfg.headings):
            heading = 2 * np.pi * h / self.cfg.headings
            p0 = self._init_global(cam, heading)
            p, cost = yield from self.run_lm(p0, layout, objective, self.cfg.camera_iterations)
            found.append((cost, h, p))
        found.sort(key=lambda c: c[0])
        # distinct solutions (headings more than 60° apart), best first
        out: list[Params] = []
        for _cost, _h, p in found:
            yaw = _heading(p)
            if all(abs(math.remainder(yaw - _heading(q), 2 * math.pi)) > math.radians(60) for q in out):
                out.append(p)
        return out[: max(1, self.cfg.hypotheses)]

    # -------------------------------------------------------------- stage 2: skeleton + pose
    def _skeleton_stage(self, p: Params, cam: Camera, iterations: tuple[int, ...], prior_scale: float = 1.0):
        blocks: tuple[str, ...] = ("grot", "gtrans", "pose", "skel")
        if self.cfg.shape_from_keypoints:
            blocks = (*blocks, "shape")
        layout = _Layout(self.model, self.pose_joints, blocks)
        sel = self.w > 0
        pose_ref = np.zeros(3 * self.pose_joints.size)
        cost = math.inf
        for k, iters in enumerate(iterations):
            pw = prior_scale * self.cfg.pose_prior[min(k, len(self.cfg.pose_prior) - 1)]

            def objective(q, lay, pw=pw):
                body = evaluate_body(self.model, q, correctives=self.cfg.correctives)
                c1, r1, j1 = self._keypoints(body, cam, lay, sel)
                c2, r2, j2 = self._priors(
                    q, lay or layout, pose_ref, pw, self.cfg.shape_from_keypoints, skel_scale=prior_scale
                )
                if lay is None:
                    return c1 + c2, None, None
                return c1 + c2, np.concatenate([r1, r2]), np.vstack([j1, j2])

            p, cost = yield from self.run_lm(p, layout, objective, iters)
            if not self.cfg.shape_from_keypoints:
                p.shape = self.shape_mean(p.skeleton)
                cost = objective(p, None)[0]
        if self.cfg.limb_flips and len(iterations) == len(self.cfg.pose_iterations):
            p, cost = yield from self._flip_limbs(p, cam, layout, objective, cost)
        return p, cost

    _LIMBS = (("hip_l", "knee_l"), ("hip_r", "knee_r"), ("shoulder_l", "elbow_l"), ("shoulder_r", "elbow_r"))

    def _flip_limbs(self, p: Params, cam: Camera, layout: _Layout, objective, cost: float):
        """Try each limb swung to the other side of its depth ambiguity (the bone's direction with
        its component along the viewing ray negated), refine briefly, keep what lowers the cost.
        A single photo cannot tell such flips apart; the asymmetric pose prior usually can."""
        m = self.model
        for a, b in self._LIMBS:
            if a not in m.joint_names or b not in m.joint_names:
                continue
            ja, jb = m.joint_index(a), m.joint_index(b)
            if ja not in self.pose_joints:
                continue
            st = m.skeleton(p)
            ta, tb = st.translations[ja], st.translations[jb]
            d = tb - ta
            ray = ta - cam.location
            ray /= np.linalg.norm(ray)
            d2 = d - 2.0 * (d @ ray) * ray
            if np.linalg.norm(np.cross(d, d2)) < 1e-4 * (d @ d):  # the bone is across the ray: no flip
                continue
            u, v = d / np.linalg.norm(d), d2 / np.linalg.norm(d2)
            axis = np.cross(u, v)
            ang = math.atan2(np.linalg.norm(axis), float(u @ v))
            rdelta = axis_angle_to_matrix(axis / np.linalg.norm(axis), np.asarray(ang))
            pr = st.rotations[m.joint_parents[ja]] @ m.prerotation_matrices[ja]
            wj = st.rotations[ja]
            q = p.copy()
            q.pose[ja] = matrix_to_euler_xyz(pr.T @ rdelta @ wj)
            q, c = yield from self.run_lm(q, layout, objective, self.cfg.flip_iterations)
            if not self.cfg.shape_from_keypoints:
                q.shape = self.shape_mean(q.skeleton)
                c = objective(q, None)[0]
            self.history.append({"stage": "flip", "limb": a, "cost": c, "kept": c < cost})
            if c < cost:
                p, cost = q, c
        return p, cost

    # -------------------------------------------------------------- stage 3: silhouette
    def _silhouette_objective(self, cam, so, spts, tgt: Outline, layout, pose_ref, q, lay, sel):
        body = evaluate_body(self.model, q, correctives=self.cfg.correctives)
        cfg = self.cfg
        # keypoints keep pose and global; β^s comes from the mask only
        c1, r1, j1 = self._keypoints(body, cam, lay, sel, no_shape=True)
        if lay is None:
            pos = spts.positions(body)
            jac = None
        else:
            pos, jac = spts.jacobian(body, self.pose_joints, layout.blocks)
        uv, dp, _ = cam.project_jacobian(pos)
        qpt = uv + so.offsets
        n_sil = max(qpt.shape[0], 1)
        norm = math.sqrt(cfg.silhouette_weight / n_sil)
        # model outline -> target outline (point-to-line along the target normal)
        i, _ = nearest(qpt, tgt.points)
        e_a = ((qpt - tgt.points[i]) * tgt.normals[i]).sum(axis=1)
        ca, wa = _gm(e_a**2, cfg.silhouette_sigma_px)
        side = np.where(e_a < 0, cfg.inside_weight, 1.0)
        # target outline -> nearest model outline point
        k, _ = nearest(tgt.points, qpt)
        e_b = ((qpt[k] - tgt.points) * tgt.normals).sum(axis=1)
        cb, wb = _gm(e_b**2, cfg.silhouette_sigma_px)
        nb = math.sqrt(cfg.silhouette_weight * cfg.reverse_weight / max(tgt.points.shape[0], 1))
        cost_sil = cfg.silhouette_weight * float((side * ca).sum()) / n_sil
        cost_sil += cfg.silhouette_weight * cfg.reverse_weight * float(cb.sum()) / max(tgt.points.shape[0], 1)
        c3, r3, j3 = self._priors(q, lay or layout, pose_ref, cfg.pose_refine_prior, False)
        total = c1 + cost_sil + c3
        if lay is None:
            return total, None, None
        sa = norm * np.sqrt(side * wa)
        sb = nb * np.sqrt(wb)
        J3 = layout.matrix(jac, pos.shape[0])  # (N, 3, P)
        dq = np.einsum("nij,njp->nip", dp, J3)  # (N, 2, P)
        ja = np.einsum("nc,ncp->np", tgt.normals[i], dq) * sa[:, None]
        jb = np.einsum("nc,ncp->np", tgt.normals, dq[k]) * sb[:, None]
        r = np.concatenate([r1, sa * e_a, sb * e_b, r3])
        Jm = np.vstack([j1, ja, jb, j3])
        return total, r, Jm

    def _silhouette_stage(self, p: Params, cam: Camera, mask: np.ndarray, progress):
        cfg = self.cfg
        blocks = ("grot", "gtrans", "pose", "shape") if cfg.refine_pose else ("shape",)
        layout = _Layout(self.model, self.pose_joints, blocks)
        tgt = mask_outline(mask).subsample(cfg.max_outline_points)
        sel = self.w > 0
        pose_ref = p.pose[self.pose_joints].reshape(-1).copy()
        best_iou = -1.0
        for rnd in range(cfg.silhouette_rounds):
            verts = self.model.forward(p, correctives=cfg.correctives).vertices
            assert self.render is not None
            ids = self.render(verts, cam)
            self.renders += 1
            cur_iou = iou(ids >= 0, mask)
            self.history.append({"stage": "silhouette", "round": rnd, "iou": cur_iou})
            if cur_iou > best_iou:
                best_iou, best_p = cur_iou, p
            yield progress(rnd, f"round {rnd + 1}/{cfg.silhouette_rounds}: IoU {cur_iou:.3f}")
            uv = cam.project(verts)
            so = surface_outline(ids, self.model.faces, uv, cfg.max_outline_points)
            if so.faces.size == 0:
                self.notes.append("the body is not visible in the camera; silhouette stage skipped")
                return p, None
            spts = BodyPoints.for_surface(self.model, so.faces, so.barycentrics, base_rest=self.base_rest)

            def objective(q, lay, so=so, spts=spts):
                return self._silhouette_objective(cam, so, spts, tgt, layout, pose_ref, q, lay, sel)

            p, _ = yield from self.run_lm(p, layout, objective, cfg.silhouette_inner)
        verts = self.model.forward(p, correctives=cfg.correctives).vertices
        assert self.render is not None
        ids = self.render(verts, cam)
        self.renders += 1
        final_iou = iou(ids >= 0, mask)
        if final_iou < best_iou:
            p, final_iou = best_p, best_iou
        return p, final_iou

    # -------------------------------------------------------------- whole fit
    def run(self) -> Generator[FitProgress, None, FitResult]:
        t0 = time.perf_counter()
        cfg = self.cfg
        inp = self.inp
        use_mask = cfg.use_mask and inp.mask is not None and self.render is not None and not cfg.shape_from_keypoints
        w_cam, w_skel, w_sil = (0.2, 0.4, 0.4) if use_mask else (0.35, 0.65, 0.0)
        times: dict[str, float] = {}
        counter = {"n": 0}

        def tick(stage, base, span, expected, msg):
            counter["n"] += 1
            frac = base + span * min(1.0, counter["n"] / max(expected, 1))
            return FitProgress(stage, min(frac, 0.999), msg)

        # stage 1 (+ focal grid)
        focal_estimated = inp.focal_px is None
        candidates = (
            [inp.focal_px]
            if inp.focal_px is not None
            else [focal_mm_to_px(f, inp.width, inp.height) for f in cfg.focal_grid_mm]
        )
        best = None
        n_exp = len(candidates) * (cfg.headings * cfg.camera_iterations + sum(cfg.focal_search_iterations))
        for f in candidates:
            cam = Camera(f, inp.width, inp.height, default_camera_matrix())
            msg = f"camera (f = {f:.0f} px)"
            starts = yield from self._drive(self._camera_stage(cam), lambda m=msg: tick("camera", 0.0, w_cam, n_exp, m))
            if len(candidates) > 1:
                msg = f"focal search (f = {f:.0f} px)"
                gen = self._skeleton_stage(starts[0], cam, cfg.focal_search_iterations)
                _p, cost = yield from self._drive(gen, lambda m=msg: tick("camera", 0.0, w_cam, n_exp, m))
            else:
                cost = 0.0
            self.history.append({"stage": "camera", "focal_px": f, "cost": cost})
            if best is None or cost < best[2]:
                best = (starts, cam, cost)
        assert best is not None
        starts, cam, _ = best
        times["camera"] = time.perf_counter() - t0
        # stage 2, from each distinct stage-1 solution
        t1 = time.perf_counter()
        counter["n"] = 0
        n_exp = sum(cfg.pose_iterations) * len(starts)
        found = []
        for k, p0 in enumerate(starts):
            gen = self._skeleton_stage(p0, cam, cfg.pose_iterations)
            msg = f"skeleton and pose ({k + 1}/{len(starts)})"
            p, cost = yield from self._drive(gen, lambda m=msg: tick("skeleton", w_cam, w_skel, n_exp, m))
            self.history.append({"stage": "skeleton", "start": k, "cost": cost})
            found.append((cost, k, p))
        cost, _, p = min(found, key=lambda c: c[0])
        scale = self._noise_prior_scale(p, cam)
        if scale > 1.0:
            # noisy keypoints: fit them less closely (the discrepancy principle): the residual level
            # tells the noise, the priors grow with it; re-run the annealing from this solution
            gen = self._skeleton_stage(p, cam, cfg.pose_iterations[1:], prior_scale=scale)
            msg = f"skeleton and pose (noise-adapted priors ×{scale:.1f})"
            p, cost = yield from self._drive(gen, lambda m=msg: tick("skeleton", w_cam, w_skel, n_exp, m))
            self.history.append({"stage": "skeleton", "prior_scale": scale, "cost": cost})
        times["skeleton"] = time.perf_counter() - t1
        # stage 3
        mask_iou = None
        if use_mask:
            t2 = time.perf_counter()
            counter["n"] = 0
            n_exp = cfg.silhouette_rounds * (1 + cfg.silhouette_inner)

            def prog(rnd, msg):
                return tick("silhouette", w_cam + w_skel, w_sil, n_exp, f"silhouette {msg}")

            gen = self._silhouette_stage(p, cam, np.asarray(inp.mask, dtype=bool), prog)
            p, mask_iou = yield from self._drive(
                gen, lambda: tick("silhouette", w_cam + w_skel, w_sil, n_exp, "silhouette")
            )
            times["silhouette"] = time.perf_counter() - t2
        elif inp.mask is not None and self.render is None:
            self.notes.append("a mask was given but no renderer: surface shape from the prior")
        elif inp.mask is None:
            self.notes.append("no mask: the surface shape is the prior's mean for the fitted skeleton")
        # final numbers in a tidy world frame: character at the origin facing −Y, camera around it
        p, cam = self._reframe(p, cam)
        body = evaluate_body(self.model, p, correctives=cfg.correctives)
        uv = cam.project(self.kp_points.positions(body))
        uv[self.kp_weight <= 0] = np.nan  # keypoints this model has no point for
        vis = self.w > 0
        err = float(np.linalg.norm(uv[vis] - self.target[vis], axis=1).mean())
        seconds = time.perf_counter() - t0
        yield FitProgress("done", 1.0, f"done: {err:.1f} px keypoint error")
        return FitResult(
            params=p,
            camera=cam,
            keypoint_error_px=err,
            mask_iou=mask_iou,
            seconds=seconds,
            projected_keypoints=uv,
            target=inp.keypoints,
            focal_estimated=focal_estimated,
            renders=self.renders,
            stage_seconds=times,
            notes=self.notes,
            history=self.history,
        )

    def _noise_prior_scale(self, p: Params, cam: Camera) -> float:
        """Prior scale from the keypoint residual (RMS, % of the person's height) relative to
        ``noise_reference``: 1 for near-exact keypoints, up to ``max_prior_scale``."""
        if not self.cfg.adaptive_priors:
            return 1.0
        body = evaluate_body(self.model, p, correctives=self.cfg.correctives)
        vis = self.w > 0
        e = (cam.project(self.kp_points.positions(body)[vis]) - self.target[vis]) * self.kscale
        w = self.w[vis]
        rms = float(np.sqrt((w * (e * e).sum(axis=1)).sum() / max(w.sum(), 1e-9) / 2.0))
        self.history.append({"stage": "noise", "residual_rms_pct": rms})
        return float(np.clip(rms / self.cfg.noise_reference, 1.0, self.cfg.max_prior_scale))

    @staticmethod
    def _drive(gen, make_progress):
        """Run a stage generator, turning its yields into FitProgress (stage yields may be numbers)."""
        try:
            while True:
                item = next(gen)
                yield item if isinstance(item, FitProgress) else make_progress()
        except StopIteration as stop:
            return stop.value

    def _reframe(self, p: Params, cam: Camera) -> tuple[Params, Camera]:
        """Rigidly move body and camera together: the body's heading to −Y, its root above the
        origin, its lowest point on z = 0. The image is unchanged."""
        rg = euler_xyz_to_matrix(p.global_rotation)
        fwd = rg @ np.array([0.0, -1.0, 0.0])
        yaw = math.atan2(fwd[0], -fwd[1])  # angle from −Y towards +X
        rz = euler_xyz_to_matrix(np.array([0.0, 0.0, -yaw]))
        t = np.eye(4)
        t[:3, :3] = rz
        q = p.copy()
        q.global_rotation = matrix_to_euler_xyz(rz @ rg)
        q.global_translation = rz @ p.global_translation
        verts = self.model.forward(q, correctives=self.cfg.correctives).vertices
        root = self.model.skeleton(q).translations[0]
        shift = np.array([-root[0], -root[1], -float(verts[:, 2].min())])
        q.global_translation = q.global_translation + shift
        t[:3, 3] = shift
        return q, cam.moved(t)


def iter_fit(
    model, inputs: FitInputs, render: Renderer | None = None, settings: FitSettings | None = None
) -> Generator[FitProgress, None, FitResult]:
    """Fit step by step: yields :class:`FitProgress`, returns the :class:`FitResult`.

    Input errors (typed :class:`~atlas_addon.core.errors.FitError` subclasses) are raised when the
    generator is created... on the first ``next()``; nothing is ever written anywhere by the solver.
    """
    with single_threaded_blas():
        fitter = _Fitter(model, inputs, settings or FitSettings(), render)
        gen = fitter.run()
    while True:  # BLAS is single-threaded during each step only, restored while the caller runs
        with single_threaded_blas():
            try:
                step = next(gen)
            except StopIteration as stop:
                return stop.value
        try:
            yield step
        except GeneratorExit:
            gen.close()
            raise


def fit(
    model,
    inputs: FitInputs,
    render: Renderer | None = None,
    settings: FitSettings | None = None,
    progress: Callable[[FitProgress], None] | None = None,
) -> FitResult:
    """Run :func:`iter_fit` to the end (``progress`` receives each step)."""
    gen = iter_fit(model, inputs, render, settings)
    try:
        while True:
            step = next(gen)
            if progress is not None:
                progress(step)
    except StopIteration as stop:
        return stop.value
