"""Meshes with UVs and tangent frames: the plane, the Utah teapot, a UV sphere, mesh files.

Every mesh carries per vertex a position, normal N, tangent T = dP/du and bitangent B = dP/dv
(u along the image's x to the right, v along its y to the top; GL's v = 0 is the image's bottom
row), so a fragment can bring a light into its (T, B, N) frame and read (lu, lv) there.  Meshes
other than the plane are centred and scaled to a unit bounding sphere, in a y-up world.

The teapot is Newell's 1975 data set: 32 bicubic Bezier patches over 306 control points
(``assets/teapot.bpt``), tessellated here with each patch carrying the whole [0, 1]^2 UV square.

References
----------
Crow, F. C. "The Origins of the Teapot", IEEE CG&A 7(1), 1987, https://doi.org/10.1109/MCG.1987.276961
Lengyel, E. "Computing Tangent Space Basis Vectors for an Arbitrary Mesh", 2001 (tangents from UVs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.assets import asset
from cbm.fitting.core.errors import CbmError

#: vertex attributes in buffer order: (shader name, float components)
VERTEX_LAYOUT: tuple[tuple[str, int], ...] = (
    ("in_position", 3),
    ("in_normal", 3),
    ("in_tangent", 3),
    ("in_bitangent", 3),
    ("in_uv", 2),
)
TEAPOT_ASSET = "teapot.bpt"
#: a tangent frame whose |dP/du x dP/dv| is below this (relative to the mesh size) is degenerate
DEGENERATE = 1e-6


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh. positions, normals, tangents, bitangents : (N, 3) float32;
    uvs : (N, 2) float32; faces : (M, 3) uint32, counter-clockwise seen from outside.
    ``name`` is "plane", "teapot", "sphere" or the file's name."""

    name: str
    positions: np.ndarray
    normals: np.ndarray
    tangents: np.ndarray
    bitangents: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray

    def vertex_data(self) -> np.ndarray:
        """(N, 14) float32 interleaved in :data:`VERTEX_LAYOUT` order."""
        return np.ascontiguousarray(
            np.concatenate([self.positions, self.normals, self.tangents, self.bitangents, self.uvs], axis=1),
            dtype=np.float32,
        )

    def extent(self) -> tuple[float, float]:
        """Half width and half height of the mesh's x, y bounding box (the plane's camera fits it)."""
        half = (self.positions.max(axis=0) - self.positions.min(axis=0)) / 2.0
        return float(half[0]), float(half[1])


def _mesh(name: str, positions, normals, tangents, bitangents, uvs, faces) -> Mesh:
    positions, normals, tangents, bitangents, uvs = (
        np.ascontiguousarray(a, dtype=np.float32) for a in (positions, _unit(normals), tangents, bitangents, uvs)
    )
    return Mesh(name, positions, normals, tangents, bitangents, uvs, np.ascontiguousarray(faces, dtype=np.uint32))


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-30)  # zero vectors stay zero instead of NaN


def _grid_faces(rows: int, cols: int, offset: int = 0) -> np.ndarray:
    """Two CCW triangles per cell of a (rows + 1) x (cols + 1) vertex grid, u fastest."""
    r, c = np.mgrid[0:rows, 0:cols]
    a = offset + r * (cols + 1) + c
    b, d = a + 1, a + cols + 1
    return np.stack([np.stack([a, b, d + 1], -1), np.stack([a, d + 1, d], -1)], axis=2).reshape(-1, 3)


def normalise(positions: np.ndarray) -> np.ndarray:
    """Centre on the bounding box and scale to a unit bounding sphere."""
    p = np.asarray(positions, np.float64)
    p = p - (p.min(axis=0) + p.max(axis=0)) / 2.0
    return p / max(float(np.linalg.norm(p, axis=1).max()), 1e-30)


# --------------------------------------------------------------------------------------------------
# built-in meshes


def plane(width: int, height: int) -> Mesh:
    """The texture's rectangle in the z = 0 plane, longer side from -1 to 1, facing +z."""
    s = max(width, height)
    hw, hh = width / s, height / s
    positions = [(-hw, -hh, 0), (hw, -hh, 0), (hw, hh, 0), (-hw, hh, 0)]
    uvs = [(0, 0), (1, 0), (1, 1), (0, 1)]
    normal, tangent, bitangent = (np.tile(v, (4, 1)) for v in ((0, 0, 1), (1, 0, 0), (0, 1, 0)))
    return _mesh("plane", positions, normal, tangent, bitangent, uvs, [(0, 1, 2), (0, 2, 3)])


def sphere(rings: int = 64, segments: int = 128) -> Mesh:
    """Unit UV sphere: u = longitude (0.5 faces +z), v = latitude from the south pole (0) to the north (1).

    Tangents are the analytic east and north directions, defined at the poles too.
    """
    u, v = np.meshgrid(np.linspace(0, 1, segments + 1), np.linspace(0, 1, rings + 1))
    lon, lat = 2.0 * math.pi * (u - 0.5), math.pi * (v - 0.5)
    p = np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], -1).reshape(-1, 3)
    east = np.stack([np.cos(lon), np.zeros_like(lon), -np.sin(lon)], -1).reshape(-1, 3)
    north = np.stack([-np.sin(lat) * np.sin(lon), np.cos(lat), -np.sin(lat) * np.cos(lon)], -1).reshape(-1, 3)
    uvs = np.stack([u, v], -1).reshape(-1, 2)
    return _mesh("sphere", p, p, east, north, uvs, _grid_faces(rings, segments))


def read_bezier_patches(text: str) -> tuple[np.ndarray, np.ndarray]:
    """Parse Newell's patch format: a patch count, one line of 16 comma-separated 1-based vertex
    indices per patch, a vertex count, one ``x,y,z`` line per vertex.

    Returns (patches (P, 16) int, 0-based, row-major 4 x 4) and (vertices (V, 3) float64).
    """
    rows = [line.strip() for line in text.splitlines() if line.strip()]
    try:
        n_patches = int(rows[0])
        patches = np.array([[int(i) for i in r.split(",")] for r in rows[1 : 1 + n_patches]]) - 1
        n_vertices = int(rows[1 + n_patches])
        vertices = np.array(
            [[float(x) for x in r.split(",")] for r in rows[2 + n_patches : 2 + n_patches + n_vertices]]
        )
    except (ValueError, IndexError) as exc:
        raise ValueError(f"not a Bezier patch file: {exc}") from None
    if (
        patches.shape != (n_patches, 16)
        or vertices.shape != (n_vertices, 3)
        or patches.min() < 0
        or patches.max() >= n_vertices
    ):
        raise ValueError("Bezier patch file: counts or indices do not match the data")
    return patches, vertices


def _bernstein(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Bernstein basis and its derivative at t (...,) -> (..., 4) each."""
    s = 1.0 - t
    b = np.stack([s**3, 3 * t * s * s, 3 * t * t * s, t**3], -1)
    db = np.stack([-3 * s * s, 3 * s * s - 6 * t * s, 6 * t * s - 3 * t * t, 3 * t * t], -1)
    return b, db


def bezier_patches(control: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate bicubic patches: control (P, 4, 4, 3) with rows along v and columns along u;
    u, v (...,) -> positions, dP/du, dP/dv, each (P, ..., 3)."""
    bu, dbu = _bernstein(u)
    bv, dbv = _bernstein(v)
    pos = np.einsum("...i,...j,pijc->p...c", bv, bu, control)
    du = np.einsum("...i,...j,pijc->p...c", bv, dbu, control)
    dv = np.einsum("...i,...j,pijc->p...c", dbv, bu, control)
    return pos, du, dv


def teapot(steps: int = 16) -> Mesh:
    """The Utah teapot, ``steps`` x ``steps`` quads per patch, in a y-up world (spout toward +x).

    In Newell's data a patch's columns run clockwise seen from above and its rows downward, so
    the texture's u and v are taken as 1 - column and 1 - row parameter: the image then stands
    upright and unmirrored on the body, with dP/du x dP/dv pointing outward.  At the degenerate
    poles (lid knob, bottom centre) one derivative vanishes; the frame is taken a little way into
    the patch there.
    """
    text = asset(TEAPOT_ASSET).read_text()
    patches, vertices = read_bezier_patches(text)
    control = vertices[patches].reshape(-1, 4, 4, 3)
    t = np.linspace(0.0, 1.0, steps + 1)
    uu, vv = np.meshgrid(t, t)  # (steps + 1, steps + 1), u fastest
    pos, du, dv = bezier_patches(control, 1.0 - uu, 1.0 - vv)
    du, dv = -du, -dv  # derivatives with respect to the texture's u, v
    scale = float(np.abs(vertices).max())
    bad = np.linalg.norm(np.cross(du, dv), axis=-1) < DEGENERATE * scale * scale
    if bad.any():
        nudge = 1e-3  # parameter step into the patch, where both derivatives are non-zero
        nu = np.clip(uu + np.where(uu < 0.5, nudge, -nudge), 0, 1)
        nv = np.clip(vv + np.where(vv < 0.5, nudge, -nudge), 0, 1)
        _, du2, dv2 = bezier_patches(control, 1.0 - nu, 1.0 - nv)
        du = np.where(bad[..., None], -du2, du)
        dv = np.where(bad[..., None], -dv2, dv)
    to_y_up = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # (x, y, z) -> (x, z, -y), a rotation
    pos, du, dv = (a.reshape(-1, 3) @ to_y_up.T for a in (pos, du, dv))
    n_per = (steps + 1) ** 2
    faces = np.concatenate([_grid_faces(steps, steps, k * n_per) for k in range(len(control))])
    uvs = np.tile(np.stack([uu, vv], -1).reshape(-1, 2), (len(control), 1))
    return _mesh("teapot", normalise(pos), np.cross(du, dv), _unit(du), _unit(dv), uvs, faces)


# --------------------------------------------------------------------------------------------------
# mesh files


def tangent_frames(
    positions: np.ndarray, normals: np.ndarray, uvs: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex (T, B) from the UV gradients of the triangles around each vertex (Lengyel).

    Per triangle, with edges e1, e2 and UV deltas (du1, dv1), (du2, dv2)::

        T = (e1 dv2 - e2 dv1) / det,   B = (e2 du1 - e1 du2) / det,   det = du1 dv2 - du2 dv1

    summed over a vertex's triangles; triangles with no UV area are skipped.  Where the sum
    vanishes, T is any unit vector perpendicular to N and B = N x T.
    """
    p = np.asarray(positions, np.float64)
    t = np.asarray(uvs, np.float64)
    f = np.asarray(faces, np.int64)
    e1, e2 = p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]
    d1, d2 = t[f[:, 1]] - t[f[:, 0]], t[f[:, 2]] - t[f[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]  # 0 drops UV-degenerate triangles
    ft = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    fb = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv
    tan = np.zeros_like(p)
    bit = np.zeros_like(p)
    for corner in range(3):
        np.add.at(tan, f[:, corner], ft)
        np.add.at(bit, f[:, corner], fb)
    n = _unit(np.asarray(normals, np.float64))
    tan = tan - n * np.sum(n * tan, axis=1, keepdims=True)
    lost = np.linalg.norm(tan, axis=1) < 1e-12
    if lost.any():
        helper = np.where(np.abs(n[lost, 0:1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        tan[lost] = np.cross(n[lost], np.cross(helper, n[lost]))
    tan = _unit(tan)
    flat = np.cross(n, tan)
    sign = np.where(np.sum(flat * bit, axis=1, keepdims=True) < 0, -1.0, 1.0)
    return tan, flat * sign


def load_mesh(path: str | Path) -> Mesh:
    """Read an OBJ, PLY, glTF/GLB (anything trimesh reads) that has UVs; normalise it."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise CbmError(f"--mesh {path}: no such file; use plane, teapot, sphere or a mesh file with UVs")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable or foreign files
        raise CbmError(f"{path}: cannot read this mesh ({' '.join(str(exc).split())})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise CbmError(f"{path}: holds no triangles to render")
    uv = getattr(mesh.visual, "uv", None)
    if uv is None or len(uv) != len(mesh.vertices):
        raise CbmError(
            f"{path}: the mesh has no texture coordinates (UVs), so the model cannot be mapped onto it; "
            f"unwrap it (e.g. Blender: UV > Smart UV Project) and export it with UVs"
        )
    positions = normalise(mesh.vertices)
    normals = np.asarray(mesh.vertex_normals, np.float64)
    tangents, bitangents = tangent_frames(positions, normals, uv, mesh.faces)
    return _mesh(path.name, positions, normals, tangents, bitangents, uv, mesh.faces)


def get_mesh(spec: str, texture_size: tuple[int, int]) -> Mesh:
    """``plane`` (of the texture's (width, height) aspect), ``teapot``, ``sphere``, or a mesh file."""
    if spec == "plane":
        return plane(*texture_size)
    if spec == "teapot":
        return teapot()
    if spec == "sphere":
        return sphere()
    return load_mesh(spec)
