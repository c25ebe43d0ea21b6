"""``python -m core deform``: the RBF warp from the command line (FORMATS.md conventions)."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from core.obj import obj_text, parse_obj, read_obj

REPO = pathlib.Path(__file__).resolve().parents[2]


def run_core(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


def grid_mesh(n=12):
    """A bumpy n x n quad grid with UVs (a stand-in for a face)."""
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    xyz = np.column_stack([u.ravel() * 10, v.ravel() * 10, np.sin(3 * u.ravel()) * np.cos(2 * v.ravel()) * 2])
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in xyz.tolist()]
    lines += [f"vt {a!r} {b!r}" for a, b in zip(u.ravel().tolist(), v.ravel().tolist())]
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j + 1
            lines.append(f"f {a}/{a} {a + 1}/{a + 1} {a + n + 1}/{a + n + 1} {a + n}/{a + n}")
    return parse_obj("\n".join(lines) + "\n", "grid.obj")


@pytest.fixture
def files(tmp_path):
    mesh = grid_mesh()
    (tmp_path / "grid.obj").write_text(obj_text(mesh))
    picks = [0, 11, 60, 77, 132, 143, 30, 100]
    landmarks = {f"f{k}": int(i) for k, i in enumerate(picks)}
    (tmp_path / "landmarks.json").write_text(json.dumps(landmarks))
    rng = np.random.default_rng(5)
    targets = {name: (mesh.vertices[i] + rng.normal(size=3) * 0.3).tolist() for name, i in landmarks.items()}
    (tmp_path / "T.json").write_text(json.dumps(targets))
    return tmp_path, mesh, landmarks, targets


def test_deforms_onto_targets_keeping_topology(files):
    folder, mesh, landmarks, targets = files
    result = run_core("deform", "--mesh", folder / "grid.obj", "--landmarks", folder / "landmarks.json",
                      "--targets", folder / "T.json", "--out", folder / "out" / "D.obj")
    assert result.returncode == 0, result.stderr
    out = read_obj(folder / "out" / "D.obj")
    assert out.n_vertices == mesh.n_vertices
    np.testing.assert_array_equal(out.face_offsets, mesh.face_offsets)
    np.testing.assert_array_equal(out.face_vertices, mesh.face_vertices)
    np.testing.assert_array_equal(out.face_uvs, mesh.face_uvs)
    np.testing.assert_array_equal(out.uvs, mesh.uvs)
    for name, index in landmarks.items():
        np.testing.assert_allclose(out.vertices[index], targets[name], atol=1e-12)
    moved = np.linalg.norm(out.vertices - mesh.vertices, axis=1)
    assert moved.max() > 0.05          # the other vertices moved too


def test_targets_may_be_a_cameras_json_and_kernels_differ(files):
    folder, mesh, landmarks, targets = files
    cameras = {"photos": [{"image": "a.jpg", "width": 100, "height": 100, "focal_px": 100.0,
                           "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 50]}], "points3d": targets}
    (folder / "cameras.json").write_text(json.dumps(cameras))
    outs = {}
    for kernel in ("thin_plate", "exponential"):
        result = run_core("deform", "--mesh", folder / "grid.obj", "--landmarks", folder / "landmarks.json",
                          "--targets", folder / "cameras.json", "--out", folder / f"{kernel}.obj", "--kernel", kernel)
        assert result.returncode == 0, result.stderr
        outs[kernel] = read_obj(folder / f"{kernel}.obj").vertices
    index = list(landmarks.values())
    np.testing.assert_allclose(outs["thin_plate"][index], outs["exponential"][index], atol=1e-12)
    assert np.abs(outs["thin_plate"] - outs["exponential"]).max() > 1e-6


def bad_case(folder, name, content):
    path = folder / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


@pytest.mark.parametrize("case", ["landmark_outside", "nan_target", "coplanar", "too_few", "bad_obj",
                                  "missing_file", "bad_scale", "duplicate_vertex", "bad_json"])
def test_bad_input_is_exit_2_one_line_and_nothing_written(files, case):
    folder, mesh, landmarks, targets = files
    args = {"mesh": folder / "grid.obj", "landmarks": folder / "landmarks.json", "targets": folder / "T.json"}
    extra, expect = [], None
    if case == "landmark_outside":
        args["landmarks"] = bad_case(folder, "L.json", json.dumps({**landmarks, "f0": 4000}))
        expect = "L.json: f0: vertex index 4000 outside 0..143"
    elif case == "nan_target":
        args["targets"] = bad_case(folder, "bad_T.json", json.dumps({**targets, "f2": [1.0, None, 2.0]}))
        expect = "bad_T.json: f2: expected [x, y, z] of three finite numbers"
    elif case == "coplanar":
        # Centres in one plane: vertices of the grid's first row (all y = 0).
        row = {f"r{k}": k for k in (0, 3, 5, 11)}
        args["landmarks"] = bad_case(folder, "L.json", json.dumps(row))
        args["targets"] = bad_case(folder, "Tr.json", json.dumps({n: (mesh.vertices[i] + 0.1).tolist()
                                                                  for n, i in row.items()}))
        expect = "L.json: the 4 feature points are coplanar"
    elif case == "too_few":
        args["targets"] = bad_case(folder, "T3.json", json.dumps(dict(list(targets.items())[:3])))
        expect = "T3.json: 3 of its 3 features have a landmark"
    elif case == "bad_obj":
        args["mesh"] = bad_case(folder, "bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
        expect = "bad.obj: line 4: face index 9 outside 1..3"
    elif case == "missing_file":
        args["mesh"] = folder / "nowhere.obj"
        expect = "nowhere.obj: cannot read"
    elif case == "bad_scale":
        extra = ["--scale", "-2"]
        expect = "error: --scale: the RBF scale must be a positive number, got -2"
    elif case == "duplicate_vertex":
        args["landmarks"] = bad_case(folder, "L.json", json.dumps({**landmarks, "f9": 0}))
        expect = "L.json: f9: vertex 0 is already feature \"f0\""
    elif case == "bad_json":
        args["targets"] = bad_case(folder, "T.json", '{"f0": [1, 2, 3],')
        expect = "T.json: not valid JSON"
    out = folder / "D.obj"
    out.write_text("previous result\n")
    result = run_core("deform", "--mesh", args["mesh"], "--landmarks", args["landmarks"],
                      "--targets", args["targets"], "--out", out, *extra)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr and expect in lines[0]
    assert out.read_text() == "previous result\n"
    assert sorted(p.name for p in folder.iterdir() if p.name.startswith(".D.obj")) == []


def test_unknown_kernel_is_an_argument_error(files):
    folder, *_ = files
    result = run_core("deform", "--mesh", folder / "grid.obj", "--landmarks", folder / "landmarks.json",
                      "--targets", folder / "T.json", "--out", folder / "D.obj", "--kernel", "sinc")
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert not (folder / "D.obj").exists()
