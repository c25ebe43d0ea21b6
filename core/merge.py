"""One rule for merging new feature points into a photo's existing ones (FORMATS.md ``sources``).

Every point has a source: ``"clicked"`` (an artist placed or accepted it; the default for a
point ``sources`` does not list), ``"detected"`` (a landmark detector), ``"projected"`` or
``"mirrored"`` (proposals). A new point replaces an existing point of the same name only when
its source ranks at least as high (``RANK``): a click replaces anything, a detection replaces
an earlier detection or a proposal but never a click, a proposal replaces only a proposal.
``detect --append``, ``import-points --append`` and the add-on's detector import all merge
through ``merge_points``.

>>> merge_points({"a": [1, 1], "b": [2, 2]}, {"b": "detected"},
...              {"a": [9, 9], "b": [8, 8], "c": [7, 7]}, "detected")["points"]
{'a': [1, 1], 'b': [8, 8], 'c': [7, 7]}
"""

__all__ = ["SOURCES", "RANK", "DEFAULT_SOURCE", "replaces", "merge_points", "merge_entry"]

#: The point sources of FORMATS.md, and how strongly each holds its place.
RANK = {"clicked": 2, "detected": 1, "projected": 0, "mirrored": 0}
SOURCES = tuple(RANK)
DEFAULT_SOURCE = "clicked"


def replaces(new_source, old_source):
    """Whether a point from ``new_source`` may replace one from ``old_source``
    (None = not listed = ``"clicked"``)."""
    return RANK[new_source or DEFAULT_SOURCE] >= RANK[old_source or DEFAULT_SOURCE]


def merge_points(points, sources, new_points, new_source, confidence=None, new_confidence=None):
    """Merge ``new_points`` (all from ``new_source``) into a photo's ``points``.

    ``points``: name -> [x, y]; ``sources``: name -> source for the points not clicked (None or
    {} when all are clicked); ``confidence``: name -> score (or None); ``new_confidence``: the
    new points' scores (or None: they have none). Nothing is modified in place.

    Returns a dict: ``points``, ``sources`` (only the non-clicked ones listed, as FORMATS.md
    writes them), ``confidence``, ``added``, ``replaced`` and ``kept`` (names: new points
    added, existing points replaced, existing points the rule kept against a new one).
    """
    if new_source not in RANK:
        raise ValueError(f"unknown point source {new_source!r}: expected one of {SOURCES}")
    points = dict(points)
    sources = dict(sources or {})
    confidence = dict(confidence or {})
    added, replaced, kept = [], [], []
    for name, xy in new_points.items():
        if name in points:
            if not replaces(new_source, sources.get(name)):
                kept.append(name)
                continue
            replaced.append(name)
        else:
            added.append(name)
        points[name] = xy
        sources[name] = new_source
        confidence.pop(name, None)
        if new_confidence is not None and name in new_confidence:
            confidence[name] = new_confidence[name]
    sources = {name: source for name, source in sources.items()
               if name in points and source != DEFAULT_SOURCE}
    confidence = {name: value for name, value in confidence.items() if name in points}
    return {"points": points, "sources": sources, "confidence": confidence,
            "added": added, "replaced": replaced, "kept": kept}


def merge_entry(entry, new_points, new_source, new_confidence=None):
    """``merge_points`` on a points.json photo entry (a dict, updated in place: ``points``,
    ``sources`` and ``confidence``, the latter two dropped when empty). Returns the merge's
    dict (``added``, ``replaced``, ``kept``)."""
    merged = merge_points(entry.get("points", {}), entry.get("sources"), new_points, new_source,
                          entry.get("confidence"), new_confidence)
    entry["points"] = merged["points"]
    for key in ("sources", "confidence"):
        if merged[key]:
            entry[key] = merged[key]
        else:
            entry.pop(key, None)
    return merged
