"""Writing BVH text for tests (the add-on itself never writes BVH: Blender's exporter does)."""

from __future__ import annotations

import numpy as np

from atlas_addon.core.rotation import matrix_to_euler_xyz

_ORDERS = {"XYZ": "ZYX"}  # channels listed Z Y X mean R = Rz·Ry·Rx = Euler XYZ (x applied first)


def write_bvh(path, names, parents, offsets, local_rotations, root_positions, frame_time=1 / 30, end_sites=None,
              all_positions=None):  # fmt: skip
    """BVH with ``Zrotation Yrotation Xrotation`` channels (R = Rz·Ry·Rx), positions on the roots
    (and on every joint when ``all_positions`` (F, J, 3) local positions are given)."""
    names = list(names)
    parents = np.asarray(parents)
    F = local_rotations.shape[0]
    children = {i: [c for c in range(len(names)) if parents[c] == i] for i in range(len(names))}
    lines = ["HIERARCHY"]
    order = []

    def rec(j, depth):
        ind = "\t" * depth
        lines.append(f"{ind}{'ROOT' if parents[j] < 0 else 'JOINT'} {names[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {offsets[j][0]:.6f} {offsets[j][1]:.6f} {offsets[j][2]:.6f}")
        if parents[j] < 0 or all_positions is not None:
            lines.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
        else:
            lines.append(f"{ind}\tCHANNELS 3 Zrotation Yrotation Xrotation")
        order.append(j)
        for c in children[j]:
            rec(c, depth + 1)
        if not children[j]:
            e = end_sites[j] if end_sites is not None and end_sites[j] is not None else np.array([0.0, 0.05, 0.0])
            lines.extend(
                [f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}", f"{ind}\t}}"]
            )
        lines.append(f"{ind}}}")

    for r in [i for i in range(len(names)) if parents[i] < 0]:
        rec(r, 0)
    lines += ["MOTION", f"Frames: {F}", f"Frame Time: {frame_time:.6f}"]
    eul = np.degrees(matrix_to_euler_xyz(local_rotations))  # (F, J, 3) x, y, z
    for f in range(F):
        vals = []
        for j in order:
            if parents[j] < 0:
                vals += list(root_positions[f])
            elif all_positions is not None:
                vals += list(all_positions[f, j])
            vals += [eul[f, j, 2], eul[f, j, 1], eul[f, j, 0]]
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    text = "\n".join(lines) + "\n"
    with open(path, "w") as fh:
        fh.write(text)
    return text
