"""bpy-free heart of the live pose-corrective evaluator.

A host (the Blender handler, a test, a game-engine bridge) hands over the posed joint matrices of
one character in its own joint order, flattened the way Blender's
``pose.bones.foreach_get("matrix", buf)`` delivers them (16 floats per bone, column-major, armature
space). :class:`LiveCorrectives` maps them to the model's joint order, recovers the local pose
rotations (so constraints/IK count, any rotation mode works), updates the incremental
:class:`~atlas_addon.core.correctives.CorrectiveState` and returns the new offsets — or ``None``
when nothing changed, so the host can skip the write entirely.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .correctives import CorrectiveState
from .posing import _inv_sim, local_rotations, relative_rest

__all__ = ["LiveCorrectives"]


class LiveCorrectives:
    """Per-character incremental corrective evaluation from host joint matrices."""

    #: features this close to zero are exact zeros (float32 host matrices at rest carry ~1e-7 noise)
    epsilon = 2e-6

    def __init__(self, model, host_joint_names: Sequence[str]):
        if model.correctives is None:
            raise ValueError("model has no correctives")
        names = list(host_joint_names)
        missing = [n for n in model.joint_names if n not in names]
        if missing:
            raise KeyError(f"host skeleton lacks joints {missing[:5]}{'…' if len(missing) > 5 else ''}")
        self.model = model
        self.order = np.array([names.index(n) for n in model.joint_names], dtype=np.int64)
        self.num_host = len(names)
        self._rest_rel_inv = _inv_sim(relative_rest(model.joint_rest_matrices, model.joint_parents))
        self.state: CorrectiveState = model.correctives.new_state()
        self._last_input: dict[bool, np.ndarray] = {}
        self.updates = 0
        self.skipped = 0

    def reset(self) -> None:
        self.state.reset()
        self._last_input.clear()

    def forget_input(self) -> None:
        """Forget the last host input, so the next ``update_from_host`` recomputes even when the
        matrices are unchanged (the incremental state is kept)."""
        self._last_input.clear()

    def last_input(self, basis: bool = False) -> np.ndarray | None:
        """The last host input fed with ``basis`` (a copy kept by :meth:`update_from_host`), or None."""
        return self._last_input.get(basis)

    @property
    def delta(self) -> np.ndarray:
        """Current offsets (V, 3) float64 in the model's vertex order."""
        return self.state.delta

    def rotations_from_host(self, flat: np.ndarray) -> np.ndarray:
        mats = np.asarray(flat, dtype=np.float64).reshape(self.num_host, 4, 4).transpose(0, 2, 1)
        return local_rotations(mats[self.order], None, self.model.joint_parents, self._rest_rel_inv)

    def rotations_from_host_basis(self, flat: np.ndarray) -> np.ndarray:
        """Local rotations from per-bone *local* matrices (``foreach_get("matrix_basis")``)."""
        mats = np.asarray(flat, dtype=np.float64).reshape(self.num_host, 4, 4).transpose(0, 2, 1)[self.order, :3, :3]
        return mats / np.cbrt(np.linalg.det(mats))[:, None, None]

    def update_rotations(self, rotations: np.ndarray, tolerance: float = 0.0) -> np.ndarray | None:
        """Feed model-order local rotations (J, 3, 3). Returns offsets if they changed, else None."""
        changed = self.state.update(rotations=rotations, epsilon=self.epsilon, tolerance=tolerance)
        self.updates += 1
        return self.state.delta if changed else None

    def update_from_host(self, flat: np.ndarray, tolerance: float = 0.0, basis: bool = False) -> np.ndarray | None:
        """Feed ``foreach_get("matrix")`` output (armature-space pose matrices; constraints count)
        or, with ``basis=True``, ``foreach_get("matrix_basis")`` output (local channels). Returns
        offsets (V, 3) if they changed, else None. ``tolerance`` ignores feature changes below it."""
        flat = np.asarray(flat)
        last = self._last_input.get(basis)
        if last is not None and np.array_equal(flat, last):
            self.skipped += 1
            return None
        self._last_input[basis] = flat.copy()
        rot = self.rotations_from_host_basis(flat) if basis else self.rotations_from_host(flat)
        return self.update_rotations(rot, tolerance)

    def update_from_pose(self, pose: np.ndarray) -> np.ndarray | None:
        """Same from a model-order Euler pose (J, 3) (e.g. baking from parameters)."""
        return self.state.delta if self.state.update(pose=pose) else None
