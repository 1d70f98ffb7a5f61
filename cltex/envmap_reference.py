"""float64 NumPy reference of the environment-map projections and samplers.

Slow and obvious on purpose: the tests and benchmarks compare kernels/envmap.cl against it.
Every function takes and returns arrays; directions are (M, 3), need not be unit length
(the cube map never normalises), and must be finite and non-zero (InputError otherwise).

Cube maps (OpenGL 4.6 core, 8.13 "Cube Map Texture Selection"; docs/conventions.md section 2)
----------------------------------------------------------------------------------------------
Faces in the order +X, -X, +Y, -Y, +Z, -Z (index 0..5). The major axis (largest |r_i|)
picks the face, then s = (sc/|ma| + 1)/2, t = (tc/|ma| + 1)/2 with

    +X: sc = -rz, tc = -ry     -X: sc = +rz, tc = -ry
    +Y: sc = +rx, tc = +rz     -Y: sc = +rx, tc = -rz
    +Z: sc = +rx, tc = -ry     -Z: sc = -rx, tc = -ry

Ties, deterministic: X wins over Y and Z, Y over Z (|rx| >= |ry| and |rx| >= |rz| picks
X); the sign test is r >= 0, so -0.0 counts as positive. Face images are stored top row
first and used unflipped: texel row = floor(t N), column = floor(s N) (clamped to N - 1).
Texel (row j, column i) has its centre at s = (i + 1/2)/N, t = (j + 1/2)/N.

Lat-long (equirectangular), cltex's convention "y_up": +Y up, +Z at the image centre,
+X a quarter turn to the right of it (u = 3/4), -X at u = 1/4, the seam (u = 0 and 1) at -Z:

    u = 1/2 + atan2(x, z) / (2 pi),  v = 1/2 - atan2(y, sqrt(x^2 + z^2)) / pi

with (u, v) image coordinates: u to the right, v down from the top row (row = floor(v H)).
This is py360convert's axis layout, and it shows the world the same way round as the
OpenGL cube faces (the +Z face, x right and y up, is the middle of the panorama).
Other layouts are an axis change ``LATLONG_AXES`` applied first: "y_up_mirrored" (the
mirror image, +X at u = 1/4; docs/conventions.md section 4 reports OpenEXR's this way
round) and "z_up" (Blender: +Z up, +X at the centre, -Y at u = 3/4). The poles
(x = z = 0) give u = 1/2.

Sphere map (GL 1.1 SPHERE_MAP texgen): m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2),
s = rx/m + 1/2, t = ry/m + 1/2, with r the eye-space reflection vector (+z towards the
viewer, so +z is the centre and -z the rim). Singular at r = (0, 0, -1): that direction
is returned as the rim point (s, t) = (1, 1/2).

Debevec angular map (light probes): r = acos(Dz) / (2 pi sqrt(Dx^2 + Dy^2)),
(u, v) = (1/2 + Dx r, 1/2 + Dy r); +z at the centre, -z the rim circle (returned as
(1, 1/2)); +z itself (0/0) is the centre.

Both disc maps are pictures: +x to the right, +y UP, so image row = floor((1 - t) H)
(a photograph of a mirror ball or a light probe reads in unflipped). Their image
coordinates returned by ``*_image_uv`` are (s, 1 - t).
"""

from __future__ import annotations

import numpy as np

from . import checks
from .errors import InputError

FACES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
PROJECTIONS = ("cube", "latlong", "sphere", "angular")
FILTERS = ("nearest", "bilinear", "seamless")

# map_from_world: the lat-long formula above is applied to LATLONG_AXES[name] @ d.
LATLONG_AXES = {
    "y_up": np.eye(3),
    "y_up_mirrored": np.diag([-1.0, 1.0, 1.0]),
    "z_up": np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}

# Per face: (major axis, its sign, sc axis, sc sign, tc axis, tc sign) from the table.
FACE_TABLE = np.array([
    (0, +1, 2, -1, 1, -1),
    (0, -1, 2, +1, 1, -1),
    (1, +1, 0, +1, 2, +1),
    (1, -1, 0, +1, 2, -1),
    (2, +1, 0, +1, 1, -1),
    (2, -1, 0, -1, 1, -1),
])


def float64_directions(directions, name: str = "directions") -> np.ndarray:
    """(..., 3) directions validated (numeric, finite, non-zero) and returned as an (M, 3)
    float64 copy; InputError naming ``name`` otherwise. The device side's counterpart,
    which avoids the float64 copy, is ``envmap_directions.validated_directions``."""
    d = np.asarray(directions)
    if d.dtype.kind not in "fiu":
        raise checks.fail(name, "a numeric (M, 3) array", f"dtype {d.dtype}")
    if d.ndim < 1 or d.shape[-1] != 3:
        raise checks.fail(name, "shape (..., 3)", str(d.shape))
    d = d.reshape(-1, 3).astype(np.float64)
    if not np.all(np.isfinite(d)):
        raise checks.fail(name, "finite values", "NaN or infinity")
    zero = ~np.any(d != 0, axis=1)
    if np.any(zero):
        raise InputError(f"{name}: zero-length direction at index {int(np.argmax(zero))}; "
                         "a direction must be non-zero")
    return d


# Cube maps -----------------------------------------------------------------------------
def cube_face_st(directions):
    """Face index (M,) int, s (M,), t (M,) in [0, 1] of each direction (table above)."""
    d = float64_directions(directions)
    a = np.abs(d)
    isx = (a[:, 0] >= a[:, 1]) & (a[:, 0] >= a[:, 2])
    isy = ~isx & (a[:, 1] >= a[:, 2])
    axis = np.where(isx, 0, np.where(isy, 1, 2))
    neg = d[np.arange(len(d)), axis] < 0
    face = 2 * axis + neg
    row = FACE_TABLE[face]
    idx = np.arange(len(d))
    ma = a[idx, axis]
    sc = row[:, 3] * d[idx, row[:, 2]]
    tc = row[:, 5] * d[idx, row[:, 4]]
    return face, (sc / ma + 1) / 2, (tc / ma + 1) / 2


def cube_direction(face, s, t):
    """Unit direction (M, 3) of face coordinates (s, t) on ``face`` (inverse of cube_face_st)."""
    face = np.asarray(face, np.int64).reshape(-1)
    s = np.asarray(s, np.float64).reshape(-1)
    t = np.asarray(t, np.float64).reshape(-1)
    row = FACE_TABLE[face]
    d = np.zeros((len(face), 3))
    idx = np.arange(len(face))
    d[idx, row[:, 0]] = row[:, 1]
    d[idx, row[:, 2]] = row[:, 3] * (2 * s - 1)
    d[idx, row[:, 4]] = row[:, 5] * (2 * t - 1)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def cube_texel(directions, size: int):
    """(face, row, column) of the texel that nearest filtering reads."""
    face, s, t = cube_face_st(directions)
    col = np.minimum(np.floor(s * size), size - 1).astype(np.int64)
    row = np.minimum(np.floor(t * size), size - 1).astype(np.int64)
    return face, row, col


def cube_texel_direction(face, row, col, size: int):
    """Unit direction through the centre of texel (face, row, column)."""
    row = np.asarray(row, np.float64)
    col = np.asarray(col, np.float64)
    return cube_direction(face, (col + 0.5) / size, (row + 0.5) / size)


def cube_texel_solid_angle(size: int) -> np.ndarray:
    """(N, N) solid angle of each texel of one face (identical on all six faces):
    A(x, y) = atan2(x y, sqrt(x^2 + y^2 + 1)) differenced over the texel's corners."""
    e = np.linspace(-1.0, 1.0, size + 1)
    x, y = np.meshgrid(e, e)
    A = np.arctan2(x * y, np.sqrt(x * x + y * y + 1))
    return A[1:, 1:] - A[1:, :-1] - A[:-1, 1:] + A[:-1, :-1]


def seamless_texel(face, i, j, size: int):
    """ARB_seamless_cube_map addressing of texel column ``i``, row ``j`` of ``face``, with
    i, j in [-1, N]: texels outside the face come from the neighbouring face.

    Exact integer construction: the texel centre in half-texel units is the vector
    N * major + a * sc_axis + b * tc_axis with a = 2i + 1 - N, b = 2j + 1 - N. A texel one
    past an edge has |a| (or |b|) = N + 1; clamping that component to N and stepping the old
    major component in to N - 1 lands on the centre of the neighbour's edge texel, whose face
    is then the new (unique) major axis. Returns (face, i, j, corner): corner is True where
    both i and j are outside (no such texel; the caller averages the other three).
    """
    face = np.asarray(face, np.int64)
    i = np.asarray(i, np.int64)
    j = np.asarray(j, np.int64)
    n = int(size)
    a, b = 2 * i + 1 - n, 2 * j + 1 - n
    out_i, out_j = (i < 0) | (i >= n), (j < 0) | (j >= n)
    corner = out_i & out_j
    row = FACE_TABLE[face]
    shape = np.broadcast(face, i, j).shape
    v = np.zeros(shape + (3,), np.int64)
    ma = np.where(out_i | out_j, n - 1, n)
    np.put_along_axis(v, row[..., 0:1], (row[..., 1] * ma)[..., None], axis=-1)
    np.put_along_axis(v, row[..., 2:3], (row[..., 3] * np.clip(a, -n, n))[..., None], axis=-1)
    np.put_along_axis(v, row[..., 4:5], (row[..., 5] * np.clip(b, -n, n))[..., None], axis=-1)
    av = np.abs(v)
    isx = (av[..., 0] >= av[..., 1]) & (av[..., 0] >= av[..., 2])
    isy = ~isx & (av[..., 1] >= av[..., 2])
    axis = np.where(isx, 0, np.where(isy, 1, 2))
    neg = np.take_along_axis(v, axis[..., None], -1)[..., 0] < 0
    f2 = 2 * axis + neg
    r2 = FACE_TABLE[f2]
    sc = r2[..., 3] * np.take_along_axis(v, r2[..., 2:3], -1)[..., 0]
    tc = r2[..., 5] * np.take_along_axis(v, r2[..., 4:5], -1)[..., 0]
    i2 = np.clip((sc + n - 1) // 2, 0, n - 1)
    j2 = np.clip((tc + n - 1) // 2, 0, n - 1)
    return f2, i2, j2, corner


def sample_cube(cube, directions, filter: str = "seamless") -> np.ndarray:
    """Sample a planar (C, 6, N, N) cube (float) by directions: (M, C) float64.

    nearest: texel (floor(t N), floor(s N)). bilinear: GL LINEAR with each face clamped
    to its edge (seams show). seamless: ARB_seamless_cube_map (``seamless_texel``; at a
    corner the missing fourth texel is the average of the other three).
    """
    cube = np.asarray(cube, np.float64)
    n = cube.shape[-1]
    face, s, t = cube_face_st(directions)
    flat = cube.reshape(cube.shape[0], -1)
    if filter == "nearest":
        col = np.minimum(np.floor(s * n), n - 1).astype(np.int64)
        row = np.minimum(np.floor(t * n), n - 1).astype(np.int64)
        return flat[:, (face * n + row) * n + col].T
    if filter not in FILTERS:
        checks.choice("filter", filter, FILTERS)
    u, v = s * n - 0.5, t * n - 0.5
    i0, j0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    fu, fv = u - i0, v - j0
    taps = [(0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)), (0, 1, (1 - fu) * fv), (1, 1, fu * fv)]
    addr, weight, corner = [], [], []
    for di, dj, w in taps:
        i, j = i0 + di, j0 + dj
        if filter == "bilinear":
            f2, i2, j2, c = face, np.clip(i, 0, n - 1), np.clip(j, 0, n - 1), np.zeros(len(face), bool)
        else:
            f2, i2, j2, c = seamless_texel(face, i, j, n)
        addr.append((f2 * n + j2) * n + i2)
        weight.append(w)
        corner.append(c)
    W = np.stack(weight)
    C = np.stack(corner)
    # the missing corner texel is the mean of the other three: spread its weight over them
    missing = np.sum(W * C, axis=0)
    W = np.where(C, 0.0, W + missing / 3)
    return sum(flat[:, addr[k]] * W[k] for k in range(4)).T


# Mipmaps -------------------------------------------------------------------------------
def cube_mipmaps(cube) -> list:
    """The mip pyramid of a planar (C, 6, N, N) cube as float64 arrays, level 0 first:
    each level averages 2x2 blocks of the one above per face, each texel weighted by its
    solid angle (``cube_texel_solid_angle``), so every level keeps the integral over each
    block's solid angle. Blocks never straddle a face edge (N even), so the faces stay
    separate and seamless sampling of each level reads its neighbours from the padded ring.
    The pyramid stops at a face size of 1 or at the first odd size."""
    lev = [np.asarray(cube, np.float64)]
    while lev[-1].shape[-1] > 1 and lev[-1].shape[-1] % 2 == 0:
        a = lev[-1]
        n = a.shape[-1]
        w = cube_texel_solid_angle(n)
        c = a.shape[0]
        num = (a * w).reshape(c, 6, n // 2, 2, n // 2, 2).sum(axis=(3, 5))
        den = w.reshape(n // 2, 2, n // 2, 2).sum(axis=(1, 3))
        lev.append(num / den)
    return lev


def cube_lambda(directions, footprint, size: int, levels: int, bias: float = 0.0):
    """Level of detail lambda (M,) of lookups along ``directions`` with angular footprints
    ``footprint`` (radians): after face selection, with face coordinates a = 2s - 1,
    b = 2t - 1, rho = footprint (N / 2) (1 + a^2 + b^2) level-0 texels (the radial axis of
    the footprint's image on the face plane, the larger one), lambda = log2(rho) + bias
    clamped to [0, levels - 1]. Equal on both sides of a face edge."""
    _, s, t = cube_face_st(directions)
    a, b = 2 * s - 1, 2 * t - 1
    rho = np.asarray(footprint, np.float64).reshape(-1) * size / 2 * (1 + a * a + b * b)
    lam = np.log2(np.maximum(rho, 1e-30)) + bias
    return np.clip(lam, 0, levels - 1)


def sample_cube_trilinear(levels, directions, footprint, filter: str = "seamless",
                          bias: float = 0.0) -> np.ndarray:
    """Trilinear lookup (M, C) in a pyramid (``cube_mipmaps``): ``filter`` within levels
    floor(lambda) and floor(lambda) + 1, mixed linearly (lambda = ``cube_lambda``)."""
    n = levels[0].shape[-1]
    d = float64_directions(directions)
    lam = cube_lambda(d, footprint, n, len(levels), bias)
    l0 = np.floor(lam).astype(np.int64)
    l1 = np.minimum(l0 + 1, len(levels) - 1)
    f = (lam - l0)[:, None]
    out = np.zeros((len(d), levels[0].shape[0]))
    for l in np.unique(np.concatenate([l0, l1])):
        v = sample_cube(levels[l], d, filter)
        out += v * (np.where(l0 == l, 1 - f[:, 0], 0) + np.where(l1 == l, f[:, 0], 0))[:, None]
    return out


def phong_prefilter(cube, exponent: float, size: int) -> np.ndarray:
    """A (C, 6, size, size) cube of the Phong lobe convolution of a planar (C, 6, N, N)
    cube: out(d) = sum_w L(w) max(d.w, 0)^e dw / sum_w max(d.w, 0)^e dw over every texel w
    of the source (dw its solid angle), d the output texel centre. Brute force, float64."""
    cube = np.asarray(cube, np.float64)
    c, _, n, _ = cube.shape
    src = cube_texel_direction(*np.unravel_index(np.arange(6 * n * n), (6, n, n)), n)
    dw = np.tile(cube_texel_solid_angle(n).reshape(-1), 6)
    vals = cube.reshape(c, -1).T * dw[:, None]
    dst = cube_texel_direction(*np.unravel_index(np.arange(6 * size * size), (6, size, size)), size)
    out = np.empty((len(dst), c))
    for k in range(0, len(dst), 256):
        w = np.maximum(dst[k:k + 256] @ src.T, 0.0) ** exponent
        out[k:k + 256] = (w @ vals) / (w @ dw)[:, None]
    return np.moveaxis(out.reshape(6, size, size, c), -1, 0)


# Reflection and refraction ---------------------------------------------------------------
def reflect(normals, view):
    """r = 2 (n.v) n - v for unit normals n and unit view directions v (towards the eye),
    both (M, 3); n is normalised here."""
    n = np.asarray(normals, np.float64)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    v = np.asarray(view, np.float64)
    return 2 * np.sum(n * v, axis=-1, keepdims=True) * n - v


def refract(normals, view, ior: float):
    """Snell refraction of the view ray at one interface with relative index ``ior``
    (inside over outside). Returns (t (M, 3), F (M,), tir (M,) bool): the transmitted unit
    direction (the reflection where ``tir``), Schlick's Fresnel reflectance
    F = F0 + (1 - F0) (1 - cos)^5, F0 = ((ior - 1)/(ior + 1))^2, cos on the less dense
    side, and F = 1 under total internal reflection. Rays arriving from inside (n.v < 0)
    see the flipped normal and eta = ior."""
    n = np.asarray(normals, np.float64)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    v = np.asarray(view, np.float64)
    c = np.sum(n * v, axis=-1)
    inside = c < 0
    eta = np.where(inside, ior, 1.0 / ior)
    n = np.where(inside[:, None], -n, n)
    c = np.abs(c)
    k = 1 - eta ** 2 * (1 - c ** 2)
    tir = k < 0
    ct = np.sqrt(np.maximum(k, 0))
    t = (eta * c - ct)[:, None] * n - eta[:, None] * v
    r = 2 * c[:, None] * n - v
    f0 = ((ior - 1) / (ior + 1)) ** 2
    cf = np.where(eta > 1, ct, c)
    F = np.where(tir, 1.0, f0 + (1 - f0) * (1 - cf) ** 5)
    return np.where(tir[:, None], r, t), F, tir


def box_project(points, directions, lo, hi, capture):
    """Parallax-corrected lookup direction: q - capture, with q = p + t d where the ray
    from ``points`` along ``directions`` leaves the box [lo, hi] (points inside it)."""
    p = np.asarray(points, np.float64)
    d = np.asarray(directions, np.float64)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d >= 0, hi - p, lo - p) / d
    t = np.where(np.abs(d) > 1e-20, t, np.inf).min(axis=-1)
    return p + np.maximum(t, 0)[:, None] * d - np.asarray(capture, np.float64)


# Lat-long ------------------------------------------------------------------------------
def _axes(axes: str) -> np.ndarray:
    checks.choice("latlong_axes", axes, tuple(LATLONG_AXES))
    return LATLONG_AXES[axes]


def latlong_uv(directions, axes: str = "y_up"):
    """Image coordinates (u, v) in [0, 1] of directions in a lat-long map (u right, v down)."""
    d = float64_directions(directions) @ _axes(axes).T
    x, y, z = d.T
    u = 0.5 + np.arctan2(x, z) / (2 * np.pi)
    v = 0.5 - np.arctan2(y, np.hypot(x, z)) / np.pi
    return u, v


def latlong_direction(u, v, axes: str = "y_up"):
    """Unit directions (M, 3) of lat-long image coordinates (inverse of latlong_uv)."""
    phi = 2 * np.pi * (np.asarray(u, np.float64).reshape(-1) - 0.5)
    lat = np.pi * (0.5 - np.asarray(v, np.float64).reshape(-1))
    d = np.stack([np.cos(lat) * np.sin(phi), np.sin(lat), np.cos(lat) * np.cos(phi)], axis=1)
    return d @ _axes(axes)


# Disc maps -----------------------------------------------------------------------------
def sphere_map_st(directions):
    """GL SPHERE_MAP (s, t) of reflection vectors; (0, 0, -1) is returned as (1, 1/2)."""
    d = float64_directions(directions)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    x, y, z = d.T
    m = 2 * np.sqrt(x * x + y * y + (z + 1) ** 2)
    sing = m < 1e-12
    ms = np.where(sing, 1.0, m)
    return np.where(sing, 1.0, x / ms + 0.5), np.where(sing, 0.5, y / ms + 0.5)


def sphere_map_direction(s, t):
    """Reflection vector of sphere-map (s, t): the view ray (0, 0, -1) reflected about the
    ball's normal n = (a, b, sqrt(1 - a^2 - b^2)), (a, b) = (2s - 1, 2t - 1); outside the
    disc (a, b) is pulled onto the rim."""
    a = 2 * np.asarray(s, np.float64).reshape(-1) - 1
    b = 2 * np.asarray(t, np.float64).reshape(-1) - 1
    rho = np.hypot(a, b)
    scale = np.where(rho > 1, 1 / np.maximum(rho, 1e-300), 1.0)
    a, b = a * scale, b * scale
    nz = np.sqrt(np.maximum(1 - a * a - b * b, 0))
    return np.stack([2 * nz * a, 2 * nz * b, 2 * nz * nz - 1], axis=1)


def angular_uv(directions):
    """Debevec angular-map (u, v); +z the centre, -z returned as the rim point (1, 1/2)."""
    d = float64_directions(directions)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    x, y, z = d.T
    rho = np.hypot(x, y)
    theta = np.arctan2(rho, z)          # acos(z), accurate near both poles
    sing = rho < 1e-300
    r = theta / (2 * np.pi * np.where(sing, 1.0, rho))
    back = sing & (z < 0)
    return np.where(back, 1.0, 0.5 + x * r * ~sing), np.where(back, 0.5, 0.5 + y * r * ~sing)


def angular_direction(u, v):
    """Unit direction of angular-map (u, v): radius rho = |(2u - 1, 2v - 1)| is the angle
    from +z over pi; outside the disc rho is clamped to 1 (-z)."""
    a = 2 * np.asarray(u, np.float64).reshape(-1) - 1
    b = 2 * np.asarray(v, np.float64).reshape(-1) - 1
    rho = np.hypot(a, b)
    theta = np.pi * np.minimum(rho, 1.0)
    k = np.where(rho > 0, np.sin(theta) / np.where(rho > 0, rho, 1.0), np.pi)
    return np.stack([a * k, b * k, np.cos(theta)], axis=1)


def image_uv(projection: str, directions, axes: str = "y_up"):
    """Image coordinates (u right, v down, in [0, 1]) of directions in a 2D map."""
    if projection == "latlong":
        return latlong_uv(directions, axes)
    if projection == "sphere":
        s, t = sphere_map_st(directions)
    elif projection == "angular":
        s, t = angular_uv(directions)
    else:
        raise checks.fail("projection", "latlong, sphere or angular", repr(projection))
    return s, 1 - t


def image_direction(projection: str, u, v, axes: str = "y_up"):
    """Inverse of ``image_uv``."""
    if projection == "latlong":
        return latlong_direction(u, v, axes)
    t = 1 - np.asarray(v, np.float64)
    if projection == "sphere":
        return sphere_map_direction(u, t)
    if projection == "angular":
        return angular_direction(u, t)
    raise checks.fail("projection", "latlong, sphere or angular", repr(projection))


def sample_image(image, projection: str, directions, filter: str = "bilinear",
                 axes: str = "y_up") -> np.ndarray:
    """Sample a planar (C, H, W) map by directions: (M, C) float64. Lat-long wraps in u and
    clamps in v; the disc maps clamp. ``seamless`` means bilinear here."""
    img = np.asarray(image, np.float64)
    c, h, w = img.shape
    u, v = image_uv(projection, directions, axes)
    flat = img.reshape(c, -1)
    wrap = projection == "latlong"
    if filter == "nearest":
        col = np.floor(u * w).astype(np.int64)
        col = col % w if wrap else np.clip(col, 0, w - 1)
        row = np.clip(np.floor(v * h).astype(np.int64), 0, h - 1)
        return flat[:, row * w + col].T
    x, y = u * w - 0.5, v * h - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0

    def cols(i):
        return i % w if wrap else np.clip(i, 0, w - 1)

    r0, r1 = np.clip(y0, 0, h - 1) * w, np.clip(y0 + 1, 0, h - 1) * w
    c0, c1 = cols(x0), cols(x0 + 1)
    top = flat[:, r0 + c0] * (1 - fx) + flat[:, r0 + c1] * fx
    bot = flat[:, r1 + c0] * (1 - fx) + flat[:, r1 + c1] * fx
    return (top * (1 - fy) + bot * fy).T


def sample(projection: str, data, directions, filter: str = "seamless", axes: str = "y_up"):
    """Dispatch: planar cube (C, 6, N, N) or planar image (C, H, W)."""
    if projection == "cube":
        return sample_cube(data, directions, filter)
    return sample_image(data, projection, directions, filter, axes)


# The old name, kept importable for callers (deprecated: it was one of two different
# functions called check_directions; ``cltex.envmap.check_directions`` is the device-side one)
check_directions = float64_directions
