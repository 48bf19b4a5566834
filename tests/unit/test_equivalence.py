"""The rebuild-equivalence rules (tools/mh/equivalence.py) on the committed default body, no wheel needed.

They must accept what legitimately differs between CPUs (a shape component with the other sign, with its
coefficients flipped too; float noise far below the tolerances) and reject what a user would see (a template
moved by 10 um, a changed integer, coefficients left in the old sign).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from atlas_addon.core import model_format as fmt
from atlas_addon.core.model import default_model_path
from tools.mh import equivalence as EQ


@pytest.fixture(scope="module")
def committed():
    return fmt.read_npz(default_model_path())


def _bad(rows):
    return [r.key for r in rows if not r.ok]


def _flip_shape(arrays, comps):
    """What a CPU with other eigenvector signs builds: components and everything expressed in them flipped."""
    out = dict(arrays)
    K = out["skeleton_basis"].shape[0]
    s = np.ones(out["shape_basis"].shape[0])
    s[comps] = -1.0
    S = np.concatenate([np.ones(K), s])
    out["shape_basis"] = arrays["shape_basis"] * s[:, None, None].astype(np.float16)
    out["preset_shape"] = (arrays["preset_shape"] * s).astype(np.float32)
    out["prior_covariance"] = arrays["prior_covariance"] * np.outer(S, S)
    out["prior_mean"] = arrays["prior_mean"] * S
    return out


def test_identical_files_are_equivalent(committed):
    rows = EQ.compare_arrays(committed, committed) + EQ.compare_forward(committed, committed, samples=2)
    assert not _bad(rows)
    assert all(r.error == 0.0 for r in rows if r.rule != "float16")


def test_sign_flipped_components_are_equivalent(committed):
    other = _flip_shape(committed, [19, 45])
    other["skeleton_basis"] = committed["skeleton_basis"] * np.float32(-1.0)  # every skeleton component
    other["preset_skeleton"] = -committed["preset_skeleton"]
    K = committed["skeleton_basis"].shape[0]
    other["prior_covariance"][:K, K:] *= -1.0
    other["prior_covariance"][K:, :K] *= -1.0
    rows = EQ.compare_arrays(other, committed) + EQ.compare_forward(other, committed, samples=2)
    assert not _bad(rows), [str(r) for r in rows if not r.ok]


def test_a_rotation_inside_a_subspace_is_equivalent(committed):
    other = dict(committed)
    c, s = np.cos(0.3), np.sin(0.3)
    B = committed["shape_basis"].astype(np.float64)
    mixed = B.copy()
    mixed[30], mixed[31] = c * B[30] - s * B[31], s * B[30] + c * B[31]
    other["shape_basis"] = mixed.astype(np.float16)
    R = np.eye(B.shape[0])
    R[30:32, 30:32] = [[c, -s], [s, c]]
    other["preset_shape"] = (committed["preset_shape"].astype(np.float64) @ R.T).astype(np.float32)
    K = committed["skeleton_basis"].shape[0]
    T = np.eye(K + B.shape[0])
    T[K:, K:] = R
    other["prior_covariance"] = T @ committed["prior_covariance"] @ T.T
    rows = EQ.compare_arrays(other, committed)
    assert not _bad(rows), [str(r) for r in rows if not r.ok]
    assert next(r for r in rows if r.key == "shape_basis").rule == "mixed"


@pytest.mark.parametrize(
    "change, expect",
    [
        (lambda a: {"template": a["template"] + np.float32(1e-5)}, {"template", "forward vertices"}),
        (lambda a: {"joint_offsets": a["joint_offsets"] * (1 + 1e-5)}, {"joint_offsets", "forward joints"}),
        (lambda a: {"faces": a["faces"][:, ::-1].copy()}, {"faces"}),
        (lambda a: {"skin_weights": a["skin_weights"] * np.float32(1 + 1e-5)}, {"skin_weights"}),
        (lambda a: {"preset_shape": a["preset_shape"] * np.float32(1.001)}, {"preset_shape"}),
        (lambda a: {"template": a["template"].astype(np.float64)}, {"template"}),
    ],
)
def test_real_differences_are_caught(committed, change, expect):
    other = dict(committed)
    other.update(change(committed))
    bad = set(_bad(EQ.compare_arrays(other, committed)))
    bad |= set(_bad(EQ.compare_forward(other, committed, samples=2)))
    assert expect <= bad, bad


def test_flipped_basis_with_unflipped_coefficients_is_caught(committed):
    other = _flip_shape(committed, [3])
    other["preset_shape"] = committed["preset_shape"]  # presets left in the old sign: a different body
    assert "preset_shape" in _bad(EQ.compare_arrays(other, committed))


def test_exact_content_hash_is_in_the_sidecar_and_ignores_floats_and_dates(committed):
    meta = fmt.parse_metadata(committed)
    side = json.loads(default_model_path().with_suffix(".provenance.json").read_text())
    h = EQ.exact_content_sha256(committed, meta)
    assert side["exact_content_sha256"] == h
    noisy = dict(committed, template=committed["template"] + np.float32(1e-6))
    later = dict(meta, provenance=dict(meta["provenance"], build_date="2099-01-01T00:00:00+00:00", numpy="9"))
    assert EQ.exact_content_sha256(noisy, later) == h
    assert EQ.exact_content_sha256(dict(committed, faces=committed["faces"][::-1].copy()), meta) != h
    assert EQ.exact_content_sha256(committed, dict(meta, joint_names=meta["joint_names"][::-1])) != h
    assert EQ.exact_content_sha256(committed, dict(meta, provenance=dict(meta["provenance"], seed=1))) != h
