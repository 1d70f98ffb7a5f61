"""float64 NumPy pieces of image-based lighting: every texel of an environment as a
quadrature node (direction, exact solid angle), real spherical harmonics of any order,
the Ramamoorthi-Hanrahan cosine-lobe factors A_l, and the exact cosine convolution.

Conventions
-----------
* Directions: an environment's texel directions are in the ENVIRONMENT's frame (+Y up,
  cltex/envmap_reference.py). A ``frame`` (3x3 rotation, default identity) maps world
  vectors to it: d_env = frame @ w (the renderer passes ``render.ENV_FROM_WORLD``, world +Z
  up). Everything returned here is a function of the WORLD direction w = frame.T @ d_env.
* Solid angles, exact per texel: a cube's from ``envmap_reference.cube_texel_solid_angle``
  (the same on all six faces); a lat-long's row band (2 pi / W)(sin lat_top - sin lat_bottom),
  which sums to 4 pi to rounding. Sphere and angular maps are converted to a cube first
  (``envmap.to_cube``, face size ceil(D / 2) for a D x D disc, solid-angle supersampled):
  their texels' solid angles are not one closed form.
* Real SH, no Condon-Shortley phase, index l^2 + l + m, polar axis +Z of the world frame:
  Y_l0 = K_l0 P_l^0(z), Y_lm = sqrt 2 K_lm P_l^m(z) cos(m phi), Y_l,-m = sqrt 2 K_lm
  P_l^m(z) sin(m phi), K_lm = sqrt((2l + 1)/(4 pi) (l - m)!/(l + m)!), computed as
  P_l^m / sin^m theta (a polynomial in z) times Re / Im (x + i y)^m: no trig, no pole.
  So Y_00 = 0.282095, (Y_1-1, Y_10, Y_11) = 0.488603 (y, z, x), Y_22 = 0.546274 (x^2 - y^2):
  Ramamoorthi and Hanrahan 2001, "An Efficient Representation for Irradiance
  Environment Maps", eq. 3.
* A_l (their eq. 8): A_0 = pi, A_1 = 2 pi / 3, A_l = 0 for odd l > 1, and for even l
  A_l = 2 pi (-1)^(l/2 - 1) / ((l + 2)(l - 1)) * l! / (2^l ((l/2)!)^2)  (A_2 = pi / 4,
  A_4 = -pi / 24). Irradiance E(n) = sum_l A_l sum_m L_lm Y_lm(n).
* The reference E(n) = sum over every texel of L max(n . w, 0) dOmega: midpoint
  quadrature of the texel-constant environment, exact up to the clamped cosine's variation
  across one texel.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from . import checks
from . import envmap_reference as ref
from .envmap_maps import EnvMap, require_env, texel_directions
from .errors import InputError

MAX_ORDER = 8                 # highest SH order l the API takes (81 coefficients)
LUMA = (0.2126, 0.7152, 0.0722)   # Rec. 709 luminance of linear RGB
CHUNK = 1 << 16               # texels per chunk of the SH projection
REF_ELEMENTS = 1 << 22        # normal x texel products per chunk of the reference


# Argument checks -------------------------------------------------------------------
def check_order(order) -> int:
    return checks.integer("order", order, 0, MAX_ORDER)


def check_frame(frame) -> np.ndarray:
    """``frame`` as a float64 3x3 rotation (identity for None)."""
    if frame is None:
        return np.eye(3)
    f = checks.array("frame", frame, ndim=2).astype(np.float64)
    if f.shape != (3, 3):
        raise checks.fail("frame", "a 3x3 rotation", f"shape {f.shape}")
    if np.abs(f @ f.T - np.eye(3)).max() > 1e-6:
        raise checks.fail("frame", "an orthonormal 3x3 matrix (world to environment)",
                          "a matrix with frame @ frame.T != I")
    return f


def check_normals(normals, name: str = "normals") -> np.ndarray:
    """(N, 3) unit float64 normals: checked (finite, non-zero) and normalised."""
    n = checks.array(name, normals, ndim=2, last=3).astype(np.float64)
    length = np.sqrt(np.einsum("ij,ij->i", n, n))
    if len(n) and length.min() == 0:
        raise InputError(f"{name}: zero-length normal at index {int(np.argmin(length))}; "
                         "a normal must be non-zero")
    return n / length[:, None]


def check_coefs(coefs, name: str = "coefs") -> tuple[np.ndarray, int]:
    """((L + 1)^2, C) float64 SH coefficients and their order L."""
    c = checks.array(name, coefs, ndim=2).astype(np.float64)
    order = math.isqrt(c.shape[0]) - 1
    if (order + 1) ** 2 != c.shape[0] or order > MAX_ORDER:
        raise checks.fail(name, f"shape ((L + 1)^2, C) with L in 0..{MAX_ORDER}", f"shape {c.shape}")
    return c, order


# Quadrature nodes of an environment --------------------------------------------------
def disc_to_cube(env: EnvMap) -> EnvMap:
    """A sphere or angular map as a cube (face size ceil(D / 2)); cubes and lat-longs as they are."""
    if env.projection in ("cube", "latlong"):
        return env
    from .envmap_convert import to_cube

    return to_cube(env, max(4, -(-env.size // 2)))


@lru_cache(maxsize=4)
def _nodes(projection: str, size: int, axes: str):
    dirs = texel_directions(projection, size, axes).reshape(-1, 3)
    if projection == "cube":
        omega = np.tile(ref.cube_texel_solid_angle(size).reshape(-1), 6)
    else:
        h, w = size, 2 * size
        sin_edge = np.sin(np.pi * (0.5 - np.arange(h + 1) / h))
        omega = np.repeat((2 * np.pi / w) * (sin_edge[:-1] - sin_edge[1:]), w)
    dirs.setflags(write=False)
    omega.setflags(write=False)
    return dirs, omega


def texel_nodes(env: EnvMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(dirs (M, 3) env-frame unit texel centres, omega (M,) solid angles, values (M, C)
    float32 view) of a cube or lat-long ``env`` (disc maps: ``disc_to_cube`` first), in
    the order of ``env.data.reshape(C, -1)``. dirs and omega are cached per grid."""
    if env.projection not in ("cube", "latlong"):
        raise checks.fail("env", "a cube or lat-long map (convert disc maps first)", env.projection)
    dirs, omega = _nodes(env.projection, env.size, env.latlong_axes)
    return dirs, omega, env.data.reshape(env.channels, -1).T


def luminance(values: np.ndarray) -> np.ndarray:
    """(M,) Rec. 709 luminance of (M, C) linear values (C < 3: the first channel)."""
    if values.shape[1] < 3:
        return np.asarray(values[:, 0], np.float64)
    return values[:, :3].astype(np.float64) @ np.array(LUMA)


# Spherical harmonics ----------------------------------------------------------------------
def sh_index(l: int, m: int) -> int:
    return l * l + l + m


def sh_basis(order: int, w: np.ndarray) -> np.ndarray:
    """((order + 1)^2, M) float64 real SH of unit directions w (M, 3) (module docstring)."""
    x, y, z = w[:, 0], w[:, 1], w[:, 2]
    out = np.empty(((order + 1) ** 2, len(w)))
    cm, sm = np.ones_like(x), np.zeros_like(x)         # Re, Im (x + i y)^m
    pmm = np.ones_like(x)                              # P_m^m / sin^m = (2m - 1)!!
    for m in range(order + 1):
        if m:
            cm, sm = x * cm - y * sm, x * sm + y * cm
            pmm = pmm * (2 * m - 1)
        p_prev, p = None, pmm
        for l in range(m, order + 1):
            if l == m + 1:
                p_prev, p = p, z * (2 * m + 1) * pmm
            elif l > m + 1:
                p_prev, p = p, ((2 * l - 1) * z * p - (l + m - 1) * p_prev) / (l - m)
            k = math.sqrt((2 * l + 1) / (4 * math.pi) * math.factorial(l - m) / math.factorial(l + m))
            if m == 0:
                out[sh_index(l, 0)] = k * p
            else:
                out[sh_index(l, m)] = math.sqrt(2) * k * p * cm
                out[sh_index(l, -m)] = math.sqrt(2) * k * p * sm
    return out


def cosine_lobe(l: int) -> float:
    """A_l of Ramamoorthi-Hanrahan eq. 8 (module docstring)."""
    if l == 0:
        return math.pi
    if l == 1:
        return 2 * math.pi / 3
    if l % 2:
        return 0.0
    h = l // 2
    return (2 * math.pi * (-1) ** (h - 1) / ((l + 2) * (l - 1))
            * math.factorial(l) / (2 ** l * math.factorial(h) ** 2))


def project_nodes(dirs, omega, values, order: int, frame: np.ndarray) -> np.ndarray:
    """((order + 1)^2, C) sum over nodes of L Y_lm(frame.T d) dOmega, chunked."""
    out = np.zeros(((order + 1) ** 2, values.shape[1]))
    for s in range(0, len(dirs), CHUNK):
        w = dirs[s:s + CHUNK] @ frame                  # rows: frame.T @ d
        weighted = values[s:s + CHUNK].astype(np.float64) * omega[s:s + CHUNK, None]
        out += sh_basis(order, w) @ weighted
    return out


# The exact cosine convolution -----------------------------------------------------------
def convolve_nodes(dirs, omega_values, normals_env) -> np.ndarray:
    """(N, C) sum over nodes of omega_values max(n . d, 0), normals in the nodes' frame,
    chunked to REF_ELEMENTS products at a time."""
    out = np.empty((len(normals_env), omega_values.shape[1]))
    step = max(1, REF_ELEMENTS // max(len(dirs), 1))
    for s in range(0, len(normals_env), step):
        cos = normals_env[s:s + step] @ dirs.T
        np.maximum(cos, 0.0, out=cos)
        out[s:s + step] = cos @ omega_values
    return out


def irradiance_reference(env: EnvMap, normals, frame=None) -> np.ndarray:
    """(N, C) float64 E(n) = sum over every texel of L max(n . w, 0) dOmega for world unit
    ``normals`` (N, 3) (normalised here), w = frame.T d the texel's world direction."""
    env = disc_to_cube(require_env(env))
    f = check_frame(frame)
    n = check_normals(normals)
    dirs, omega, values = texel_nodes(env)
    return convolve_nodes(dirs, values.astype(np.float64) * omega[:, None], n @ f.T)


@lru_cache(maxsize=4)
def _bins(projection: str, size: int, axes: str, bins: int) -> np.ndarray:
    """The flat texel index of a bins^2 cube holding each texel centre of the grid."""
    face, row, col = ref.cube_texel(_nodes(projection, size, axes)[0], bins)
    b = (face * bins + row) * bins + col
    b.setflags(write=False)
    return b


def binned_nodes(env: EnvMap, bins: int):
    """The texels of ``env`` gathered into the texels of a ``bins``^2 cube: (dirs (K, 3),
    omega_values (K, C)): each bin's integral of L dOmega exactly, at the unit direction of
    its luminance-weighted first moment sum(Y dOmega d) (its solid-angle centroid where Y
    is 0), so a sun inside a bin keeps its own direction. Empty bins are dropped."""
    dirs, omega, values = texel_nodes(env)
    if env.projection == "cube" and env.size <= bins:
        return dirs, values.astype(np.float64) * omega[:, None]
    b = _bins(env.projection, env.size, env.latlong_axes, bins)
    k = 6 * bins * bins
    ov = np.stack([np.bincount(b, values[:, c] * omega, k) for c in range(values.shape[1])], 1)
    y = np.maximum(luminance(values), 0) * omega + 1e-12 * omega
    mom = np.stack([np.bincount(b, y * dirs[:, i], k) for i in range(3)], 1)
    keep = np.bincount(b, minlength=k) > 0
    mom = mom[keep]
    return mom / np.linalg.norm(mom, axis=1, keepdims=True), ov[keep]
