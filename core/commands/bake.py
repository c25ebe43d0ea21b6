"""``python -m core bake``: extract the texture map of a fitted mesh from its photos.

By default (``--blend select``) each region of the texture comes from one photo, blended with
the others only in a narrow band at the seams, so photos that disagree by a few pixels give
no double edges (``core.labelling``); ``--blend mean`` is the weighted mean of all photos.
Colours are levelled to one photo, the most frontal or ``--reference PHOTO``, or to another
session's texture (``--reference-texture neutral/texture.png``: an expression session levelled
to the neutral's colour; its ``coverage.png`` beside it, or ``--reference-coverage``, says which
texels that bake saw). ``--levelling local`` adds a smooth gain field per photo on top of the
one gain per channel (``core.seam_levelling``).

Masks (``--masks DIR``): for the photo ``front.jpg`` of cameras.json the file
``DIR/front.png`` (same stem, PNG), the photo's size, grey or colour (taken as grey), or
with an alpha channel that is not opaque throughout (then the alpha): values >= 128 (of 255)
mark where the photo may be used, darker ones regions it must not give colour to (hair,
glasses, a hand). Photos without a mask file are used whole. A mask is read as stored (an EXIF orientation tag of its own is
ignored) and matches the photo as displayed (after the photo's EXIF orientation).

Pighin et al. 1998, section 4 (``core.texture``): every texel's colour is the weighted mean of
the photos that see it, weights = visibility x positional certainty x feathering. Photos are
read as sRGB (8-bit or 16-bit) and turned into linear light; blending is done in linear light
and ``texture.png`` is written back as 8-bit sRGB. ``coverage.png`` is the coverage mask
(grey, 1 = well seen, 0 = filled from the neighbours or outside the UV islands).

With ``--per-view``, also ``texture_<photo>.png`` (that photo's own texture, for
view-dependent texturing) and ``weight_<photo>.png`` (its weight map m^k, grey, linear).
Per-view outputs and masks are named by the photo's file stem, so with ``--per-view`` (or a
mask file for that stem) two photos of one stem, ``a/front.png`` and ``b/front.jpg``, are
refused rather than overwriting each other or sharing a mask.
UDIM: ``--tile 1002`` bakes another tile, ``--udim`` every tile the faces use
(``texture.1001.png``, ``texture.1002.png``, ...). ``--material NAME`` keeps the faces of that
``usemtl`` material only (repeatable); ``--faces FACES.json`` (a JSON list of 0-based face
indices) keeps those faces only. A mesh without UVs gets a cylindrical map around
``--up-axis`` and the mesh is written beside the texture with those UVs (``textured.obj``).
"""
import os
import pathlib
import sys
import time
import warnings

NAME = "bake"
#: bake's and refine's words for a mesh no photo sees ({}: what of it, e.g. " (its chosen faces)", or nothing)
NOTHING_SEEN = "no photo sees the mesh{}: is it the mesh these cameras were fitted to (same units, same up axis)?"
#: bake's and refine's words for masks that leave nothing ({what}: "texel", "vertex that two photos see")
MASKS_LEAVE_NOTHING = "the masks leave no {what} of the mesh: a mask's white is what its photo may give, black none"
HELP = "bake the texture map of a fitted mesh from the photos in cameras.json (texture.png, coverage.png)"


def add_arguments(parser):
    parser.add_argument("--cameras", required=True, help="cameras.json (photos relative to it)")
    parser.add_argument("--mesh", required=True, help="the fitted OBJ mesh (with UVs, or see --up-axis)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--size", type=int, default=2048, help="texture side in texels (default 2048)")
    parser.add_argument("--per-view", action="store_true",
                        help="also write each photo's own texture and weight map (view-dependent texturing)")
    parser.add_argument("--up-axis", choices=("z", "y"), default="z",
                        help="vertical axis for the cylindrical map of a mesh without UVs (default z)")
    parser.add_argument("--tile", type=int, default=1001, help="UDIM tile to bake (default 1001: UVs in [0, 1])")
    parser.add_argument("--udim", action="store_true", help="bake every UDIM tile the faces use, one image each")
    parser.add_argument("--material", action="append", default=None, metavar="NAME",
                        help="only the faces of this material (usemtl name; repeatable)")
    parser.add_argument("--faces", default=None, metavar="FACES.json",
                        help="only these faces: a JSON list of 0-based face indices (OBJ f order)")
    parser.add_argument("--no-equalise", action="store_true", help="do not equalise the photos' colour gains")
    parser.add_argument("--strictness", type=float, default=1.0,
                        help="exponent on the positional certainty n.d, > 0 (default 1; higher: sharper, "
                             "less coverage)")
    parser.add_argument("--min-certainty", type=float, default=0.0,
                        help="n.d below which a photo does not count (0 to 1, default 0)")
    parser.add_argument("--padding", type=int, default=4,
                        help="texels of island padding (0 to the texture side, default 4)")
    parser.add_argument("--blend", choices=("select", "mean"), default="select",
                        help="select (default): one photo per region, blended only at the seams (no double "
                             "edges where photos disagree); mean: the weighted mean of all photos (before issue 15)")
    parser.add_argument("--reference", default=None, metavar="PHOTO",
                        help="level every photo's colour to this one (its name in cameras.json, its file name "
                             "or stem, or a path to it; default: the most frontal photo)")
    parser.add_argument("--reference-texture", default=None, metavar="TEXTURE.png",
                        help="level every photo's colour to this texture of the same UV layout instead "
                             "(e.g. the neutral's texture.png for an expression session)")
    parser.add_argument("--reference-coverage", default=None, metavar="COVERAGE.png",
                        help="which texels of --reference-texture its bake saw (default: coverage.png "
                             "beside it, if there is one, else all)")
    parser.add_argument("--levelling", choices=("global", "local", "consensus"), default="global",
                        help="global (default): one gain per photo and channel; local: plus a smooth gain "
                             "field per photo against the reference photo; consensus: against the mean of all "
                             "(local and consensus level to photos: not with --reference-texture)")
    parser.add_argument("--masks", default=None, metavar="DIR",
                        help="per-photo masks: DIR/<photo stem>.png, white = use, black = leave out "
                             "(hair, glasses, a hand); photos without one are used whole")


def bake_files(cameras_path, mesh_path, out, size=2048, per_view=False, up_axis="z", tile=1001, udim=False,
               materials=None, equalise=True, strictness=1.0, min_certainty=0.0, padding=4, staged=None,
               mesh=None, vertices=None, progress=None, faces=None, blend="select", reference=None,
               masks_dir=None, reference_texture=None, reference_coverage=None, levelling="global"):
    """Read the photos of ``cameras_path``, bake ``mesh_path`` (or ``mesh`` with ``vertices``)
    and stage the images into ``staged`` (a ``StagedOutputs``). Returns a summary dict.
    Shared by ``bake`` and ``fit --bake``."""
    import numpy as np

    from ..camera import any_in_view
    from ..errors import InputError
    from ..formats import read_cameras
    from ..imageio import encode_png, photo_size, read_photo
    from ..obj import ObjMesh, obj_text, read_obj
    from ..texture import bake_texture, check_bake_memory, cylindrical_tri_uvs, main_material, udim_tiles

    size = int(size)
    if not 16 <= size <= 16384:
        raise InputError(f"--size must be between 16 and 16384 texels, got {size}")
    if not 0.0 <= min_certainty < 1.0:
        raise InputError(f"--min-certainty must be in [0, 1), got {min_certainty}")
    if not 0 < strictness < float("inf"):  # (nan fails this too: it gave a texture of nothing seen)
        raise InputError(f"--strictness must be a positive number, got {strictness:g}")
    if not 0 <= padding <= size:  # (a negative one was taken as 0; more than the map pads nothing more)
        raise InputError(f"--padding must be between 0 and the texture side ({size}) texels, got {padding}")
    if levelling != "global" and reference_texture is not None:
        # the options clash, not a file: the local fields level photos to photos
        raise InputError(f"--levelling {levelling} levels photos to a photo, not to a texture: not with "
                         f"--reference-texture (use --levelling global)")
    cams_file = read_cameras(cameras_path)
    if mesh is None:
        mesh = read_obj(mesh_path)
    V = mesh.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
    if mesh.n_faces == 0:
        raise InputError("the mesh has no faces", source=str(mesh_path))
    triangles = mesh.triangles()
    if len(triangles) == 0:
        raise InputError("the mesh has no faces with three or more corners", source=str(mesh_path))
    cylindrical = not mesh.has_full_uvs
    if cylindrical and (udim or tile != 1001):
        # The cylindrical map is one image in [0, 1]: it has no other UDIM tiles.
        option = "--udim" if udim else f"--tile {tile}"
        raise InputError(f"{option} needs a mesh with UVs: this one has none (it is baked with a cylindrical "
                         f"map, one image)", source=str(mesh_path))
    if cylindrical:
        tri_uvs = cylindrical_tri_uvs(V, triangles, up_axis)
        tiles = [None]
    else:
        tri_uvs = mesh.triangle_uvs()
        tiles = udim_tiles(tri_uvs) if udim else [tile]
    face_mask = None
    if materials:
        unknown = [m for m in materials if m not in mesh.material_names]
        if unknown:
            raise InputError(f"no material {unknown[0]!r} (the mesh has {mesh.material_names or 'none'})",
                             source=str(mesh_path))
        wanted = [mesh.material_names.index(m) for m in materials]
        face_mask = np.isin(mesh.face_materials[mesh.triangle_faces()], wanted)
    if faces is not None:
        chosen = _read_faces(faces, mesh.n_faces)
        by_face = np.isin(mesh.triangle_faces(), chosen)
        face_mask = by_face if face_mask is None else face_mask & by_face
    # Photos: check every file and size before reading any pixels.
    cameras = cams_file.cameras
    baked = triangles if face_mask is None else triangles[face_mask]
    if len(baked) and not any_in_view(V, cameras, baked):
        # (what a bake that saw nothing says below, said before the work)
        raise InputError(NOTHING_SEEN.format("" if face_mask is None else " (its chosen faces)"),
                         source=str(mesh_path))
    paths, photo_pixels = [], 0
    for i, cam in enumerate(cameras):
        # normalised: fit bakes through DIR/cameras.json, whose photos are DIR/../photos/... (errors name it)
        path = pathlib.Path(os.path.normpath(cams_file.base_dir / cam.image))
        if not path.is_file():
            raise InputError(f"photos[{i}].image: photo file {str(path)!r} not found", source=str(cameras_path))
        w, h = photo_size(path)
        if (w, h) != (cam.width, cam.height):
            raise InputError(f"photos[{i}]: the photo {cam.image} is {w} x {h} pixels but cameras.json "
                             f"says {cam.width} x {cam.height}", source=str(cameras_path))
        paths.append(path)
        photo_pixels += w * h
    check_bake_memory(size, len(cameras), photo_pixels, per_view=per_view)  # before reading any pixels
    import concurrent.futures

    # Pillow decodes without holding the GIL: read the photos side by side.
    ref = "frontal" if reference is None else reference_index(reference, cameras, paths, cameras_path)
    if per_view:
        stem = _shared_stem(cameras)
        if stem is not None:
            raise InputError(f"--per-view: photos {', '.join(stem[1])} of cameras.json would write the same "
                             f"texture_{stem[0]}.png and weight_{stem[0]}.png: give them different file names",
                             source=str(cameras_path))
    masks = read_masks(masks_dir, cameras, cameras_path) if masks_dir is not None else None
    ref_texture = ref_weight = None
    if reference_texture is not None:
        if reference is not None:
            raise InputError("give --reference or --reference-texture, not both", source=str(reference_texture))
        if udim:
            raise InputError("--reference-texture levels one tile: not with --udim", source=str(reference_texture))
        ref_texture, ref_weight = read_reference_texture(reference_texture, reference_coverage)
    with concurrent.futures.ThreadPoolExecutor(max(1, min(len(paths), os.cpu_count() or 1, 4))) as pool:
        # As 8-bit sRGB: the bake linearises the pixels it samples (core.raster.sample_bilinear).
        images = list(pool.map(lambda path: read_photo(path, keep_8bit=True), paths))
    out = pathlib.Path(out)
    summary = {"tiles": [], "size": size, "photos": len(cameras), "cylindrical": cylindrical,
               "images": [cam.image for cam in cameras], "has_materials": bool(mesh.material_names),
               "masks_dir": None if masks_dir is None else str(masks_dir),
               "masked": [] if masks is None else [cam.image for cam, m in zip(cameras, masks) if m is not None]}
    seen_texels = 0
    for t in tiles:
        suffix = f".{t}" if udim else ""
        try:
            result = bake_texture(V, triangles, tri_uvs, cameras, images, size, per_view=per_view,
                                  equalise=equalise, strictness=strictness, min_certainty=min_certainty,
                                  padding=padding, tile=t, face_mask=face_mask, progress=progress,
                                  blend=blend, reference=ref, masks=masks, reference_texture=ref_texture,
                                  reference_weight=ref_weight, levelling=levelling)
        except InputError as error:
            if error.source is None:
                raise InputError(str(error), source=str(mesh_path)) from None
            raise
        with concurrent.futures.ThreadPoolExecutor(2) as pool:
            texture_png = pool.submit(encode_png, result.texture, True)
            coverage_png = pool.submit(encode_png, result.coverage, False)
            staged.write_bytes(out / f"texture{suffix}.png", texture_png.result())
            staged.write_bytes(out / f"coverage{suffix}.png", coverage_png.result())
        if per_view:
            for k, cam in enumerate(cameras):
                stem = pathlib.Path(cam.image).stem
                staged.write_bytes(out / f"texture_{stem}{suffix}.png",
                                   encode_png(result.per_view_textures[k], srgb=True))
                staged.write_bytes(out / f"weight_{stem}{suffix}.png",
                                   encode_png(np.clip(result.weights[k], 0, 1), srgb=False, bits=16))
        island = result.island
        seen = result.coverage > 0
        seen_texels += int(seen.sum())
        suggestion = None
        if result.overlap_texels and not materials and mesh.face_materials is not None:
            # The material with the most triangles in the tile (the ICT head: M_Face, not the eyes).
            best = main_material(mesh.face_materials[mesh.triangle_faces()], tri_uvs, t)
            if best is not None:
                suggestion = mesh.material_names[best]
        summary["tiles"].append({
            "tile": t, "island_texels": int(island.sum()),
            "seen_share": float(seen.sum() / max(island.sum(), 1)),
            "overlap_texels": int(result.overlap_texels),
            "overlap_triangles": int(len(result.overlap_triangles)),
            "suggested_material": suggestion,
            "gains": np.round(result.gains, 4).tolist(), "reference": result.reference})
    if seen_texels == 0:
        # Not a threshold: any seen texel is a (partial) bake; none at all is a black texture,
        # which a mesh in other units or placement than the cameras' gives (nothing is staged
        # for good until this returns).
        chosen = "" if face_mask is None and (udim or cylindrical or tile == 1001) else " (its chosen faces)"
        if masks is not None and any(m is not None for m in masks):
            raise InputError(MASKS_LEAVE_NOTHING.format(what="texel"), source=str(masks_dir))
        raise InputError(NOTHING_SEEN.format(chosen), source=str(mesh_path))
    if cylindrical:
        uv_list = tri_uvs.reshape(-1, 2)
        corners = mesh.triangle_corners()
        # One UV per triangle corner; polygons are written as their fan triangles.
        tri_mesh = ObjMesh(V, np.arange(0, 3 * len(triangles) + 1, 3, dtype=np.int64),
                           mesh.face_vertices[corners].reshape(-1), uv_list,
                           np.arange(len(uv_list), dtype=np.int64))
        staged.write_text(out / "textured.obj", obj_text(tri_mesh, header="cylindrical UVs by FaceSynth bake"))
    return summary


def reference_index(reference, cameras, paths, cameras_path):
    """Index of ``--reference`` among the photos of cameras.json.

    The photo may be named as cameras.json writes it (``photos/front.jpg``), by its file name
    (``front.jpg``) or stem (``front``), or by a path to the same file from the working folder
    (what a shell's tab completion gives). A file name or stem that two photos share is refused
    rather than guessed.
    """
    from ..errors import InputError

    names = [c.image for c in cameras]
    if reference in names:
        return names.index(reference)
    given = pathlib.Path(reference)
    if given.exists():
        matches = [i for i, path in enumerate(paths) if path.exists() and given.samefile(path)]
        if matches:
            return matches[0]
    for key in (lambda n: pathlib.PurePath(n).name, lambda n: pathlib.PurePath(n).stem):
        matches = [i for i, name in enumerate(names) if key(name) == reference]
        if len(matches) > 1:
            raise InputError(f"--reference {reference!r} names more than one photo of cameras.json "
                             f"({', '.join(names[i] for i in matches)}): give the name as cameras.json writes it",
                             source=str(cameras_path))
        if matches:
            return matches[0]
    raise InputError(f"--reference {reference!r} is not a photo of cameras.json (photos: {', '.join(names)})",
                     source=str(cameras_path))


def read_reference_texture(texture_path, coverage_path=None):
    """(texture (S, S, 3) linear, weights (S, S) in [0, 1] or None) of ``--reference-texture``:
    its coverage from ``coverage_path``, else ``coverage.png`` beside it when there is one."""
    import numpy as np
    from PIL import Image

    from ..errors import InputError
    from ..imageio import read_photo

    texture_path = pathlib.Path(texture_path)
    texture = read_photo(texture_path)
    if texture.shape[0] != texture.shape[1]:
        raise InputError(f"a texture map is square; this one is {texture.shape[1]} x {texture.shape[0]}",
                         source=str(texture_path))
    if coverage_path is None:
        beside = texture_path.with_name("coverage" + texture_path.name[len("texture"):]) \
            if texture_path.name.startswith("texture") else texture_path.with_name("coverage.png")
        if not beside.is_file():
            return texture, None
        coverage_path = beside
    try:
        with Image.open(coverage_path) as im:
            weight = np.asarray(im.convert("L"), dtype=np.float32) / 255.0
    except FileNotFoundError:
        raise InputError("coverage file not found", source=str(coverage_path)) from None
    except (OSError, ValueError) as error:
        raise InputError(f"cannot read the coverage ({error})", source=str(coverage_path)) from None
    if weight.shape != texture.shape[:2]:
        raise InputError(f"the coverage is {weight.shape[1]} x {weight.shape[0]} but its texture is "
                         f"{texture.shape[1]} x {texture.shape[0]}", source=str(coverage_path))
    return texture, weight


def _shared_stem(cameras, only=None):
    """(stem, [the photos' names]) for the first file stem two photos of ``cameras`` share
    (a/front.png and b/front.jpg), among the stems for which ``only(stem)`` is true; else None.
    Per-photo outputs and masks are named by stem, so such photos cannot be told apart there."""
    by_stem = {}
    for cam in cameras:
        by_stem.setdefault(pathlib.PurePath(cam.image).stem, []).append(cam.image)
    for stem, names in by_stem.items():
        if len(names) > 1 and (only is None or only(stem)):
            return stem, names
    return None


def read_masks(folder, cameras, cameras_path="cameras.json"):
    """Per-photo masks from ``folder``: for photo ``front.jpg`` the file ``front.png`` (any image
    Pillow reads; grey (colour is converted to grey), or the alpha channel where it is not
    opaque throughout: >= 128
    means the photo may be used there). A photo without a file is used whole. Returns a list of
    (H, W) bool arrays or None; a mask of another size than its photo, or a mask file that two
    photos of ``cameras_path`` (a/front.png, b/front.jpg) would share, is an ``InputError``."""
    import numpy as np
    from PIL import Image

    from ..errors import InputError

    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise InputError("--masks: not a folder", source=str(folder))
    shared = _shared_stem(cameras, only=lambda stem: (folder / (stem + ".png")).is_file())
    if shared is not None:
        # (photos of one stem without a mask file are used whole: nothing to tell apart)
        raise InputError(f"--masks: photos {', '.join(shared[1])} of cameras.json would "
                         f"{'both' if len(shared[1]) == 2 else 'all'} take the mask "
                         f"{folder / (shared[0] + '.png')}: give them different file names",
                         source=str(cameras_path))
    masks = []
    for cam in cameras:
        path = folder / (pathlib.Path(cam.image).stem + ".png")
        if not path.is_file():
            masks.append(None)
            continue
        try:
            with Image.open(path) as im:
                im.load()
                values = np.asarray(im.convert("L"))
                if "A" in im.getbands():
                    # A painted alpha says it; an opaque one (a paint program's default) does not.
                    alpha = np.asarray(im.getchannel("A"))
                    if alpha.min() < 255:
                        values = alpha
        except (OSError, ValueError) as error:
            raise InputError(f"cannot read the mask ({error})", source=str(path)) from None
        if values.shape != (cam.height, cam.width):
            raise InputError(f"the mask is {values.shape[1]} x {values.shape[0]} pixels but its photo "
                             f"{cam.image} is {cam.width} x {cam.height}", source=str(path))
        masks.append(values >= 128)
    return masks


def _read_faces(path, n_faces):
    """A face mask file: a JSON list of 0-based face indices -> (k,) int64 array."""
    import json

    import numpy as np

    from ..errors import InputError

    try:
        data = json.loads(pathlib.Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("face list not found", source=str(path)) from None
    except (OSError, ValueError) as error:
        raise InputError(f"not valid JSON ({error})", source=str(path)) from None
    if not isinstance(data, list) or not data:
        raise InputError("expected a non-empty JSON list of 0-based face indices", source=str(path))
    for i, value in enumerate(data):
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < n_faces:
            raise InputError(f"[{i}]: expected a face index from 0 to {n_faces - 1}, got {value!r}",
                             source=str(path))
    return np.asarray(data, dtype=np.int64)


def run(args):
    from ..errors import InputError
    from ..formats import FormatWarning
    from ..outputs import StagedOutputs

    start = time.perf_counter()

    def progress(fraction, text):
        print(f"\rbake: {100 * fraction:3.0f}% {text:40s}", end="", file=sys.stderr)

    try:
        with warnings.catch_warnings(record=True) as caught, StagedOutputs() as staged:
            warnings.simplefilter("always", FormatWarning)
            summary = bake_files(args.cameras, args.mesh, args.out, size=args.size, per_view=args.per_view,
                                 up_axis=args.up_axis, tile=args.tile, udim=args.udim, materials=args.material,
                                 equalise=not args.no_equalise, strictness=args.strictness,
                                 min_certainty=args.min_certainty, padding=args.padding, staged=staged,
                                 faces=args.faces, blend=args.blend, reference=args.reference,
                                 masks_dir=args.masks, reference_texture=args.reference_texture,
                                 reference_coverage=args.reference_coverage, levelling=args.levelling,
                                 progress=progress if sys.stderr.isatty() else None)
    except OSError as error:
        raise InputError(f"cannot write the output ({error.strerror or error})", source=str(args.out)) from None
    if sys.stderr.isatty():
        print(file=sys.stderr)
    # An input's ignored keys (FormatWarning) and FaceSynth's other UserWarnings as one line each, as fit
    # prints them (and only once the run has succeeded: a failure is one line); others (numpy's)
    # as Python shows them.
    for warning in caught:
        if issubclass(warning.category, UserWarning):
            print(f"warning: {warning.message}", file=sys.stderr)
        else:
            warnings.showwarning(warning.message, warning.category, warning.filename, warning.lineno)
    print_summary(summary, args.mesh, args.out)
    print(f"bake: {summary['photos']} photos -> {args.out} ({args.size} x {args.size}, "
          f"{time.perf_counter() - start:.1f} s)", file=sys.stderr)
    return 0


def print_summary(summary, mesh_path, out, rebake=None):
    """The lines on stderr that say what a bake did (``bake_files``' summary): per tile the
    share of its island texels a photo saw, UV overlaps (with a material to choose), and the
    cylindrical map's textured.obj. Shared by ``bake`` and ``fit --bake``, which has no
    --material: ``rebake`` is then the mesh file to bake again with one."""
    for tile in summary["tiles"]:
        name = f"tile {tile['tile']}" if tile["tile"] is not None else "cylindrical map"
        print(f"bake: {name}: {tile['seen_share']:.1%} of {tile['island_texels']} island texels seen by a photo",
              file=sys.stderr)
        if tile.get("reference") is not None and summary.get("images"):
            # (its own line, not "bake: <tile>: ...", which is the coverage line scripts read)
            print(f"bake: colours of {name} levelled to {summary['images'][tile['reference']]}", file=sys.stderr)
        if tile["overlap_texels"]:
            material = tile.get("suggested_material")
            # a mesh without usemtl materials has only --faces to choose with
            option = "--material" if summary.get("has_materials", True) else "--faces FACES.json"
            if rebake is None:
                advice = f"choose faces with {option}" + (f" (e.g. --material {material})" if material else "")
            else:
                advice = (f"choose faces with python -m core bake --mesh {rebake} "
                          + (f"--material {material or 'NAME'}" if option == "--material" else option))
            print(f"warning: {mesh_path}: {name}: {tile['overlap_texels']} texels covered by more than one face "
                  f"({tile['overlap_triangles']} triangles overlap in UV space); {advice}", file=sys.stderr)
    if summary["cylindrical"]:
        print(f"bake: the mesh has no UVs: baked with a cylindrical map, written with it as "
              f"{pathlib.Path(out) / 'textured.obj'}", file=sys.stderr)
    if summary.get("masks_dir") is not None:
        masked = summary["masked"]
        if masked:
            print(f"bake: masks from {summary['masks_dir']} for {len(masked)} of {summary['photos']} photos "
                  f"({', '.join(masked)})", file=sys.stderr)
        else:
            # a folder of masks whose names match no photo's stem: every photo was used whole
            print(f"warning: {summary['masks_dir']}: no mask matches a photo (for front.jpg it is front.png): "
                  f"every photo was used whole", file=sys.stderr)
