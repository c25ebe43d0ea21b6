"""The README's batch script (its one ```python block), run as it is: a separate `python` process
with the bpy module, a folder of photos, the ICT mesh, its landmarks.json and a points.json
-> a saved .blend and a render."""
import os
import re
import subprocess
import sys
import tempfile

import numpy as np

import bpy

from workflow_scene import H, W


def batch_script(repo_root):
    text = (repo_root / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1
    return blocks[0]


def test_the_batch_script_goes_from_photos_to_a_saved_blend_and_a_render(project, repo_root, extension_zip, tmp_path):
    script = tmp_path / "facesynth_batch.py"
    script.write_text(batch_script(repo_root))
    out = tmp_path / "out"
    env = dict(os.environ, FACESYNTH_ZIP=str(extension_zip),
               BLENDER_USER_RESOURCES=tempfile.mkdtemp(prefix="facesynth-batch-user-", dir=tmp_path))
    result = subprocess.run([sys.executable, str(script), str(project["photos"]), str(project["mesh"]),
                             str(project["landmarks"]), str(project["points"]), str(out)],
                            capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    assert (out / "head.blend").is_file() and (out / f"facesynth_{project['mesh'].stem}_neutral_texture.png").is_file()
    render = bpy.data.images.load(str(out / "render.png"))
    assert tuple(render.size) == (W // 2, H // 2)  # the first photo's size, at 50 %
    pixels = np.empty(render.size[0] * render.size[1] * render.channels, dtype=np.float32)
    render.pixels.foreach_get(pixels)
    rgb = pixels.reshape(-1, render.channels)[:, :3]
    assert rgb.max() > 0.2 and rgb.std() > 0.05  # a lit, textured head, not an empty frame
    bpy.ops.wm.open_mainfile(filepath=str(out / "head.blend"))
    settings = bpy.context.scene.facesynth
    assert settings.fitted and len(settings.photos) == 3 and all(p.camera for p in settings.photos)
    assert settings.texture is not None and tuple(settings.texture.size) == (1024, 1024)
    assert "FaceSynth Fit" in settings.head.data.shape_keys.key_blocks
