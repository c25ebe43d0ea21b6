"""The 52 ARKit face blendshapes, and captured expression names mapped onto them.

Apple's ARKit describes a face by 52 blendshape coefficients, ``ARFaceAnchor.BlendShapeLocation``
(developer.apple.com/documentation/arkit/arfaceanchor/blendshapelocation, grouped there as left
eye, right eye, mouth and jaw, eyebrows cheeks and nose, tongue; the order of ``ARKIT52``).
Engines and face-tracking apps (Live Link Face, Unity, three.js avatars) drive shape keys by
these names. They come in two spellings:

- ``"camel"``: the Swift constants, ``eyeBlinkLeft``, ``mouthSmileRight``, ``jawOpen``;
- ``"suffix"``: the string values ARKit reports (the constants' raw values) and the spelling of
  the ICT FaceKit, ``eyeBlink_L``, ``mouthSmile_R``, ``jawOpen``.

Left and right are the face's own (ARKit: "eyeBlinkRight refers to the face's right eye"), as
FaceSynth's features' ``side`` is (FORMATS.md, "as the photographed person sees it"), so a
capture split into ``smile_L`` / ``smile_R`` maps to ``mouthSmileLeft`` / ``mouthSmileRight``.

A captured expression is named freely (``smile``, ``jaw drop``); ``core/data/arkit_mapping.json``
(user-editable, or any file of the same form) maps such names to ARKit names, e.g. ``"smile":
"mouthSmile"``: a sided target, reached by the captured name's side.

Examples
--------
>>> len(ARKIT52)
52
>>> arkit_name("mouthSmile_L", "camel"), arkit_name("eyeBlinkRight", "suffix")
('mouthSmileLeft', 'eyeBlink_R')
>>> arkit_name("smile_R"), arkit_name("Jaw Drop"), arkit_name("smile") is None
('mouthSmileRight', 'jawOpen', True)
"""
import json
import pathlib
import re

from .errors import InputError

__all__ = ["ARKIT52", "STYLES", "MAPPING_FILE", "arkit_name", "arkit_names_for", "read_mapping", "spell"]

ARKIT52 = (
    # left eye
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft",
    # right eye
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight",
    # mouth and jaw
    "jawForward", "jawLeft", "jawRight", "jawOpen", "mouthClose", "mouthFunnel", "mouthPucker",
    "mouthLeft", "mouthRight", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight", "mouthRollLower",
    "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft", "mouthPressRight",
    "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    # eyebrows, cheeks and nose
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff",
    "cheekSquintLeft", "cheekSquintRight", "noseSneerLeft", "noseSneerRight",
    # tongue
    "tongueOut",
)

STYLES = ("camel", "suffix")
MAPPING_FILE = pathlib.Path(__file__).resolve().parent / "data" / "arkit_mapping.json"

# jawLeft / mouthRight name a direction of motion, not a side of the face: never split.
_DIRECTIONS = {"jawLeft", "jawRight", "mouthLeft", "mouthRight"}
_SIDED = {}     # camel name -> (stem, "L" | "R")
for _name in ARKIT52:
    _m = re.fullmatch(r"(.+?)(Left|Right)", _name)
    if _m and _name not in _DIRECTIONS:
        _SIDED[_name] = (_m.group(1), _m.group(2)[0])
_BY_STEM = {(stem, side): name for name, (stem, side) in _SIDED.items()}
_SUFFIX = {name: (f"{_SIDED[name][0]}_{_SIDED[name][1]}" if name in _SIDED else name) for name in ARKIT52}
_LOOKUP = {}    # folded spelling -> camel name
for _name in ARKIT52:
    _LOOKUP[_name.lower()] = _name
    _LOOKUP[_SUFFIX[_name].lower()] = _name


def _fold(text):
    """Lower case, without spaces, dashes, dots or underscores: the key names are matched on."""
    return re.sub(r"[\s_\-.]+", "", text).lower()


def spell(name, style="camel"):
    """An ARKit name (camel) in ``style``: ``"camel"`` (``mouthSmileLeft``) or ``"suffix"``
    (``mouthSmile_L``)."""
    if style not in STYLES:
        raise ValueError(f"style must be one of {STYLES}, got {style!r}")
    return name if style == "camel" else _SUFFIX[name]


def _split_side(name):
    """(base, "L" | "R" | None) of a captured name: ``smile_L``, ``smile.R``, ``smileLeft``, ``smile left``."""
    m = re.fullmatch(r"(.+?)[\s_.\-]*(L|R|Left|Right|left|right)", name.strip())
    if m and (len(m.group(2)) > 1 or re.search(r"[\s_.\-]", name[len(m.group(1)):])):
        return m.group(1), m.group(2)[0].upper()
    return name.strip(), None


def read_mapping(path=None):
    """The mapping file (``{"mapping": {captured name: ARKit name or sided stem}}``), folded keys.

    Raises InputError naming the file for a bad file or a value that is no ARKit name or stem.
    """
    path = MAPPING_FILE if path is None else pathlib.Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("mapping file not found", source=str(path)) from None
    except (OSError, ValueError) as error:
        raise InputError(f"cannot read the ARKit mapping ({error})", source=str(path)) from None
    table = data.get("mapping") if isinstance(data, dict) else None
    if not isinstance(table, dict):
        raise InputError('expected {"mapping": {"captured name": "ARKit name", ...}}', source=str(path))
    stems = {stem for stem, _ in _BY_STEM}
    mapping = {}
    for key, value in table.items():
        if not isinstance(value, str) or (value not in ARKIT52 and value not in stems
                                          and value.lower() not in _LOOKUP):
            raise InputError(f"mapping.{key}: {value!r} is neither an ARKit name nor one without its "
                             "Left/Right", source=str(path))
        mapping[_fold(key)] = _LOOKUP.get(value.lower(), value)
    return mapping


def _resolve(name, mapping):
    """The ARKit camel names a captured name stands for (one; two for an unsided name of a
    sided shape; none when it is not one)."""
    folded = name.strip().lower()
    if folded in _LOOKUP:                       # already an ARKit name, either spelling
        return [_LOOKUP[folded]]
    base, side = _split_side(name)
    target = mapping.get(_fold(base))
    if target is None:
        target = mapping.get(_fold(name))
        side = None if target is not None else side
    if target is None:
        return []
    if target in ARKIT52:
        # A whole name: the captured name must not add a side it does not have.
        if side is None or (target in _SIDED and _SIDED[target][1] == side):
            return [target]
        return []
    if side is None:
        return [_BY_STEM[(target, s)] for s in ("L", "R")]
    found = _BY_STEM.get((target, "L" if side == "L" else "R"))
    return [found] if found else []


def arkit_name(name, style="camel", mapping=None):
    """The ARKit blendshape name of a captured expression, or None when it is not one.

    Parameters
    ----------
    name : str
        An ARKit name in either spelling (``mouthSmile_L``, ``mouthSmileLeft``) or a captured
        expression's name known to the mapping, with its side if it was split (``smile_L``).
    style : {"camel", "suffix"}
        ``mouthSmileLeft`` (Apple's Swift constants) or ``mouthSmile_L`` (ARKit's string values,
        the ICT FaceKit's spelling).
    mapping : dict, optional
        From ``read_mapping`` (default: ``core/data/arkit_mapping.json``).

    Returns
    -------
    str or None
        None also for an unsplit name of a sided shape (``smile`` is two ARKit shapes:
        ``arkit_names_for`` lists them) and for a side of an unsided one (``brow_raise_L``:
        ARKit's ``browInnerUp`` moves both brows).
    """
    names = _resolve(name, read_mapping() if mapping is None else mapping)
    return spell(names[0], style) if len(names) == 1 else None


def arkit_names_for(name, style="camel", mapping=None):
    """All ARKit names a captured expression stands for: ``smile`` -> the left and right smiles."""
    return [spell(n, style) for n in _resolve(name, read_mapping() if mapping is None else mapping)]
