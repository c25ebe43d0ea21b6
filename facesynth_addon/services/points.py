"""Feature points, bindings and the feature list <-> the head's properties.

The functions take a ``settings`` with ``photos`` (the active set's), ``features``, ``bindings``
and ``active_feature``: ``services.state.workspace(context)`` (or ``scene.facesynth``, which
shows the active head the same way).

Points are kept in the FORMATS.md pixel convention (origin at the top-left corner of the photo
as displayed, x right, y down, continuous). Reading and validating points.json and
landmarks.json is the core's (``core.formats``); this module moves the validated values into
properties and back.
"""
import os
import pathlib

import numpy as np


# -- single values ---------------------------------------------------------------------------

def photo_focal_px(photo):
    """The photo's known focal length in pixels, or None (the fit estimates it).
    ``focal_px`` wins over ``focal_mm`` with ``sensor_width_mm`` (FORMATS.md)."""
    if photo.focal_px > 0:
        return float(photo.focal_px)
    if photo.focal_mm > 0 and photo.sensor_width_mm > 0 and photo.width > 0:
        return float(photo.focal_mm * photo.width / photo.sensor_width_mm)
    return None


def photo_principal_point(photo):
    if photo.use_principal_point:
        return np.array(photo.principal_point, dtype=np.float64)
    return np.array([photo.width / 2.0, photo.height / 2.0])


def photo_points(photo):
    """{feature name: (2,) pixel array} of one photo."""
    return {p.name: np.array(p.co, dtype=np.float64) for p in photo.points}


def set_point(photo, name, xy, source="clicked", confidence=None):
    """Place (or move) feature ``name`` on ``photo`` at pixel ``xy``; ``source`` says how it got
    there (FORMATS.md ``sources``: clicked, detected, projected, mirrored) and ``confidence`` is
    a detector's for it (FORMATS.md; -1 or None: none, as for every point placed otherwise)."""
    point = photo.points.get(name)
    if point is None:
        point = photo.points.add()
        point.name = name
    point.co = (float(xy[0]), float(xy[1]))
    point.error_px = -1.0
    point.source = source
    point.confidence = -1.0 if confidence is None else float(confidence)
    return point


#: Sources a fit uses; projected and mirrored points are proposals until accepted (FORMATS.md).
FIT_SOURCES = ("clicked", "detected")


def fit_points(photo):
    """{feature name: (2,) pixel array} of the points of ``photo`` a fit uses."""
    return {p.name: np.array(p.co, dtype=np.float64) for p in photo.points if p.source in FIT_SOURCES}


def fit_annotations(photo, names):
    """(sources, confidence) of ``names`` on ``photo`` for ``core.formats.PhotoPoints``: the
    detected points and their detector confidence, which the fit weighs them by (a clicked
    point, the default, counts fully)."""
    sources, confidence = {}, {}
    for p in photo.points:
        if p.name in names and p.source == "detected":
            sources[p.name] = "detected"
            if p.confidence >= 0:
                confidence[p.name] = float(p.confidence)
    return sources, confidence


def remove_point(photo, name):
    """Remove feature ``name`` from ``photo``; True if it was there."""
    index = photo.points.find(name)
    if index < 0:
        return False
    photo.points.remove(index)
    return True


def ensure_feature(settings, name, curve="", curve_order=0, initial=None):
    feature = settings.features.get(name)
    if feature is None:
        feature = settings.features.add()
        feature.name = name
        feature.curve = curve or ""
        feature.curve_order = int(curve_order or 0)
    if initial is not None:
        feature.initial = bool(initial)
    return feature


def set_features(settings, feature_dicts, replace=False):
    """Add the features of a features.json list (``core.formats.read_features`` dicts: name,
    description, side, curve, curve_order, initial) to the feature list, or update the ones of
    the same name: what the dicts give wins (a feature the file describes gets its description
    and side; keys a dict lacks leave the feature's value as it is). Names are free: a feature
    without a description simply has none.

    ``replace``: the list becomes the file's features in the file's order; features not in the
    file are dropped unless they are still in use (placed on a photo or bound to a vertex), which
    stay after the file's so that nothing the artist did is lost. Returns the names kept that way.
    """
    names = []
    for f in feature_dicts:
        feature = ensure_feature(settings, f["name"])
        names.append(feature.name)
        if "description" in f:
            feature.description = f["description"] or ""
        if "side" in f:
            feature.side = f["side"] or ""
        if "initial" in f:
            feature.initial = bool(f["initial"])
        if "curve" in f:
            feature.curve = f["curve"] or ""
            feature.curve_order = int(f.get("curve_order") or 0) if f["curve"] else 0
    kept = []
    if replace:
        in_file = set(names)
        used = {p.name for photo in getattr(settings, "all_photos", settings.photos) for p in photo.points} \
            | {b.name for b in settings.bindings}
        for i in reversed(range(len(settings.features))):
            name = settings.features[i].name
            if name not in in_file:
                if name in used:
                    kept.append(name)
                else:
                    settings.features.remove(i)
        for target, name in enumerate(names):  # the file's order first
            settings.features.move(settings.features.find(name), target)
        kept.reverse()
    if len(settings.features):
        settings.active_feature = min(settings.active_feature, len(settings.features) - 1)
    return kept


def bindings(settings):
    """{feature name: vertex index}."""
    return {b.name: int(b.vertex) for b in settings.bindings}


def set_bindings(settings, landmarks, replace=True):
    """Bind features to vertices of the head (``landmarks.json`` content)."""
    if replace:
        settings.bindings.clear()
    for name, vertex in landmarks.items():
        binding = settings.bindings.get(name)
        if binding is None:
            binding = settings.bindings.add()
            binding.name = name
        binding.vertex = int(vertex)
        ensure_feature(settings, name)


def bind(settings, name, vertex):
    set_bindings(settings, {name: vertex}, replace=False)


def unbind(settings, name):
    index = settings.bindings.find(name)
    if index >= 0:
        settings.bindings.remove(index)


def placed_names(settings):
    """Names placed (clicked or detected: proposals do not count) on at least one photo."""
    return {p.name for photo in settings.photos for p in photo.points if p.source in FIT_SOURCES}


def unplaced_features(settings, photo=None):
    """Feature names (in list order) not yet placed on ``photo`` (or on any photo); a proposal
    (projected, mirrored) is not placed until accepted."""
    placed = {p.name for p in photo.points if p.source in FIT_SOURCES} if photo is not None \
        else placed_names(settings)
    return [f.name for f in settings.features if f.name not in placed]


# -- points.json <-> properties ----------------------------------------------------------------

def _relative_image_path(photo, json_dir):
    import bpy

    if photo.image is not None and photo.image.filepath:
        absolute = bpy.path.abspath(photo.image.filepath, library=photo.image.library)
        try:
            return pathlib.Path(os.path.relpath(absolute, json_dir)).as_posix()
        except ValueError:  # another drive on Windows
            return pathlib.Path(absolute).as_posix()
    return photo.name


def points_json(settings, json_dir):
    """The points.json content (FORMATS.md) of the active set's photos and points (with each
    point's ``sources`` entry where it was not clicked)."""
    photos = []
    for photo in settings.photos:
        entry = {"image": _relative_image_path(photo, json_dir), "width": photo.width, "height": photo.height}
        if photo.focal_px > 0:
            entry["focal_px"] = float(photo.focal_px)
        elif photo.focal_mm > 0:
            entry["focal_mm"] = float(photo.focal_mm)
            entry["sensor_width_mm"] = float(photo.sensor_width_mm)
        if photo.use_principal_point:
            entry["principal_point"] = [float(v) for v in photo.principal_point]
        entry["points"] = {p.name: [float(p.co[0]), float(p.co[1])] for p in photo.points}
        sources = {p.name: p.source for p in photo.points if p.source != "clicked"}
        if sources:
            entry["sources"] = sources
        confidence = {p.name: float(p.confidence) for p in photo.points if p.confidence >= 0}
        if confidence:
            entry["confidence"] = confidence
        photos.append(entry)
    data = {"photos": photos}
    # The initial features placed on some photo: the fit's first stage has no use for the others,
    # and reading them back warned of each ("... is in no photo's points").
    placed = {name for entry in photos for name in entry["points"]}
    initial = [f.name for f in settings.features if f.initial and f.name in placed]
    if initial:
        data["initial"] = initial
    return data


def find_photo(settings, image_path):
    """The scene's photo whose file name matches ``image_path`` (a points.json ``image``)."""
    base = os.path.basename(str(image_path).replace("\\", "/"))
    for photo in settings.photos:
        if photo.name == base:
            return photo
        if photo.image is not None and os.path.basename(photo.image.filepath.replace("\\", "/")) == base:
            return photo
    return None
