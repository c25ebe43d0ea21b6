"""``python -m core morph``: a new expression as a weighted blend of captured ones (``core.morph``).

    python -m core morph --neutral N.obj --texture N.png \\
        --expression smile.obj:smile.png=0.5 --expression jaw.obj:jaw.png:lower.json=0.8 --out DIR

Each ``--expression`` is ``MESH[:TEXTURE][:REGION]=WEIGHT``: the expression's OBJ (the neutral's
vertex count, faces and UVs), its texture in the neutral's UV layout (its ``coverage.png``
beside it, if any, is used: FORMATS.md "Bake outputs"), an optional region (per-vertex weights
in [0, 1]: a JSON list of V numbers or a ``.npy`` array of shape (V,)) and the weight. An empty
texture part (``E.obj::region.json=0.5``) or none (``E.obj=0.5``) uses the neutral's texture for
that expression, with a warning. A one-letter part followed by ``:/`` or ``:\\`` is a Windows
drive, not a separator.

Writes ``DIR/morph.obj`` (the neutral's topology and UVs), ``DIR/texture.png`` (8-bit sRGB)
and ``DIR/report.json`` (inputs, weights, extrapolation, clipped texels).
"""
import json
import pathlib
import re
import sys

NAME = "morph"
HELP = "blend expressions in geometry and texture with the same weights (writes morph.obj, texture.png, report.json)"



def _split_spec(spec):
    """Split on ``:``, except after a one-letter Windows drive (``C:\\faces\\smile.obj``)."""
    pieces = spec.split(":")
    parts = []
    for piece in pieces:
        if parts and re.fullmatch(r"[A-Za-z]", parts[-1]) and piece[:1] in ("\\", "/"):
            parts[-1] += ":" + piece
        else:
            parts.append(piece)
    return parts


def add_arguments(parser):
    parser.add_argument("--neutral", required=True, help="the neutral head's OBJ")
    parser.add_argument("--texture", required=True, help="the neutral's texture (its bake's texture.png)")
    parser.add_argument("--expression", action="append", required=True, metavar="MESH[:TEXTURE][:REGION]=WEIGHT",
                        help="an expression, its texture, an optional per-vertex region (.json list or .npy) "
                             "and its weight (repeatable; weights outside [0, 1] extrapolate)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--any-head", action="store_true",
                        help="do not refuse an expression whose shape looks like another person's head "
                             "(the vertex count, faces and UVs must still match)")


def parse_expression(text):
    """``MESH[:TEXTURE][:REGION]=WEIGHT`` -> (mesh, texture or None, region or None, weight)."""
    from ..errors import InputError

    spec, sep, weight_text = text.rpartition("=")
    if not sep or not spec:
        raise InputError(f"--expression {text!r}: expected MESH[:TEXTURE][:REGION]=WEIGHT")
    try:
        weight = float(weight_text)
    except ValueError:
        raise InputError(f"--expression {text!r}: the weight {weight_text!r} is not a number") from None
    if weight != weight or weight in (float("inf"), float("-inf")):
        raise InputError(f"--expression {text!r}: the weight must be finite")
    parts = _split_spec(spec)
    if len(parts) > 3 or not parts[0]:
        raise InputError(f"--expression {text!r}: expected MESH[:TEXTURE][:REGION]=WEIGHT")
    parts += [""] * (3 - len(parts))
    return parts[0], parts[1] or None, parts[2] or None, weight


def read_vertex_weights(path, n_vertices):
    """A region file: a JSON list of V finite numbers or a ``.npy`` array of shape (V,)."""
    import numpy as np

    from ..errors import InputError

    path = pathlib.Path(path)
    try:
        if path.suffix.lower() == ".npy":
            values = np.load(path, allow_pickle=False)
        else:
            values = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("region file not found", source=str(path)) from None
    except (OSError, ValueError) as error:
        raise InputError(f"cannot read the region weights ({error})", source=str(path)) from None
    try:
        values = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("expected a list of numbers, one per vertex", source=str(path)) from None
    if values.shape != (n_vertices,):
        raise InputError(f"expected {n_vertices} weights (one per vertex of the neutral), got shape "
                         f"{list(values.shape)}", source=str(path))
    if not np.all(np.isfinite(values)):
        raise InputError("region weights must be finite numbers", source=str(path))
    return values


def _coverage_beside(texture, shape):
    """The coverage map beside a texture (FORMATS.md "Bake outputs"), or None if there is none."""
    import numpy as np

    from ..errors import InputError

    path = pathlib.Path(texture).with_name("coverage.png")
    if not path.is_file():
        return None, None
    from PIL import Image

    # coverage.png holds the coverage as is (a [0, 1] map, not sRGB-encoded): read the raw values.
    try:
        with Image.open(path) as img:
            if img.mode in ("I;16", "I;16B", "I;16L", "I"):
                values = np.asarray(img, dtype=np.float64) / 65535.0
            else:
                values = np.asarray(img.convert("L"), dtype=np.float64) / 255.0
    except OSError as error:
        raise InputError(f"cannot read the coverage map ({error})", source=str(path)) from None
    if values.shape != shape:
        raise InputError(f"coverage map is {values.shape[1]}x{values.shape[0]}, its texture is "
                         f"{shape[1]}x{shape[0]}", source=str(path))
    return np.asarray(values, dtype=np.float32), str(path)


def expression_labels(paths):
    """Short names of the expressions' meshes for the notes: the file's stem, or, where stems
    repeat (``core expression`` writes every one as ``expression.obj``), its folder and stem.

    >>> expression_labels(["a/jaw.obj", "b/smile.obj"]), expression_labels(["jaw/expression.obj", "smile/expression.obj"])
    (['jaw', 'smile'], ['jaw/expression', 'smile/expression'])
    """
    paths = [pathlib.Path(p) for p in paths]
    stems = [p.stem for p in paths]
    return [stem if stems.count(stem) == 1 else f"{p.parent.name}/{stem}" for p, stem in zip(paths, stems)]


def run(args):
    import numpy as np

    from ..errors import InputError
    from ..imageio import encode_png, read_photo
    from ..morph import blend_texture, blend_vertices, check_same_head, extrapolation, texel_region_weights
    from ..obj import obj_text, read_obj
    from ..outputs import StagedOutputs

    specs = [parse_expression(text) for text in args.expression]
    neutral = read_obj(args.neutral)
    if not pathlib.Path(args.texture).is_file():
        raise InputError("the neutral's texture file not found", source=args.texture)
    neutral_texture = read_photo(args.texture)
    shape = neutral_texture.shape[:2]
    notes = []
    meshes, textures, coverages, vertex_regions, inputs = [], [], [], [], []
    for mesh_path, texture_path, region_path, weight in specs:
        mesh = read_obj(mesh_path)
        check_same_head(neutral, mesh, mesh_path, any_head=args.any_head,
                        override="; --any-head blends it all the same")
        entry = {"mesh": str(mesh_path), "weight": weight, "texture": None, "coverage": None, "region": None}
        texture, coverage = neutral_texture, None
        if texture_path is None:
            notes.append(f"warning: {mesh_path}: no texture given, the neutral's texture is used")
        elif not pathlib.Path(texture_path).is_file():
            # a typo must not quietly give the neutral's colour: leave the texture out for that
            raise InputError(f"texture file not found (to use the neutral's texture, give none: {mesh_path}::=W "
                             f"or {mesh_path}=W)", source=texture_path)
        else:
            texture = read_photo(texture_path)
            if texture.shape[:2] != shape:
                raise InputError(f"texture is {texture.shape[1]}x{texture.shape[0]}, the neutral's is "
                                 f"{shape[1]}x{shape[0]} (another UV layout or bake size)", source=texture_path)
            coverage, coverage_path = _coverage_beside(texture_path, shape)
            entry["texture"], entry["coverage"] = str(texture_path), coverage_path
        region = None
        if region_path is not None:
            region = read_vertex_weights(region_path, neutral.n_vertices)
            entry["region"] = str(region_path)
        meshes.append(mesh.vertices)
        textures.append(texture)
        coverages.append(coverage)
        vertex_regions.append(region)
        inputs.append(entry)

    weights = [s[3] for s in specs]
    vertices = blend_vertices(neutral.vertices, meshes, weights, vertex_regions)
    if any(r is not None for r in vertex_regions) and not neutral.has_full_uvs:
        raise InputError("a region needs the neutral's UVs to reach the texture; the mesh has none", args.neutral)
    texel_regions = [None if r is None else texel_region_weights(neutral, r, *shape) for r in vertex_regions]
    blended = blend_texture(neutral_texture, textures, weights, coverages, texel_regions)
    clipped = float(np.mean(np.any((blended < 0.0) | (blended > 1.0), axis=2)))

    names = expression_labels([s[0] for s in specs])
    extra = extrapolation(weights, names, vertex_regions)
    report = {
        "neutral": {"mesh": str(args.neutral), "texture": str(args.texture)},
        "expressions": inputs,
        "weights": weights,
        "extrapolation": extra,
        "texture": {"space": "linear RGB, written as 8-bit sRGB",
                    "coverage_fallback": "E_i' = N + c_i (E_i - N), c_i the expression's coverage",
                    "clipped_texels": clipped},
        "warnings": [n[len("warning: "):] for n in notes],
    }
    out = pathlib.Path(args.out)
    header = (f"morphed by FaceSynth (python -m core morph) from {args.neutral}\n"
              + "\n".join(f"{w:+g} x ({m} - neutral)" for m, w in zip((s[0] for s in specs), weights)))
    with StagedOutputs() as staged:
        staged.write_text(out / "morph.obj", obj_text(neutral, vertices, header=header))
        staged.write_bytes(out / "texture.png", encode_png(blended, srgb=True))
        staged.write_json(out / "report.json", report)
    for note in notes:
        print(note, file=sys.stderr)
    if extra["extrapolates"]:
        print(f"note: extrapolating (weights sum {extra['sum']:g}"
              + (f"; outside [0, 1]: {', '.join(extra['outside_0_1'])}" if extra["outside_0_1"] else "") + ")",
              file=sys.stderr)
    print(f"morph: {len(specs)} expression(s) -> {out / 'morph.obj'}, {out / 'texture.png'}", file=sys.stderr)
    return 0
