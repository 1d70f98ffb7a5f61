"""The texture functions of ``cltex.bake`` (arrays in, arrays out), on a uv G-buffer
(``raster.uv_gbuffer``): albedo, noise height and tangent-space normal maps, the
tangent frame and its inverse, and how a noise value is stored in a PNG.

Texels off the mask (outside the uv islands and their margin) hold 0 (albedo, height)
or ``FLAT_NORMAL`` (normal maps). Calls into the device are made under the runtime's
lock (``device_lock``), so bake workers on several threads can share one runtime.
"""

from __future__ import annotations

import numpy as np

from . import checks
from .color import noise_to_unit, srgb_to_linear
from .scene import PRIMITIVES, NoiseSpec

__all__ = ["ALBEDO_SOURCES", "FLAT_NORMAL", "KERNEL_FILE", "albedo_texture", "device_lock",
           "encode_levels", "from_tangent_space",
           "height_texture", "job_mesh", "normal_texture", "tangent_frame", "tangent_space",
           "value_encoding"]

FLAT_NORMAL = (0.5, 0.5, 1.0)
KERNEL_FILE = "bake.cl"            # the tangent-space and level kernels
ALBEDO_SOURCES = ("constant", "noise", "image")


def device_lock(runtime=None):
    """The lock that serialises device calls on one runtime: ``Runtime.lock`` (an RLock),
    the one ``cltex.device.enqueue`` takes. Kernel objects are cached and shared, and two
    threads setting the arguments of one kernel race. ``runtime``: a ``Runtime``, a device
    spec or None (the default runtime)."""
    from .runtime import resolve

    return resolve(runtime).lock


def job_mesh(spec):
    """The mesh of a ``JobSpec``, placed in world space as a scene object with the same
    keys (mesh, uv_projection, translate, rotate, scale) is placed."""
    from . import mesh as meshes
    from .render import object_mesh, transform_matrix
    from .scene import ObjectSpec

    obj = ObjectSpec(mesh=spec.mesh, translate=spec.translate, rotate=spec.rotate,
                     scale=spec.scale)
    if spec.mesh in PRIMITIVES:
        return object_mesh(obj)
    return meshes.load_mesh(spec.mesh, spec.uv_projection).transformed(transform_matrix(obj))


def _hit(gbuffer):
    """The texels on the mask as an index into the flattened (H W, ...) channels: a slice
    of all of them where every texel is (no gather: a sphere's layout), else a bool mask.
    None where none is."""
    hit = (gbuffer.mask > 0.5).reshape(-1)
    if hit.all():
        return slice(None)
    return hit if hit.any() else None


def _flat(a):
    return a.reshape((-1,) + a.shape[2:])


def _points(gbuffer, hit, space):
    return _flat(gbuffer.position if space == "position" else gbuffer.uv)[hit]


def _image_albedo(image, uv) -> np.ndarray:
    """``image`` (h, w[, C]) sRGB in [0, 1] sampled bilinearly (repeat) at ``uv`` (M, 2),
    filtered in sRGB, then decoded: (M, 3) float64 linear RGB."""
    from .bump import sample

    img = np.asarray(image, np.float32)
    img = img[..., None] if img.ndim == 2 else img[..., :3]
    uv = uv.astype(np.float64)
    rgb = np.stack([sample(img[..., min(c, img.shape[2] - 1)], uv[:, 0], uv[:, 1])
                    for c in range(3)], -1)
    return srgb_to_linear(rgb)


def albedo_texture(gbuffer, *, source="constant", color=(0.8, 0.8, 0.8),
                   colors=((0.2, 0.2, 0.2), (0.9, 0.9, 0.9)), noise=None, space="position",
                   image=None, runtime=None) -> np.ndarray:
    """Linear RGB albedo per texel of a uv G-buffer: (H, W, 3) float32, 0 where mask is 0.

    source "constant": ``color``; "noise": ``render.material_albedo`` of a material with
    ``albedo_noise=noise`` (a ``scene.NoiseSpec``) and ``albedo_colors=colors``, at the
    world position (``space="position"``) or at uv; "image": ``image`` ((h, w[, C]) sRGB
    values in [0, 1]) sampled bilinearly with repeat at the texel's uv, filtered in sRGB
    and then decoded (as the shading kernel samples an sRGB texture)."""
    from .render import material_albedo
    from .runtime import resolve
    from .scene import MaterialSpec

    hit = _hit(gbuffer)
    full = isinstance(hit, slice)
    out = (np.empty if full else np.zeros)(gbuffer.shape + (3,), np.float32)
    if hit is None:
        return out
    flat = _flat(out)
    if source == "constant":
        flat[hit] = np.asarray(color, np.float32)
    elif source == "noise":
        mat = MaterialSpec(albedo_noise=noise if noise is not None else NoiseSpec(),
                           albedo_colors=tuple(tuple(c) for c in colors))
        pts = _points(gbuffer, hit, space)
        with device_lock(runtime):
            flat[hit] = material_albedo(mat, pts, resolve(runtime))
    elif source == "image":
        flat[hit] = _image_albedo(image, _flat(gbuffer.uv)[hit])
    else:
        checks.choice("source", source, ALBEDO_SOURCES)       # raises: not a source
    return out


def height_texture(gbuffer, noise=None, *, space="position", runtime=None) -> np.ndarray:
    """The noise value h = N(p) per texel of a uv G-buffer: (H, W) float32, 0 off the mask.
    ``noise``: a ``scene.NoiseSpec``; p the world position or the uv (``space``)."""
    from .noise import noise_at
    from .render import noise_settings
    from .runtime import resolve

    hit = _hit(gbuffer)
    out = np.zeros(gbuffer.shape, np.float32)
    if hit is not None:
        with device_lock(runtime):
            out.reshape(-1)[hit] = noise_at(_points(gbuffer, hit, space),
                                noise_settings(noise or NoiseSpec()), runtime=resolve(runtime))
    return out


def tangent_frame(gbuffer):
    """Per texel the orthonormal frame (T, B, N), each (H, W, 3) float64:
    T = normalize(p_u - (p_u . N) N), B = sigma N x T with sigma = sign((p_u x p_v) . N)
    (-1 on mirrored uv islands), so B points along p_v. Where p_u vanishes T is any unit
    vector perpendicular to N."""
    N = np.asarray(gbuffer.normal, np.float64)
    pu = np.asarray(gbuffer.p_u, np.float64)
    pv = np.asarray(gbuffer.p_v, np.float64)
    T = pu - np.sum(pu * N, -1, keepdims=True) * N
    ln = np.linalg.norm(T, axis=-1, keepdims=True)
    alt = np.where(np.abs(N[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    alt = alt - np.sum(alt * N, -1, keepdims=True) * N
    alt /= np.maximum(np.linalg.norm(alt, axis=-1, keepdims=True), 1e-300)
    T = np.where(ln > 1e-12, T / np.maximum(ln, 1e-300), alt)
    sigma = np.where(np.sum(np.cross(pu, pv) * N, -1, keepdims=True) < 0, -1.0, 1.0)
    B = sigma * np.cross(N, T)
    return T, B, N


def tangent_space(gbuffer, normals, *, green: str = "opengl") -> np.ndarray:
    """World-space unit ``normals`` (H, W, 3) to tangent space on ``gbuffer``'s frame
    (``tangent_frame``): c = (n.T, s n.B, n.N), s = 1 for OpenGL green, -1 for DirectX.
    Inverse: ``from_tangent_space``. (H, W, 3) float64 in [-1, 1]."""
    T, B, N = tangent_frame(gbuffer)
    n = np.asarray(normals, np.float64)
    s = -1.0 if green == "directx" else 1.0
    return np.stack([np.sum(n * T, -1), s * np.sum(n * B, -1), np.sum(n * N, -1)], -1)


def from_tangent_space(gbuffer, tangent, *, green: str = "opengl") -> np.ndarray:
    """Tangent-space vectors (H, W, 3) (e.g. 2 RGB - 1 of a normal map) back to world space
    on ``gbuffer``'s frame, normalised: the inverse of ``tangent_space``."""
    T, B, N = tangent_frame(gbuffer)
    c = np.asarray(tangent, np.float64)
    s = -1.0 if green == "directx" else 1.0
    n = c[..., :1] * T + s * c[..., 1:2] * B + c[..., 2:3] * N
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)


def normal_texture(gbuffer, noise=None, *, strength: float = 0.01, space="position",
                   green: str = "opengl", mikk=None, runtime=None) -> np.ndarray:
    """Tangent-space normal map of a noise height over a uv G-buffer: (H, W, 3) float32 RGB
    in [0, 1], (0.5, 0.5, 1) off the mask. n' = ``bump.perturb_normals`` with
    ``NoiseHeight(noise, space)`` (analytic derivatives, strength in world units per unit of
    height), computed on the device in float32, written in

    * the texel's MikkTSpace frame where ``mikk`` = (mesh, faces (H W,), bary (H W, 3))
      gives the mesh the G-buffer was made of and each texel's face and barycentrics
      (what ``cltex bake`` writes, and glTF, Blender and cltex's renderer read:
      kernels/bake.cl ``bake_mikk_rgb``; reference ``mikktspace.from_world``);
    * else the G-buffer's own frame, RGB = (``tangent_space``(n') + 1) / 2 (a G-buffer
      without its mesh: ``bake_tangent_rgb``; ``tangent_space`` is its reference)."""
    from . import device
    from .bump import NoiseHeight, perturb_normals
    from .gbuffer_device import device_gbuffer
    from .render import noise_settings
    from .runtime import resolve

    checks.choice("green", green, ("opengl", "directx"))
    out = np.empty(gbuffer.shape + (3,), np.float32)
    if not (gbuffer.mask > 0.5).any():
        out[:] = FLAT_NORMAL
        return out
    height = NoiseHeight(noise_settings(noise or NoiseSpec()), space=space)
    rt = resolve(runtime)
    with device_lock(rt):
        n = perturb_normals(gbuffer, height, strength=strength, scheme="analytic", runtime=rt,
                            planar=True)
        planes = np.ascontiguousarray(np.moveaxis(n, -1, 0))   # its (3, H, W) storage: no copy
        dg = device_gbuffer(rt, gbuffer)                        # the one it uploaded
        nb, ob = device.host_buffer(rt, planes), device.host_buffer(rt, out, write=True)
        npix = out.shape[0] * out.shape[1]
        s = np.float32(-1.0 if green == "directx" else 1.0)
        if mikk is None:
            kern = rt.kernel(KERNEL_FILE, "bake_tangent_rgb")
            args = (dg.buf, np.int32(dg.pad), np.int32(npix), nb, s, ob)
        else:
            from .mikktspace import frames_buffer

            mesh, faces, bary = mikk
            fb = rt.to_device(np.ascontiguousarray(faces, np.int32).reshape(npix))
            bb = rt.to_device(np.ascontiguousarray(bary, np.float32).reshape(npix * 3))
            kern = rt.kernel(KERNEL_FILE, "bake_mikk_rgb")
            args = (dg.buf, np.int32(dg.pad), np.int32(npix), nb, fb, bb,
                    frames_buffer(rt, mesh), np.int32(len(mesh.faces)), s, ob)
        device.enqueue(rt, kern, args, npix, 64)
        device.read_back(rt, ob, out)
    return out


def encode_levels(values, bits: int = 8, *, srgb: bool = False, runtime=None) -> np.ndarray:
    """[0, 1] ``values`` (linear where ``srgb``: sRGB-encoded first, ``color.linear_to_srgb``)
    as PNG levels, ``imageio.to_unorm``: uint8 for 8 bits, on the device in float32
    (kernels/bake.cl ``bake_levels8``: f in float32, rounded exactly as ``to_unorm``
    rounds it), uint16 for 16 bits in NumPy."""
    from . import device
    from .color import linear_to_srgb
    from .imageio import to_unorm
    from .runtime import resolve

    v = np.asarray(values)
    if bits != 8:
        return to_unorm(linear_to_srgb(v) if srgb else v, bits)
    v = np.ascontiguousarray(v, np.float32)
    out = np.empty(v.shape, np.uint8)
    if v.size == 0:
        return out
    rt = resolve(runtime)
    with device_lock(rt):
        vb, ob = device.host_buffer(rt, v), device.host_buffer(rt, out, write=True)
        kern = rt.kernel(KERNEL_FILE, "bake_levels8")
        device.enqueue(rt, kern, (vb, np.int32(v.size), np.int32(bool(srgb)), ob), v.size, 64)
        device.read_back(rt, ob, out)
    return out


def value_encoding(values, pattern: str) -> np.ndarray:
    """A noise value as stored in a PNG, float64: ``color.noise_to_unit`` (t = (v + 1) / 2
    for fbm, v for the other patterns, clipped to [0, 1]), the t a noise albedo mixes by."""
    return noise_to_unit(np.asarray(values, np.float64), pattern)
