"""`make demo PHOTOS=dir POINTS=points.json` (issue 4): the demo on photos it did not make.

Small stand-in photos (a plain colour, the size in points.json) and clicks that are the default
head's features projected through three known cameras, as a detector or an artist would give;
the demo script runs as `make demo` runs it, in its own process. The full synthetic demo (five
Cycles renders) is `make demo` itself and is not run here."""
import importlib
import json
import subprocess
import sys

import numpy as np

import bpy

from blender_session import EXTENSION_MODULE, REPO

W, H, FOCAL_PX = 240, 320, 600.0


def _photos_and_points(folder):
    camera = importlib.import_module(f"{EXTENSION_MODULE}.core.camera")
    generic_head = importlib.import_module(f"{EXTENSION_MODULE}.core.generic_head")
    mesh, landmarks = generic_head.load_generic_head()
    names = [f["name"] for f in generic_head.default_features() if f["name"] in landmarks]
    v = mesh.vertices[[landmarks[n] for n in names]]
    normals = generic_head.vertex_normals(mesh.vertices, mesh.triangles())[[landmarks[n] for n in names]]
    (folder / "photos").mkdir()
    photos = []
    for k, azimuth in enumerate((0.0, 35.0, -35.0)):
        a = np.radians(azimuth)
        centre = np.array([70 * np.sin(a), -70 * np.cos(a), 0.0])   # cm, the face looks along -Y
        R, t = camera.look_at(centre, np.array([0.0, 0.0, -2.0]))
        uv = camera.Camera(R, t, FOCAL_PX, np.array([W / 2, H / 2]), W, H).project(v)
        seen = normals @ (centre / np.linalg.norm(centre)) > 0.3
        image = bpy.data.images.new(f"photo{k}", W, H)
        image.pixels.foreach_set(np.tile(np.array([0.6, 0.45, 0.35, 1.0], dtype=np.float32), W * H))
        image.filepath_raw = str(folder / "photos" / f"photo{k}.png")
        image.file_format = "PNG"
        image.save()
        photos.append({"image": f"photos/photo{k}.png", "width": W, "height": H, "focal_px": FOCAL_PX,
                       "points": {n: [float(x), float(y)] for n, (x, y), ok in zip(names, uv, seen) if ok}})
    (folder / "points.json").write_text(json.dumps({"photos": photos}))
    return folder / "photos", folder / "points.json"


def test_demo_runs_on_given_photos_and_points(installed, extension_zip, tmp_path):
    photos, points = _photos_and_points(tmp_path)
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, str(REPO / "scripts" / "demo.py"), "--zip", str(extension_zip),
                             "--out", str(out), "--photos", str(photos), "--points", str(points),
                             "--texture-size", "64", "--width", "120", "--height", "160", "--samples", "1"],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["mode"] == "photos" and report["complete"]
    stages = {s["name"]: s for s in report["stages"]}
    assert "subject" not in stages and "evaluate" not in stages   # nothing synthetic about it
    assert stages["import"]["photos"] == 3 and stages["fit"]["converged"]
    # Exact clicks: the report says 0.0 (it rounds to 4 decimals); 0.5 px passed a poor fit.
    assert stages["fit"]["rms_px"] <= 1e-4
    assert (out / "demo.blend").is_file() and (out / "pictures" / "texture.png").is_file()
    assert sorted(p.name for p in (out / "pictures").glob("wireframe_*.png")) == \
        [f"wireframe_photo{k}.png" for k in range(3)]
