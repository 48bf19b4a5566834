"""Rest-pose kinematics of the attribute model, attribute fitting, exact LBS inversion and PCA.

At zero pose every joint keeps its template world rotation, so the model's skeleton is

    t(k) = sum_{j in chain(k)} f_j d_j,      f_j = 2^{u_j} (1 + L_j)

with ``d_j`` the template world offset of point j from its parent, ``u_j`` the accumulated log2
scale of the parent's space and ``L_j`` the summed length attributes of joint j (end sites have no
length attribute). This is exactly what :func:`atlas_addon.core.kinematics.forward_kinematics`
computes for ``Params(skeletal_attributes=l)`` (tested in tests/unit/test_build_default_model.py),
written in closed form so hundreds of bodies fit in one batched Gauss-Newton solve.
"""

from __future__ import annotations

import numpy as np

LN2 = float(np.log(2.0))


class RestSkeleton:
    """Closed-form rest skeleton of the attribute model over joints + end sites ("points")."""

    def __init__(self, template_points: np.ndarray, parents: np.ndarray, S: np.ndarray, T: np.ndarray):
        """template_points (K, 3) world; parents (K,) (-1 root); S, T (K, A) scale / length tables."""
        self.P0 = np.asarray(template_points, dtype=np.float64)
        self.parents = np.asarray(parents, dtype=np.int64)
        K = self.parents.size
        self.S = np.asarray(S, dtype=np.float64)
        self.T = np.asarray(T, dtype=np.float64)
        anc = np.zeros((K, K))
        for k in range(K):
            j = k
            while j >= 0:
                anc[k, j] = 1.0
                j = self.parents[j]
        self.anc = anc  # anc[k, j] = 1 if j is k or an ancestor of k
        self.d = self.P0 - np.where(self.parents[:, None] >= 0, self.P0[np.maximum(self.parents, 0)], 0.0)
        # u_j = accumulated log2 scale of the parent's space = anc[parent(j)] @ S
        par_anc = np.where(self.parents[:, None] >= 0, anc[np.maximum(self.parents, 0)], 0.0)
        self.U = par_anc @ self.S  # (K, A)
        self.C = anc @ self.S  # (K, A): log2 scale of point k's own space

    def factors(self, ell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ell = np.atleast_2d(ell)
        u = ell @ self.U.T
        L = ell @ self.T.T
        return np.exp2(u) * (1.0 + L), u

    def points(self, ell: np.ndarray) -> np.ndarray:
        """(N, K, 3) world positions for attributes (N, A)."""
        f, _ = self.factors(ell)
        return np.matmul(self.anc[None], f[:, :, None] * self.d[None])

    def scales(self, ell: np.ndarray) -> np.ndarray:
        """(N, K) world uniform scale of each point's space."""
        return np.exp2(np.atleast_2d(ell) @ self.C.T)

    def jacobian(self, ell: np.ndarray) -> np.ndarray:
        """(N, K*3, A) d points / d attributes."""
        ell = np.atleast_2d(ell)
        f, u = self.factors(ell)
        G = f[:, :, None] * LN2 * self.U[None] + np.exp2(u)[:, :, None] * self.T[None]  # (N, K, A)
        H = self.d[None, :, :, None] * G[:, :, None, :]  # (N, K, 3, A)
        N, K, _, A = H.shape
        return (self.anc @ H.reshape(N, K, 3 * A)).reshape(N, K * 3, A)

    def fit(
        self,
        targets: np.ndarray,
        basis: np.ndarray | None = None,
        ridge: float = 1e-6,
        point_weights: np.ndarray | None = None,
        iterations: int = 8,
        chunk: int = 256,
        center: np.ndarray | None = None,
    ) -> np.ndarray:
        """Gauss-Newton fit of attributes (or latents z with ell = z @ basis) to target points (N, K, 3).

        Minimises sum_k w_k |t_k - target_k|^2 + ridge |z - center|^2. Returns (N, A) or (N, n_basis).
        The weak ridge only decides the exactly degenerate directions (e.g. body scale against every
        bone length at once), where it picks the smallest change.
        """
        targets = np.asarray(targets, dtype=np.float64)
        N, K, _ = targets.shape
        A = self.S.shape[1]
        nz = A if basis is None else basis.shape[0]
        w = np.ones(K) if point_weights is None else np.asarray(point_weights, dtype=np.float64)
        w3 = np.repeat(w, 3)
        out = np.zeros((N, nz))
        c = np.zeros(nz) if center is None else np.asarray(center, dtype=np.float64)
        for c0 in range(0, N, chunk):
            tgt = targets[c0 : c0 + chunk].reshape(-1, K * 3)
            z = np.tile(c, (tgt.shape[0], 1))
            for _ in range(iterations):
                ell = z if basis is None else z @ basis
                r = tgt - self.points(ell).reshape(-1, K * 3)
                Jm = self.jacobian(ell)
                if basis is not None:
                    Jm = Jm @ basis.T
                Jw = Jm * w3[None, :, None]
                JwT = np.ascontiguousarray(Jw.transpose(0, 2, 1))
                JtJ = JwT @ Jm + ridge * np.eye(nz)[None]
                rhs = (JwT @ r[..., None])[..., 0] - ridge * (z - c)
                step = np.linalg.solve(JtJ, rhs[..., None])[..., 0]
                z = z + step
                if np.abs(step).max() < 1e-10:
                    break
            out[c0 : c0 + chunk] = z
        return out


def lbs_rest_coefficients(
    skel: RestSkeleton, ell: np.ndarray, dense_weights: np.ndarray, num_joints: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex LBS at zero pose: x = a_i x0 + b_i with a (N, V), b (N, V, 3).

    Joint skinning transform A_j = [s_j I | t_j - s_j t0_j] (no rotation at zero pose).
    """
    ell = np.atleast_2d(ell)
    t = skel.points(ell)[:, :num_joints]
    s = skel.scales(ell)[:, :num_joints]
    t0 = skel.P0[:num_joints]
    W = dense_weights.astype(np.float64)
    a = s @ W.T  # (N, V)
    b = np.einsum("vj,njc->nvc", W, t - s[:, :, None] * t0[None], optimize=True)
    return a, b


def pca(data: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA of rows (N, D) around their mean via the Gram matrix (deterministic signs).

    Returns (mean (D,), components (k, D) unit norm, std (k,) of the coefficients).
    """
    X = np.asarray(data, dtype=np.float64)
    mean = X.mean(axis=0)
    Xc = X - mean
    G = Xc @ Xc.T
    evals, evecs = np.linalg.eigh(G)
    order = np.argsort(evals)[::-1][:k]
    evals = np.clip(evals[order], 0.0, None)
    comps = evecs[:, order].T @ Xc
    norms = np.linalg.norm(comps, axis=1)
    comps = comps / np.where(norms > 0, norms, 1.0)[:, None]
    # sign convention: the largest-magnitude entry of every component is positive
    big = np.argmax(np.abs(comps), axis=1)
    comps *= np.sign(comps[np.arange(k), big])[:, None]
    std = np.sqrt(evals / max(X.shape[0] - 1, 1))
    return mean, comps, std


def surface_jacobian(
    skel: RestSkeleton, template: np.ndarray, dense_weights: np.ndarray, num_joints: int
) -> np.ndarray:
    """(3V, A) derivative of the rest-pose LBS surface with respect to the attributes at zero."""
    A = skel.S.shape[1]
    zero = np.zeros((1, A))
    Jp = skel.jacobian(zero)[0].reshape(-1, 3, A)[:num_joints]  # (J, 3, A) d t_j / d l
    Cs = LN2 * skel.C[:num_joints]  # (J, A) d s_j / d l at s = 1
    W = dense_weights.astype(np.float64)
    t0 = skel.P0[:num_joints]
    # dx_i = sum_j w_ij [ds_j (x_i - t0_j) + dt_j]
    term_s = (W @ Cs)[:, None, :] * template[:, :, None] - np.einsum("vj,jc,ja->vca", W, t0, Cs, optimize=True)
    term_t = np.einsum("vj,jca->vca", W, Jp, optimize=True)
    return (term_s + term_t).reshape(-1, A)


def metric_pca(data: np.ndarray, metric: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA of rows (N, A) under the inner product ``x^T M y`` (e.g. M = J^T J of the surface).

    Returns (basis (k, A) such that data ~ beta @ basis with unit-variance beta, projector (A, k) with
    beta = (x - mean) @ projector, fraction of the M-weighted variance explained).
    """
    X = np.asarray(data, dtype=np.float64)
    Xc = X - X.mean(axis=0)
    evals_m, evecs_m = np.linalg.eigh(0.5 * (metric + metric.T))
    evals_m = np.clip(evals_m, evals_m.max() * 1e-12, None)
    Mh = (evecs_m * np.sqrt(evals_m)) @ evecs_m.T
    Mih = (evecs_m / np.sqrt(evals_m)) @ evecs_m.T
    Z = Xc @ Mh
    C = Z.T @ Z / max(X.shape[0] - 1, 1)
    lam, U = np.linalg.eigh(C)
    order = np.argsort(lam)[::-1]
    lam, U = np.clip(lam[order], 0.0, None), U[:, order]
    big = np.argmax(np.abs(U), axis=0)
    U = U * np.sign(U[big, np.arange(U.shape[1])])[None]
    lam_k, U_k = lam[:k], U[:, :k]
    basis = np.sqrt(lam_k)[:, None] * (Mih @ U_k).T  # (k, A)
    projector = (Mh @ U_k) / np.sqrt(lam_k)[None]  # (A, k)
    return basis, projector, float(lam_k.sum() / lam.sum())
