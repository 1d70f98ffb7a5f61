"""Reading tangent-space normal maps on MikkTSpace frames (kernels/normalmap.cl).

A tangent-space normal map stores c, a direction in the frame (T, B, N) of the surface
point, as RGB = (c + 1) / 2: non-colour data (no sRGB decoding), 8- or 16-bit PNG (or any
integer image ``imageio.read_image`` scales by its bit depth), or a .npy float array
(h, w, 3) in [0, 1]. At a point of face f with perspective-correct barycentrics b and
texture coordinates uv (``perturb``):

1. the map is sampled bilinearly with repeat wrapping at uv, each channel as an albedo
   image is (``render_material.IMAGE_FILTER``, ``IMAGE_WRAP``; texel (r, c) at
   u = (c + 1/2) / w, v = 1 - (r + 1/2) / h);
2. c = (s (2 R - 1), g s (2 G - 1), 2 B - 1), s the ``strength`` (glTF's
   ``normalTexture.scale``: 0 gives the interpolated normal, 1 the map as stored) and
   g = +1 for an OpenGL map (+G is +v, the bitangent: glTF, Blender), -1 for a DirectX
   one (+G is -v: Unreal, 3ds Max; ``bump_height.channel_signs``);
3. n = normalize(c.x vT + c.y vB + c.z vN) on the unnormalised interpolated MikkTSpace
   frame of the mesh (``mikktspace.frames_at``, ``to_world``; kernels/mikktspace.h), the
   frame a baker that writes ``mikktspace.from_world`` inverts exactly.

With ``view`` (the unit directions to the eye) a normal n with n . V < 0 is bent to
normalize(n + (0.01 - n . V) V), the bump pass's ``face_viewer`` rule (kernels/bump.cl), as
the renderer does. A flat map (0.5, 0.5, 1) gives normalize(vN): the G-buffer's
interpolated normal.
``perturb_reference`` is the same in float64 NumPy, the kernel's reference. The mesh's
frame table (``mikktspace.frames_buffer``) is computed and uploaded once per mesh and
runtime, and a read-only map once per array (``device.cached``).
"""

from __future__ import annotations

import numpy as np

from . import checks, device, mikktspace
from .bump_height import channel_signs
from .errors import InputError
from .render_material import IMAGE_FILTER, IMAGE_WRAP
from .runtime import resolve

KERNEL_FILE = "normalmap.cl"
GROUP = 16                  # work-group size of the launch
# how the map is sampled: the albedo image's rule (kernels/normalmap.cl: bilinear, repeat)
FILTER, WRAP = IMAGE_FILTER, IMAGE_WRAP

__all__ = ["KERNEL_FILE", "GROUP", "FACE_VIEWER_BEND", "load_normal_image", "check_normal_image", "perturb",
           "perturb_reference"]


def check_normal_image(image, name: str = "image") -> np.ndarray:
    """``image`` as an (h, w, 3) float32 array of values in [0, 1] ((c + 1) / 2), at most
    ``checks.MAX_SIDE`` texels a side."""
    arr = checks.array(name, image, ndim=3, last=3, kinds="fiu", min_size=3)
    if max(arr.shape[:2]) > checks.MAX_SIDE:     # and int32 texel offsets in the kernel
        raise checks.fail(name, f"at most {checks.MAX_SIDE} texels a side", f"shape {arr.shape}")
    arr = np.asarray(arr, np.float32)
    lo, hi = float(arr.min()), float(arr.max())
    if lo < 0 or hi > 1:
        raise checks.fail(name, "values in [0, 1] (a normal map's (c + 1) / 2)",
                          f"values in [{lo:g}, {hi:g}]")
    return arr


def load_normal_image(path) -> np.ndarray:
    """A normal-map file as an (h, w, 3) float32 array in [0, 1], read-only: integer images
    scaled by their bit depth and not colour-decoded, .npy as stored (must lie in [0, 1]);
    an alpha channel is dropped; a gray or two-channel image is refused."""
    from .imageio import read_image

    img = read_image(path)
    if img.ndim != 3 or img.shape[2] < 3:
        got = "a gray image" if img.ndim == 2 else f"{img.shape[2]} channels"
        raise InputError(f"{path}: expected an RGB normal map (3 channels), got {got}")
    # a copy of its own (a view keeps the decoder's writable array as its base, and only
    # an array nothing can write is cached by identity: checked and uploaded once)
    arr = np.array(check_normal_image(img[..., :3], str(path)), np.float32, order="C")
    arr.setflags(write=False)
    return arr


FACE_VIEWER_BEND = 0.01     # n . V after the bend, where n faced away (kernels/bump.cl)


def _inputs(mesh, faces, bary, uv, view=None):
    if mesh.uv is None:
        raise checks.fail(f"{mesh.name}: uv", "texture coordinates (a normal map needs uvs)",
                          "none")
    faces = checks.array("faces", faces, ndim=1, kinds="iu")
    n = len(faces)
    if n and (faces.min() < 0 or faces.max() >= len(mesh.faces)):
        raise checks.fail("faces", f"face indices in [0, {len(mesh.faces)})",
                          f"[{faces.min()}, {faces.max()}]")
    bary = checks.array("bary", bary, ndim=2, last=3)
    if len(bary) != n:
        raise checks.fail("bary", f"{n} rows (one per face index)", f"{len(bary)}")
    if uv is not None:
        uv = checks.array("uv", uv, ndim=2, last=2)
        if len(uv) != n:
            raise checks.fail("uv", f"{n} rows (one per face index)", f"{len(uv)}")
    if view is not None:
        view = checks.array("view", view, ndim=2, last=3)
        if len(view) != n:
            raise checks.fail("view", f"{n} rows (one per face index)", f"{len(view)}")
    return faces, bary, uv, view


def _uv_at(mesh, faces, bary) -> np.ndarray:
    """(n, 2) float64 texture coordinates at barycentrics ``bary`` of ``faces``."""
    return np.einsum("nk,nkc->nc", np.asarray(bary, np.float64), mesh.uv[mesh.faces[faces]])


def _upload(rt, image):
    """(device buffer of the checked map as three planes R, G, B, (h, w))."""
    img = check_normal_image(image)
    return rt.to_device(np.ascontiguousarray(img.transpose(2, 0, 1))), img.shape[:2]


def perturb(mesh, faces, bary, uv, image, *, strength: float = 1.0, green: str = "opengl",
            view=None, runtime=None) -> np.ndarray:
    """(n, 3) float32 unit normals read from normal map ``image`` ((h, w, 3) in [0, 1],
    e.g. ``load_normal_image``) at points of ``mesh`` (a ``cltex.mesh.Mesh`` with uvs):
    ``faces`` (n,) its face indices, ``bary`` (n, 3) perspective-correct barycentrics,
    ``uv`` (n, 2) the points' texture coordinates (None: interpolated from the mesh's).
    ``strength`` >= 0 scales the map's x and y, ``green`` is "opengl" or "directx";
    ``view`` (n, 3) unit directions to the eye: normals facing away are bent towards it
    (the module docstring has the rules). On ``runtime``'s device (kernels/normalmap.cl)."""
    faces, bary, uv, view = _inputs(mesh, faces, bary, uv, view)
    strength = checks.number("strength", strength, 0)
    sx, sy = channel_signs(green, False, False)
    n = len(faces)
    if n == 0:
        return np.zeros((0, 3), np.float32)
    if uv is None:
        uv = _uv_at(mesh, faces, bary)
    rt = resolve(runtime)
    if isinstance(image, np.ndarray) and device.read_only(image):   # checked, uploaded once
        tex, (h, w) = device.cached(rt, image, "normalmap.image", lambda: _upload(rt, image))
    else:
        tex, (h, w) = _upload(rt, image)
    tab = mikktspace.frames_buffer(rt, mesh)           # shared with the bakes' frames
    out = np.empty((n, 3), np.float32)
    buf = device.host_buffer(rt, out, write=True)
    ins = [rt.to_device(np.ascontiguousarray(a, t))
           for a, t in ((faces, np.int32), (bary, np.float32), (uv, np.float32),
                        (np.zeros((1, 3)) if view is None else view, np.float32))]
    kern = rt.kernel(KERNEL_FILE, "normalmap_perturb")
    f32 = np.float32
    device.enqueue(rt, kern, (*ins[:3], tab, np.int32(len(mesh.faces)), tex, np.int32(w),
                              np.int32(h), f32(sx * strength), f32(sy * strength), ins[3],
                              np.int32(view is not None), buf), n, group=GROUP)
    device.read_back(rt, buf, out)
    return out


def perturb_reference(mesh, faces, bary, uv, image, *, strength: float = 1.0,
                      green: str = "opengl", view=None) -> np.ndarray:
    """``perturb`` in float64 NumPy: ``bump.sample`` of each channel (the albedo image's
    sampler), then ``mikktspace.to_world`` on ``mikktspace.frames_at`` of the float64
    ``corner_frames``: the kernel's reference."""
    from .bump_reference import sample

    faces, bary, uv, view = _inputs(mesh, faces, bary, uv, view)
    strength = checks.number("strength", strength, 0)
    sx, sy = channel_signs(green, False, False)
    uv = _uv_at(mesh, faces, bary) if uv is None else np.asarray(uv, np.float64)
    img = check_normal_image(image).astype(np.float64)
    t = np.stack([sample(img[..., k], uv[:, 0], uv[:, 1], filter=FILTER, wrap=WRAP)
                  for k in range(3)], -1)
    c = 2.0 * t - 1.0
    c[:, 0] *= sx * strength
    c[:, 1] *= sy * strength
    T, s, N = mikktspace.frames_at(mikktspace.corner_frames(mesh), faces, bary)
    n = mikktspace.to_world(c, T, s, N)
    if view is None:
        return n
    V = np.asarray(view, np.float64)
    nv = np.sum(n * V, 1, keepdims=True)
    bent = n + np.where(nv < 0, FACE_VIEWER_BEND - nv, 0.0) * V
    return bent / np.linalg.norm(bent, axis=1, keepdims=True)
