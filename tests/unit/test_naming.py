"""Naming rules (bpy-free): tokens, sides, body regions, expression groups."""

import numpy as np
import pytest

from atlas_addon.core import naming

# 77-joint default-body names (default_model_recipe.md §5), to check the classification rules
DEFAULT_NAMES = (
    [
        "root",
        "pelvis",
        "spine_01",
        "spine_02",
        "spine_03",
        "spine_04",
        "neck_01",
        "neck_02",
        "neck_03",
        "head",
        "jaw",
        "eye_l",
        "eye_r",
    ]
    + [
        f"{n}_{s}"
        for s in "lr"
        for n in [
            "clavicle",
            "scapula",
            "shoulder",
            "upperarm_twist",
            "elbow",
            "forearm_twist",
            "wrist",
            "thumb1",
            "thumb2",
            "thumb3",
            "index_meta",
            "index1",
            "index2",
            "index3",
            "middle_meta",
            "middle1",
            "middle2",
            "middle3",
            "ring_meta",
            "ring1",
            "ring2",
            "ring3",
            "pinky_meta",
            "pinky1",
            "pinky2",
            "pinky3",
        ]
    ]
    + [f"{n}_{s}" for s in "lr" for n in ["hip", "thigh_twist", "knee", "talocrural", "subtalar", "ball"]]
)


def test_collections_of_the_default_body_names():
    parents = np.zeros(len(DEFAULT_NAMES), dtype=int)
    parents[0] = -1
    regions = naming.joint_collections(DEFAULT_NAMES, parents)
    got = dict(zip(DEFAULT_NAMES, regions))
    for n in ["root", "pelvis", "spine_03", "neck_02", "head"]:
        assert got[n] == "torso", n
    for n in ["jaw", "eye_l", "eye_r"]:
        assert got[n] == "face", n
    for n in ["clavicle_l", "scapula_r", "shoulder_l", "upperarm_twist_r", "elbow_l", "forearm_twist_l", "wrist_r"]:
        assert got[n] == "arms", n
    for n in ["thumb1_l", "index_meta_r", "middle2_l", "ring3_r", "pinky_meta_l"]:
        assert got[n] == "hands", n
    for n in ["hip_l", "thigh_twist_r", "knee_l", "talocrural_r", "subtalar_l", "ball_r"]:
        assert got[n] == "legs", n
    assert sum(r == "hands" for r in regions) == 38


def test_unknown_names_inherit_parent_region():
    names = ["a", "b", "wrist_l", "c", "d"]
    parents = np.array([-1, 0, 1, 2, 3])
    assert naming.joint_collections(names, parents) == ["torso", "torso", "arms", "arms", "arms"]


@pytest.mark.parametrize(
    "name,side",
    [
        ("wrist_l", "L"),
        ("hip_r", "R"),
        ("l_uparm", "L"),
        ("Hand.R", "R"),
        ("spine_01", ""),
        ("browDownLeft", "L"),
        ("pelvis", ""),
    ],
)
def test_joint_side(name, side):
    assert naming.joint_side(name) == side


@pytest.mark.parametrize(
    "name,group",
    [
        ("browDownLeft", "brows"),
        ("browInnerUp", "brows"),
        ("eyeBlinkLeft", "eyes"),
        ("eyeLookInRight", "eyes"),
        ("eyeWideLeft", "eyes"),
        ("jawOpen", "jaw"),
        ("jawForward", "jaw"),
        ("mouthSmileLeft", "mouth"),
        ("mouthClose", "mouth"),
        ("cheekPuff", "cheeks/nose"),
        ("noseSneerLeft", "cheeks/nose"),
        ("tongueOut", "tongue"),
        ("smileLeft", "mouth"),
        ("something", "other"),
    ],
)
def test_expression_groups(name, group):
    assert naming.expression_group(name) == group
