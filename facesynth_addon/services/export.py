"""Export a head with its expressions as morph targets: glTF 2.0 and FBX through Blender's own
exporters (``bpy.ops.export_scene.gltf`` with ``export_morph``, ``bpy.ops.export_scene.fbx``).

Each shape key but the Basis becomes a morph target (glTF) or blend shape (FBX) of the same
name, or, on request, of its ARKit 52 name (``core.arkit``: ``smile_L`` -> ``mouthSmileLeft``
or ``mouthSmile_L``); keys that are no ARKit shape keep their names. The renaming is done on
the head for the export and undone right after, so the scene is left as it was.

Neither format can carry FaceSynth's texture blend (the colour of an expression blended with
the same weight as its shape, Pighin et al. 1998 section 6): the export carries the neutral's
texture in the head's material, and each expression's texture is written beside the exported
file as ``<file stem>_<target name>.png``, listed in ``<file name>.expressions.json`` (one per
exported file: a .glb and an .fbx of one stem may name their targets differently) with the
rule to blend them (linear RGB, N + sum_i w_i r_i (E_i - N)), for an engine to do it in a shader.
An expression confined to a region (``services.expression_regions.confine``) or split into
left and right keys (``record_split``: a split key takes its parent's texture) also gets its
region r_i, per texel in the texture's UV layout, as ``<file stem>_<target name>_region.png``
(grey, the weight itself, not sRGB); without one, r_i = 1. The confinement is in the exported
shapes too: glTF has no per-target vertex group, so each confined key's offsets are multiplied
by its group's weights in the exported copy (Blender's FBX exporter does the same on its own).

FaceSynth's own keys are not expressions and are never exported as morph targets: the generic
head kept once the Basis is the person's neutral ("FaceSynth Generic"), the fit's key before
any expression ("FaceSynth Fit") and the refinement to the photos ("FaceSynth Refined";
``services.head.OWN_KEYS``). Blender's exporters write every key, so a head that has them is
exported through a temporary copy without them (``_export_copy``), their shape at its current
value folded into the exported mesh (``_fold_in``: the refinement stays in the neutral), under
the head's own object and mesh names; the head is left untouched.

Which image is an expression's texture is the caller's to say (``textures``: expression name ->
``bpy.types.Image``); by default ``expression_textures`` finds it: each captured expression's
photo set's baked texture (the head's state, ``services.state``), else the object's
``facesynth_expression_textures`` custom property (expression name -> image name), which
scripts and heads from elsewhere use.
"""
import contextlib
import json
import os
import pathlib

import bpy

from . import state as state_service
from .animation import NOT_EXPRESSIONS
from .expression_regions import group_weights, parent_textures, split_parents

TEXTURES_PROPERTY = "facesynth_expression_textures"
FORMATS = ("GLTF", "FBX")


class ExportError(ValueError):
    pass


def _state_textures(obj):
    """Expression name -> baked texture of each expression photo set of the head whose fitted
    object (or the head itself) is ``obj``, for the sets that have a key on ``obj``."""
    keys = obj.data.shape_keys if obj.type == "MESH" else None
    if keys is None:
        return {}
    found = {}
    for head_state in state_service.all_states():
        head = state_service.owner(head_state)
        target = head_state.fitted_object or head
        if target is None or target != obj:
            continue
        for photo_set in head_state.photo_sets:
            if photo_set.kind == "EXPRESSION" and photo_set.texture is not None and photo_set.name in keys.key_blocks:
                found[photo_set.name] = photo_set.texture
    return found


def expression_textures(obj):
    """Expression name -> image: the head's photo sets' baked textures (``_state_textures``),
    then, for the names they do not cover, the object's ``facesynth_expression_textures``
    property (expression name -> image name); images that do not exist are left out."""
    if obj is None:
        return {}
    found = {}
    for name, image_name in dict(obj.get(TEXTURES_PROPERTY) or {}).items():
        image = bpy.data.images.get(str(image_name))
        if image is not None:
            found[str(name)] = image
    found.update(_state_textures(obj))
    return found


def exported_keys(obj):
    """The key blocks that become morph targets: all but the Basis and FaceSynth's own keys."""
    key = obj.data.shape_keys
    if key is None:
        return []
    return [b for b in key.key_blocks if b != key.reference_key and b.name not in NOT_EXPRESSIONS]


def _fold_in(obj, names):
    """Remove the keys ``names`` from ``obj`` (a temporary copy), their shape at its current value
    moved into every other key: Blender shows Basis + sum_k v_k (k - relative_k), so adding
    v (key - relative) to each remaining block keeps every expression's offset and makes the new
    Basis what the viewport showed with the expressions at 0 (the "FaceSynth Refined" displacement
    at 1 stays in the exported neutral; "FaceSynth Generic" at 0 changes nothing)."""
    from .. import bridge

    blocks = obj.data.shape_keys.key_blocks
    shift = None  # the folded keys' displacement (V, 3); None while every one of them is off
    for name in names:
        block = blocks[name]
        if not block.mute and block.value != 0.0:
            moved = block.value * (bridge.shape_key_coordinates(block)
                                   - bridge.shape_key_coordinates(block.relative_key))
            shift = moved if shift is None else shift + moved
    for name in names:
        obj.shape_key_remove(blocks[name])
    keys = obj.data.shape_keys
    if keys is None or shift is None:
        return
    for block in keys.key_blocks:
        bridge.set_shape_key_coordinates(block, bridge.shape_key_coordinates(block) + shift)
    bridge.set_mesh_vertices(obj.data, bridge.shape_key_coordinates(keys.reference_key))


def _confine_in(obj, confinements):
    """Multiply each confined key's offsets by its group's weights (``confinements``: key name ->
    (N,) weights) and clear its vertex group: the shape Blender shows, in the key itself."""
    from .. import bridge

    blocks = obj.data.shape_keys.key_blocks
    for name, weights in confinements.items():
        block = blocks[name]
        relative = bridge.shape_key_coordinates(block.relative_key)
        offsets = bridge.shape_key_coordinates(block) - relative
        bridge.set_shape_key_coordinates(block, relative + weights[:, None] * offsets)
        block.vertex_group = ""


def _regions(context, obj, names):
    """(regions, confinements) of the keys ``names``: key name -> (N,) colour region (its
    confinement group's weights, its side's share for a split key, their product for both), and
    key name -> its confinement group's weights (what the exported shape needs)."""
    blocks = obj.data.shape_keys.key_blocks
    confinements = {n: group_weights(context, obj, blocks[n].vertex_group) for n in names
                    if blocks[n].vertex_group and blocks[n].vertex_group in obj.vertex_groups}
    splits = split_parents(obj)
    sides = {n: group_weights(context, obj, splits[n][1]) for n in names
             if n in splits and splits[n][1] in obj.vertex_groups}
    regions = {n: sides[n] * confinements[n] if n in sides and n in confinements else
               sides[n] if n in sides else confinements[n] for n in set(sides) | set(confinements)}
    return regions, confinements


@contextlib.contextmanager
def _export_copy(context, obj, names, confinements):
    """``obj`` itself, or while it has one of the keys ``names`` or a confined key, a temporary
    copy without those keys (``_fold_in``) and with the confinements in the shapes
    (``_confine_in``) that carries the object's and the mesh's names (the exporters name nodes
    and meshes after them); the copy is removed and the names given back afterwards."""
    keys = obj.data.shape_keys
    present = [n for n in names if keys is not None and n in keys.key_blocks]
    if not present and not confinements:
        yield obj
        return
    mesh = obj.data.copy()
    copy = obj.copy()
    copy.data = mesh
    for collection in obj.users_collection:
        collection.objects.link(copy)
    if confinements:
        _confine_in(copy, confinements)
    if present:
        _fold_in(copy, present)
    names_back = (obj.name, obj.data.name)
    obj.name, obj.data.name = "\x01facesynth-export-object", "\x01facesynth-export-mesh"
    copy.name, mesh.name = names_back
    try:
        yield copy
    finally:
        bpy.data.objects.remove(copy)
        bpy.data.meshes.remove(mesh)
        obj.name, obj.data.name = names_back


def arkit_renames(obj, style, mapping=None):
    """{key name: ARKit name} for the expression keys that are one ARKit shape, in ``style``.

    Raises ExportError when two keys would get the same name, or a key's ARKit name is already
    another (unrenamed) key's name.
    """
    from ...core.arkit import arkit_name

    key = obj.data.shape_keys
    if key is None:
        return {}
    names = [b.name for b in key.key_blocks if b != key.reference_key]
    renames = {}
    for name in names:
        new = arkit_name(name, style, mapping)
        if new is not None and new != name:
            renames[name] = new
    targets = {}
    for old, new in renames.items():
        if new in targets:
            raise ExportError(f"shape keys {targets[new]!r} and {old!r} would both be exported as {new!r}")
        targets[new] = old
    kept = set(names) - set(renames) | {key.reference_key.name}
    clash = sorted(set(targets) & kept)
    if clash:
        raise ExportError(f"the ARKit name {clash[0]!r} of shape key {targets[clash[0]]!r} is already another key's")
    return renames


def _rename(key, renames):
    """Rename key blocks (through temporary names, so that swaps cannot collide)."""
    blocks = [(key.key_blocks[old], new) for old, new in renames.items()]
    for i, (block, _) in enumerate(blocks):
        block.name = f"\x01facesynth-export-{i}"
    for block, new in blocks:
        block.name = new


def _select_only(context, obj):
    state = ([o for o in context.view_layer.objects if o.select_get()], context.view_layer.objects.active)
    for o in state[0]:
        o.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    return state


def _restore_selection(context, obj, state):
    selected, active = state
    obj.select_set(False)
    for o in selected:
        if o.name in context.view_layer.objects:
            o.select_set(True)
    context.view_layer.objects.active = active


def _run_exporter(fmt, filepath):
    path = str(filepath)
    if fmt == "GLTF":
        kind = "GLB" if path.lower().endswith(".glb") else "GLTF_SEPARATE"
        return bpy.ops.export_scene.gltf(filepath=path, export_format=kind, use_selection=True, export_morph=True,
                                         export_apply=False, export_yup=True)
    return bpy.ops.export_scene.fbx(filepath=path, use_selection=True, object_types={"MESH"},
                                    use_mesh_modifiers=False, add_leaf_bones=False)


def export_path(filepath, fmt):
    """``filepath`` with the format's extension when it has none of its own: what the exporters
    write (glTF's writes ``NAME.gltf`` and ``NAME.bin`` for a bare ``NAME``), so that the report
    and the manifest name the file that is there. glTF without one becomes ``.glb``."""
    filepath = pathlib.Path(filepath)
    suffixes = (".glb", ".gltf") if fmt == "GLTF" else (".fbx",)
    if filepath.suffix.lower() in suffixes:
        return filepath
    return filepath.with_name(filepath.name + suffixes[0])


def _write_region(weights, tri_vertices, tri_uvs, size, path):
    """The per-vertex ``weights`` as a grey PNG of ``size`` (W, H) in the UV layout, the weight
    itself in each texel (Non-Color), through a temporary Blender image."""
    import numpy as np

    from ...core.morph import region_map

    width, height = int(size[0]), int(size[1])
    grid = region_map(tri_vertices, tri_uvs, weights, height, width)
    image = bpy.data.images.new("\x01facesynth-export-region", width=width, height=height, alpha=False)
    try:
        image.colorspace_settings.name = "Non-Color"
        rgba = np.ones((height, width, 4), dtype=np.float32)
        rgba[..., :3] = grid[::-1, :, None]            # Blender's rows run bottom-up
        image.pixels.foreach_set(rgba.reshape(-1))
        image.filepath_raw = str(path)
        image.file_format = "PNG"
        image.save()
    finally:
        bpy.data.images.remove(image)


def export_head(context, obj, filepath, fmt="GLTF", textures=None, arkit_style=None, mapping=None):
    """Export ``obj`` (a mesh, its shape keys as morph targets) to ``filepath``.

    Parameters
    ----------
    fmt : "GLTF" (``.glb`` binary or ``.gltf`` with separate files) or "FBX"
    textures : dict, optional
        Expression (shape key) name -> ``bpy.types.Image``, written beside the file
        (default: ``expression_textures(obj)``).
    arkit_style : None, "camel" or "suffix"
        Export the keys that are ARKit shapes under their ARKit names.
    mapping : dict, optional
        ``core.arkit.read_mapping``'s table (default: the bundled one).

    Returns
    -------
    dict
        ``file`` (with the format's extension, ``export_path``), ``targets`` (exported name per
        key name), ``textures`` (target name -> file written), ``regions`` (target name -> region
        file written), ``manifest`` (the JSON beside it, or None without textures), ``missing``
        (keys exported without a texture) and ``kept_names`` (with ``arkit_style``: the keys
        that are no ARKit shape, exported under their own names).
    """
    if fmt not in FORMATS:
        raise ExportError(f"format must be one of {FORMATS}, got {fmt!r}")
    if obj is None or obj.type != "MESH":
        raise ExportError("the head to export must be a mesh object")
    key = obj.data.shape_keys
    if key is None or not exported_keys(obj):
        raise ExportError(f"{obj.name} has no expression keys to export as morph targets")
    filepath = pathlib.Path(bpy.path.abspath(str(filepath)))
    if filepath.name and not filepath.is_dir():
        filepath = export_path(filepath, fmt)
    if filepath.is_dir() or not filepath.name:
        raise ExportError(f"{filepath}: not a file name")
    try:
        filepath.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:  # a file where the folder should be, no permission
        raise ExportError(f"{filepath.parent}: cannot make the folder ({error.strerror or error})") from None
    renames = arkit_renames(obj, arkit_style, mapping) if arkit_style else {}
    names = [b.name for b in exported_keys(obj)]
    if textures is None:
        textures = expression_textures(obj)
        for name, (parent, _) in parent_textures(obj, names, textures).items():
            textures[name] = textures[parent]
    else:
        textures = dict(textures)
    unknown = sorted(set(textures) - {b.name for b in key.key_blocks})
    if unknown:
        raise ExportError(f"textures given for {', '.join(map(repr, unknown))}: {obj.name} has no such shape key")
    targets = {name: renames.get(name, name) for name in names}
    regions, confinements = _regions(context, obj, names)

    with _export_copy(context, obj, NOT_EXPRESSIONS, confinements) as exported:
        state = _select_only(context, exported)
        try:
            key = exported.data.shape_keys
            _rename(key, renames)
            try:
                result = _run_exporter(fmt, filepath)
            except RuntimeError as error:  # the exporter's own failure, as one line
                lines = [line for line in str(error).splitlines() if line.strip()]
                raise ExportError(f"{filepath}: Blender's {fmt} exporter failed ({lines[-1] if lines else error})") \
                    from None
            finally:
                _rename(key, {new: old for old, new in renames.items()})
        finally:
            _restore_selection(context, exported, state)
    if "FINISHED" not in result:
        raise ExportError(f"{filepath}: Blender's {fmt} exporter did not finish ({', '.join(result)})")

    from .. import bridge

    written, region_files = {}, {}
    uv_triangles = None
    for name, image in textures.items():
        if name not in targets:
            continue
        target = targets[name]
        out = filepath.with_name(f"{filepath.stem}_{bpy.path.clean_name(target)}.png")
        try:
            image.save(filepath=str(out), save_copy=True)
            if name in regions:
                if uv_triangles is None:
                    uv_triangles = bridge.mesh_uv_triangles(obj.data)
                if uv_triangles[1] is not None:
                    region = filepath.with_name(f"{filepath.stem}_{bpy.path.clean_name(target)}_region.png")
                    _write_region(regions[name], *uv_triangles, image.size, region)
                    region_files[target] = region.name
        except RuntimeError as error:
            raise ExportError(f"{out}: cannot write the texture of {name!r} from image {image.name!r} "
                              f"({str(error).strip()})") from None
        written[target] = out.name
    manifest = None
    if written:
        manifest = filepath.with_name(f"{filepath.name}.expressions.json")
        data = {
            "file": filepath.name,
            "blend": "per texel, in linear RGB: N + sum_i w_i r_i (E_i - N), w_i the morph target's weight, "
                     "N the neutral's texture (the material's), E_i the expression's, r_i its region (the "
                     "region file's grey value, not sRGB; 1 where there is none) (Pighin et al. 1998, section 6)",
            "expressions": {target: {"shape_key": name, "texture": written.get(target),
                                     "region": region_files.get(target)}
                            for name, target in targets.items()},
        }
        tmp = manifest.with_name(f".{manifest.name}.tmp")
        try:
            tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
            os.replace(tmp, manifest)
        except OSError as error:
            raise ExportError(f"{manifest}: cannot write ({error.strerror or error})") from None
    # expressions without a texture: the file's (neutral) texture stands for them; say which
    missing = [name for name, target in targets.items() if target not in written]
    kept = [name for name in names if name not in renames] if arkit_style else []
    return {"file": str(filepath), "targets": targets, "textures": written, "regions": region_files,
            "manifest": str(manifest) if manifest else None, "missing": missing, "kept_names": kept}
