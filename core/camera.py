"""The camera model shared by fitting, texturing and the add-on.

A world point X maps to camera coordinates x_c = R X + t; the camera looks along +z_c, +x_c
to the right of the image and +y_c down it; the image point is

    u = f x_c / z_c + c_x,    v = f y_c / z_c + c_y

(``../shared/FORMATS.md``, cameras.json; the seed's slide "3D Rigid Transformation" with the
principal point added). Pixel coordinates are continuous, origin at the top-left corner of the
image, the centre of the top-left pixel at (0.5, 0.5).
"""
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Camera:
    """A pinhole camera in the FORMATS.md convention.

    Attributes
    ----------
    R : (3, 3) ndarray
        World-to-camera rotation (proper: orthonormal, det +1).
    t : (3,) ndarray
        Translation: x_c = R X + t. The camera centre is C = -R^T t.
    focal_px : float
        Focal length in pixels.
    principal_point : (2,) ndarray
        (c_x, c_y) in pixels; FORMATS.md's default is the image centre.
    width, height : int
        The photo's size in pixels, as displayed.
    image : str or None
        The photo's path, relative to the JSON file it came from.

    Examples
    --------
    >>> cam = Camera(np.eye(3), np.array([0.0, 0.0, 10.0]), 1000.0, np.array([50.0, 40.0]), 100, 80)
    >>> cam.project(np.array([[1.0, 0.0, 0.0]]))
    array([[150.,  40.]])
    """

    R: np.ndarray
    t: np.ndarray
    focal_px: float
    principal_point: np.ndarray
    width: int
    height: int
    image: str = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self.R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        self.t = np.asarray(self.t, dtype=np.float64).reshape(3)
        self.principal_point = np.asarray(self.principal_point, dtype=np.float64).reshape(2)
        self.focal_px = float(self.focal_px)

    @property
    def center(self):
        """Camera centre in world coordinates, C = -R^T t."""
        return -self.R.T @ self.t

    def to_camera(self, points):
        """World (N, 3) -> camera coordinates (N, 3)."""
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def project(self, points):
        """World (N, 3) -> pixel coordinates (N, 2). Points behind the camera give z <= 0: check
        ``to_camera`` first where that matters."""
        xc = self.to_camera(points)
        return self.focal_px * xc[:, :2] / xc[:, 2:3] + self.principal_point

    def ray_directions(self, pixels):
        """Unit world-space directions of the rays through pixels (N, 2)."""
        pixels = np.asarray(pixels, dtype=np.float64)
        d = np.column_stack([(pixels - self.principal_point) / self.focal_px, np.ones(len(pixels))])
        d = d @ self.R  # R^T d for each row
        return d / np.linalg.norm(d, axis=1, keepdims=True)


def any_in_view(points, cameras, triangles=None):
    """Whether some of a mesh can be in some photo: a cheap first test before a bake or a
    refinement (a mesh in other units or placement than the cameras' fails it, and the work
    would give nothing).

    Parameters
    ----------
    points : (N, 3) the mesh's vertices, world coordinates
    cameras : list of ``Camera``
    triangles : (M, 3) vertex indices or None. Given, a triangle counts when its corners are all
        in front of the camera and its projection's bounding box overlaps the photo (a large
        triangle whose corners all fall outside the photo can still show inside it); else a
        vertex counts when it is in front of the camera and projects inside the photo.

    Returns
    -------
    bool
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    for cam in cameras:
        z = cam.to_camera(points)[:, 2]
        if triangles is None:
            front = z > 0
            if front.any():
                pix = cam.project(points[front])
                if ((pix >= 0) & (pix < [cam.width, cam.height])).all(axis=1).any():
                    return True
            continue
        tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        tri = tri[(z[tri] > 0).all(axis=1)]
        if len(tri) == 0:
            continue
        used = np.unique(tri)
        pix = np.zeros((len(points), 2))
        pix[used] = cam.project(points[used])
        corners = pix[tri]  # (m, 3, 2)
        low, high = corners.min(axis=1), corners.max(axis=1)
        if ((high >= 0) & (low < [cam.width, cam.height])).all(axis=1).any():
            return True
    return False


def skew(v):
    """The cross-product matrix X(v) with X(v) w = v x w.

    The seed's slide "Rotation Around an Arbitrary Axis" prints row 1, column 3 as n_x; it is n_y.
    """
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rodrigues(m):
    """Rotation matrix of the rotation vector m = theta n (Rodrigues' formula).

    R(n, theta) = I + sin(theta) X(n) + (1 - cos(theta)) X(n)^2   (seed, "Rodriguez's Formula").
    """
    m = np.asarray(m, dtype=np.float64)
    theta = float(np.linalg.norm(m))
    if theta < 1e-12:
        return np.eye(3) + skew(m)
    k = skew(m / theta)
    return np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


def rotation_vector(R):
    """Inverse of ``rodrigues``: the rotation vector of a rotation matrix."""
    R = np.asarray(R, dtype=np.float64)
    cos_theta = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos_theta)
    if theta < 1e-8:
        return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    if np.pi - theta < 1e-6:
        # Near 180 degrees: the axis is the dominant column of (R + I) / 2.
        B = (R + np.eye(3)) / 2.0
        axis = B[:, int(np.argmax(np.diag(B)))]
        return theta * axis / np.linalg.norm(axis)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return theta * w / (2.0 * np.sin(theta))


def rotation_angle_deg(R_a, R_b):
    """Angle in degrees of the rotation M = R_a R_b^T (0 when equal), in [0, 180].

    theta = atan2(|vee(M - M^T)| / 2, (tr M - 1) / 2): sin and cos of the angle from the
    skew-symmetric and the symmetric part of M (Rodrigues: M - M^T = 2 sin(theta) [n]_x,
    tr M = 1 + 2 cos(theta)). The arccos of the cosine alone loses half the digits near 0 and
    180 degrees (an error of ~2e-6 degrees at either end); the atan2 stays within a few ulp of
    the angle everywhere, which the accuracy tests and benchmarks rely on (issue 10).
    """
    M = np.asarray(R_a, dtype=np.float64) @ np.asarray(R_b, dtype=np.float64).T
    sin_theta = 0.5 * np.linalg.norm([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    cos_theta = 0.5 * (np.trace(M) - 1.0)
    return float(np.degrees(np.arctan2(sin_theta, cos_theta)))


def look_at(center, target, up=(0.0, 0.0, 1.0)):
    """(R, t) of a camera at ``center`` looking at ``target`` with world ``up`` pointing up in the
    image (image y is down, so camera +y is -up projected)."""
    center = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    return R, -R @ center
