"""Which frame gets which baked corrective key, and the keyframes that switch the keys (bpy-free).

Shared by the live-corrective bake (``drivers/correctives/bake.py``, keys on the user's character)
and the exporter (``export/``, keys on the export copy), so both write the same layout:

* one key per *distinct* frame: a frame whose offsets equal the previous frame's (within
  :data:`SAME_TOLERANCE`) reuses that key; a frame without offsets gets no key;
* a key's value is 1 on its own frames and 0 on the neighbouring sampled frames (linear
  interpolation, so a sub-frame blends the two adjacent correctives), and nothing elsewhere: the
  number of keyframes grows with the number of keys, not keys × frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SAME_TOLERANCE", "BakeSchedule", "KeyAssigner"]

#: m: consecutive frames whose offsets differ by less than this share a key
SAME_TOLERANCE = 1e-7


@dataclass
class BakeSchedule:
    """``frames`` (sampled, ascending) and per frame the key index it shows (-1 = none)."""

    frames: list[int] = field(default_factory=list)
    assignment: list[int] = field(default_factory=list)
    num_keys: int = 0

    @property
    def step(self) -> int:
        return self.frames[1] - self.frames[0] if len(self.frames) > 1 else 1

    def own_frames(self, key: int) -> list[int]:
        return [f for f, k in zip(self.frames, self.assignment) if k == key]

    def keyframes(self, key: int) -> list[tuple[int, float]]:
        """(frame, value) keyframes of one key: 1 on its frames, 0 on the frames around them."""
        own = self.own_frames(key)
        own_set = set(own)
        marks: dict[int, float] = {}
        for f in own:
            marks[f] = 1.0
            for g in (f - self.step, f + self.step):
                if g not in own_set:
                    marks.setdefault(g, 0.0)
        return sorted(marks.items())

    def weights(self) -> np.ndarray:
        """(F, num_keys) value of every key on every sampled frame (what the keyframes evaluate to)."""
        out = np.zeros((len(self.frames), self.num_keys))
        for i, k in enumerate(self.assignment):
            if k >= 0:
                out[i, k] = 1.0
        return out


class KeyAssigner:
    """Feed the offsets of each sampled frame in order; decides reuse / new key / no key."""

    def __init__(self, tolerance: float = SAME_TOLERANCE):
        self.tolerance = tolerance
        self.schedule = BakeSchedule()
        self._prev: np.ndarray | None = None
        self._prev_key = -1

    def add(self, frame: int, offsets: np.ndarray | None) -> tuple[int, bool]:
        """Returns (key index or -1, True if that key is new and needs its data written)."""
        s = self.schedule
        if s.frames and frame <= s.frames[-1]:
            raise ValueError("frames must be fed in ascending order")
        if offsets is None or not np.any(offsets):
            key, new = -1, False
        elif (
            self._prev is not None
            and self._prev_key >= 0
            and self._prev.shape == offsets.shape
            and np.abs(offsets - self._prev).max() < self.tolerance
        ):
            key, new = self._prev_key, False
        else:
            key, new = s.num_keys, True
            s.num_keys += 1
        s.frames.append(int(frame))
        s.assignment.append(key)
        self._prev = None if offsets is None else np.asarray(offsets)
        self._prev_key = key
        return key, new

    @classmethod
    def from_offsets(cls, frames: Sequence[int], offsets: Sequence[np.ndarray | None]) -> BakeSchedule:
        a = cls()
        for f, o in zip(frames, offsets):
            a.add(f, o)
        return a.schedule
