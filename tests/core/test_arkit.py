"""The ARKit 52 blendshape names and the mapping of captured expression names onto them."""
import json
import re

import pytest

from core.arkit import ARKIT52, arkit_name, arkit_names_for, read_mapping
from core.errors import InputError

# ARKit's string values (the raw values of ARFaceAnchor.BlendShapeLocation, as an iPhone reports
# them), typed in here from the public list (Apple's documentation, Topics): the other spelling,
# written independently of core.arkit's table.
RAW_VALUES = """
eyeBlink_L eyeLookDown_L eyeLookIn_L eyeLookOut_L eyeLookUp_L eyeSquint_L eyeWide_L
eyeBlink_R eyeLookDown_R eyeLookIn_R eyeLookOut_R eyeLookUp_R eyeSquint_R eyeWide_R
jawForward jawLeft jawRight jawOpen mouthClose mouthFunnel mouthPucker mouthLeft mouthRight
mouthSmile_L mouthSmile_R mouthFrown_L mouthFrown_R mouthDimple_L mouthDimple_R mouthStretch_L
mouthStretch_R mouthRollLower mouthRollUpper mouthShrugLower mouthShrugUpper mouthPress_L mouthPress_R
mouthLowerDown_L mouthLowerDown_R mouthUpperUp_L mouthUpperUp_R
browDown_L browDown_R browInnerUp browOuterUp_L browOuterUp_R cheekPuff cheekSquint_L cheekSquint_R
noseSneer_L noseSneer_R tongueOut
""".split()


def test_52_unique_names_in_both_spellings():
    assert len(ARKIT52) == 52 and len(set(ARKIT52)) == 52
    assert len(RAW_VALUES) == 52
    converted = [arkit_name(n, "suffix") for n in ARKIT52]
    assert converted == RAW_VALUES
    # camel spelling: the raw value with _L/_R written out as Left/Right
    assert [arkit_name(n, "camel") for n in RAW_VALUES] == [re.sub(r"_L$", "Left", re.sub(r"_R$", "Right", n))
                                                            for n in RAW_VALUES]
    assert all(arkit_name(n, "camel") == n for n in ARKIT52)


@pytest.mark.shared_data
def test_the_ict_facekit_names_are_arkits_but_three(shared_data):
    """The ICT FaceKit's 53 expressions are ARKit's, spelt _L/_R, except that it splits
    browInnerUp and cheekPuff into left and right and has no tongue."""
    names = json.loads((shared_data("ict_facekit") / "vertex_indices.json").read_text())["expressions"]
    assert len(names) == 53
    split = {"browInnerUp_L", "browInnerUp_R", "cheekPuff_L", "cheekPuff_R"}
    assert [n for n in names if n not in split and n not in RAW_VALUES] == []
    assert sorted(set(RAW_VALUES) - set(names)) == ["browInnerUp", "cheekPuff", "tongueOut"]
    assert {arkit_name(n, "camel") for n in names if n not in split} == set(ARKIT52) - {"browInnerUp", "cheekPuff",
                                                                                         "tongueOut"}


@pytest.mark.parametrize("captured, camel, suffix", [
    ("smile_L", "mouthSmileLeft", "mouthSmile_L"),
    ("smile_R", "mouthSmileRight", "mouthSmile_R"),
    ("Smile.L", "mouthSmileLeft", "mouthSmile_L"),
    ("smile left", "mouthSmileLeft", "mouthSmile_L"),
    ("jaw drop", "jawOpen", "jawOpen"),
    ("brow_raise", "browInnerUp", "browInnerUp"),
    ("blink_R", "eyeBlinkRight", "eyeBlink_R"),
    ("mouthSmile_L", "mouthSmileLeft", "mouthSmile_L"),
    ("jawLeft", "jawLeft", "jawLeft"),       # a direction, not a side
])
def test_captured_names_map_to_arkit(captured, camel, suffix):
    assert arkit_name(captured, "camel") == camel
    assert arkit_name(captured, "suffix") == suffix


def test_names_that_are_not_one_arkit_shape():
    assert arkit_name("smile") is None                       # two shapes: split it first
    assert arkit_names_for("smile") == ["mouthSmileLeft", "mouthSmileRight"]
    assert arkit_name("brow_raise_L") is None                # ARKit's browInnerUp moves both brows
    assert arkit_name("jaw_drop_L") is None
    assert arkit_name("surprise") is None and arkit_names_for("surprise") == []


def test_a_user_mapping(tmp_path):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"mapping": {"grin": "mouthSmile", "ooh": "mouthFunnel", "Wink": "eyeBlink_L"}}))
    mine = read_mapping(path)
    assert arkit_name("grin_R", "suffix", mine) == "mouthSmile_R"
    assert arkit_name("OOH", mapping=mine) == "mouthFunnel"
    assert arkit_name("wink", mapping=mine) == "eyeBlinkLeft"
    assert arkit_name("smile_L", mapping=mine) is None         # not in this mapping
    path.write_text(json.dumps({"mapping": {"grin": "mouthGrin"}}))
    with pytest.raises(InputError, match=r"mine.json: mapping.grin: 'mouthGrin' is neither"):
        read_mapping(path)
    with pytest.raises(ValueError):
        arkit_name("jawOpen", "snake")
