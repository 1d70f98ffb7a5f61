"""One object's pixels in a band of a view, shaded (``shade_object``, cltex.render's step 3).

Per object: normals, bumped by ``bump.perturb_normals`` where the material has a bump image
or noise (on the bounding box of the object's pixels, whose G-buffer the attribute kernel
resolves with its device copy), or read from its tangent-space normal map on the object's
MikkTSpace frame (``normalmap.perturb``); albedo from its image, noise or constant
(``render_material.material_albedo``); then, for opaque materials, the lights' shadow
lookups in the device G-buffer, Lambert + Blinn-Phong (``shade.shade_on_device``) and the
environment's glossy light and a mirror term added in place on the device
(``reflect.add_on_device``), read back once (``_lit_on_device``); glass (``ior`` > 0) through
``shade.shade`` and ``reflect.reflect_shade``: refracted and reflected with Schlick's Fresnel.
A canvas is ``render._Canvas`` (its frame, object per pixel and cameras are read).
"""

from __future__ import annotations

from concurrent.futures import Future

import numpy as np

from . import device, raster, render_light, render_material
from .gbuffer import GBuffer
from .render_prepare import env_vectors, scene_mesh

__all__ = ["shade_object"]


def _image(prep, load, path):
    """An image file of a material, read once per prepared scene (``load`` reads it)."""
    key = ("image", load.__name__) + render_material.file_key(path)
    got = prep.cache.get(key)
    if got is None:
        got = prep.cache[key] = load(path)
    return got


def _bumped_normals(prep, mat, mesh, canvas, i, pix, runtime):
    """Bump-mapped normals (N, 3) of object ``i`` at its canvas pixels ``pix`` (sorted).

    The bump kernel falls back to screen-space differences with hit neighbours where the
    uv frame degenerates (the sphere's poles), so it needs the object's pixels in their
    image layout: the G-buffer of the bounding box of ``pix`` in the canvas grown by one
    row above and below (the kernel's stencil: the neighbours one pixel away), mask 1 on
    the object only. Pixels outside the box are not neighbours of ``pix`` or not the
    object's, so the result equals that of the whole frame with the object's mask: a
    band of the frame (``_shade``) gets the normals the whole frame would."""
    from .bump import perturb_normals

    W = canvas.frame.width
    rows, cols = np.divmod(pix, W)
    p0, p1 = int(rows[0]), int(rows[-1]) + 1
    r0, r1 = max(p0 - 1, 0), min(p1 + 1, canvas.frame.height)
    c0, c1 = int(cols.min()), int(cols.max()) + 1
    box = (np.arange(r0, r1)[:, None] * W + np.arange(c0, c1)[None, :]).ravel()
    items = np.where(canvas.obj[box] == i, box, -1).astype(np.int32)
    gb, _ = raster.attributes_on_device(mesh, canvas.frame, items, (r1 - r0, c1 - c0),
                                        runtime=runtime)
    image = _image(prep, render_material.load_bump_image, mat.bump_image) if mat.bump_image else None
    height, scheme = render_material.bump_source(mat, image)
    n = perturb_normals(gb, height, scheme=scheme, strength=mat.bump_strength,
                        face_viewer=True, runtime=runtime, planar=True)
    keep = items.reshape(r1 - r0, c1 - c0)[p0 - r0:p1 - r0] >= 0   # exactly ``pix``
    return n[p0 - r0:p1 - r0][keep]


def _mapped_normals(prep, mat, mesh, canvas, i, pix, sub, runtime):
    """Normal-mapped normals (N, 3) of object ``i`` at its canvas pixels ``pix`` (``sub``
    their G-buffer): the face from the frame's winners, the perspective-correct
    barycentrics from the attribute kernel (its footprint channels, these pixels only), on
    the object's own mesh and MikkTSpace frame, bent towards the viewer as the bump pass
    bends (``normalmap.perturb``; uv from the mesh where the scene mesh has none)."""
    from .normalmap import perturb

    frame, sm = canvas.frame, scene_mesh(prep)
    bary = raster.attributes(mesh, frame, pix, footprint=True, runtime=runtime)["bary"]
    faces = frame.face[frame.winner[pix]] - np.searchsorted(sm.face_object, i)
    image = _image(prep, render_material.load_normal_image, mat.normal_image)
    return perturb(prep.meshes[i], faces, bary, sub.uv[0] if mesh.uv is not None else None,
                   image, strength=mat.normal_strength, green=mat.normal_green,
                   view=sub.view_dir[0], runtime=runtime)


def shade_object(prep, canvas, i, pix, sub, ch, mesh, cubes, runtime, shadows=None,
                 timings=None):
    """(shading normals (N, 3), linear RGB (N, 3), visibility (N, L) or None) of object
    ``i`` at its canvas pixels ``pix``: ``sub`` their (1, N) G-buffer (with its device copy:
    ``raster.attributes_on_device``), ``ch`` its channels; ``shadows`` the lights' maps
    (``render_light.shadow_maps``), or a Future of them, awaited after the normals and
    albedo. Shading is per pixel: any order."""
    from .reflect import reflect_shade
    from .shade import shade

    mat = prep.materials[i]
    own = False                # the G-buffer's own normals (its device planes: _lit_on_device)
    if render_material.has_bump(mat):
        normals = _bumped_normals(prep, mat, mesh, canvas, i, pix, runtime)
    elif render_material.has_normal_map(mat):
        normals = _mapped_normals(prep, mat, mesh, canvas, i, pix, sub, runtime)
    else:
        normals, own = sub.normal[0], True
    fp, image = None, None
    if mat.albedo_image:
        image = _image(prep, render_material.load_albedo_image, mat.albedo_image)
    elif mat.albedo_noise is not None and "footprint" in ch:
        fp = ch["footprint"]                # max(|dp_dx|, |dp_dy|), from the kernel
    albedo = render_material.material_albedo(mat, sub.position[0], runtime, footprint=fp,
                                             uv=sub.uv[0], image=image)
    if isinstance(shadows, Future):     # fitted beside this band's first passes
        shadows = shadows.result()
    closed = bool(scene_mesh(prep).closed[i])
    glossy = prep.lighting_env is not None and mat.specular > 0
    env = (cubes or {}).get(i, prep.env) if mat.reflectivity > 0 else None
    if mat.ior == 0 and (env is None or env.channels != 2):
        color, vis = _lit_on_device(prep, mat, sub, normals, albedo, shadows, closed, env,
                                    glossy, runtime, timings, own=own)
        return normals, color, vis
    vis = render_light.visibility(shadows, sub.position[0], sub.normal[0], runtime=runtime,
                                  closed=closed)
    color = shade(sub, normals[None], lights=prep.lights, albedo=albedo[None],
                  ks=mat.specular, shininess=mat.shininess, srgb=False, runtime=runtime,
                  planar=True, visibility=None if vis is None else vis[None],
                  irradiance=prep.irradiance)[0]
    if mat.reflectivity > 0 or glossy:
        # the lookups read the mask, view_dir and the given normals (position only for a
        # box projection, not used here): only those two are rotated into the frame
        env_sub = GBuffer.from_kernel(**{**vars(sub), "view_dir": env_vectors(sub.view_dir)})
        env_n = env_vectors(normals)[None]
    if glossy:     # the environment's specular light: its Phong-lobe mean along r
        level, table = render_light.glossy(prep, mat.shininess, runtime=runtime,
                                           timings=timings)
        spec = reflect_shade(env_sub, env_n, level, reflectivity=1.0, runtime=runtime, planar=True)
        mu = np.einsum("ij,ij->i", normals, sub.view_dir[0])
        k = mat.specular * np.interp(mu, render_light.SPECULAR_MU, table).astype(np.float32)
        color += k[:, None] * spec[0, :, :3]
    if mat.reflectivity > 0:
        env = (cubes or {}).get(i, prep.env)
        mirror = reflect_shade(env_sub, env_n, env, reflectivity=mat.reflectivity, ior=mat.ior,
                               runtime=runtime, planar=True)
        color = (1 - mat.reflectivity) * color + mirror[0, :, :3]
    return normals, color, vis


def _lit_on_device(prep, mat, sub, normals, albedo, shadows, closed, env, glossy, runtime,
                   timings, own=False):
    """((N, 3) linear RGB, (N, L) visibility or None) of an opaque material's pixels
    (``sub``, a (1, N) G-buffer): the lights' shadow lookups, shading, then the glossy
    specular of the environment's light and a mirror term from ``env`` (None: none) added
    to the same colour planes (``reflect.add_on_device``), all on the device, read back
    once, where per pass the planes were rotated, uploaded and read back again. Same
    formulas as shade_object's general path (which glass takes). ``own``: ``normals`` are
    the G-buffer's own (no bump, no normal map): the kernels read its device planes."""
    from .device_layout import planes_on_device
    from .gbuffer_device import device_gbuffer
    from .reflect import add_on_device
    from .runtime import resolve
    from .shade import AMBIENT, shade_on_device

    rt = resolve(runtime)
    n = sub.shape[1]
    dg = device_gbuffer(rt, sub)
    vis = render_light.visibility_on_device(shadows, dg, closed=closed, runtime=rt)
    if own:          # the G-buffer's own normals: its device planes 3-5, no copy
        nrm, noff, give = dg.buf, dg.pad + 3 * dg.npix, lambda: None
    else:
        (nrm, give), noff = planes_on_device(rt, normals), 0
    hold = []           # the host memory the kernels read, kept until the read-back
    try:
        planes, buf, finish = device.host_result(rt, (3, n), np.float32)
        shade_on_device(rt, sub, dg, nrm, lights=prep.lights, albedo=albedo[None],
                        ambient=AMBIENT, ks=mat.specular, shininess=mat.shininess,
                        background=(0.0, 0.0, 0.0), srgb=False, out=buf,
                        visibility_buffer=None if vis is None else vis[1],
                        irradiance=prep.irradiance, hold=hold, nrm_offset=noff)
        if glossy:      # the environment's specular light: its Phong-lobe mean along r
            level, table = render_light.glossy(prep, mat.shininess, runtime=rt, timings=timings)
            add_on_device(rt, dg, nrm, level, buf, weight=mat.specular, table=table,
                          hold=hold, nrm_offset=noff)
        if env is not None:
            add_on_device(rt, dg, nrm, env, buf, weight=mat.reflectivity,
                          keep=1.0 - mat.reflectivity, hold=hold, nrm_offset=noff)
        return finish().T, (None if vis is None else vis[2]()[:, :n].T)
    finally:
        give()
