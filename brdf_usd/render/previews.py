"""GLSL previews of measured, fitted and edited BRDFs on a lookdev sphere (moderngl, EGL).

What is shaded is a :class:`.shading.Shading`. The measured table goes to the GPU once, as its
format's texture adapter lays it out (:mod:`.tables`: MERL bins in a 3D texture, RGL's own
tables with its warp in GLSL; any other format resampled once to MERL bins); what is shaded
(measured, analytic, edited) and the model are compile-time variants; parameters and the blend
are uniforms, so an edit re-renders without touching the table. Under an environment the
sphere is integrated by MIS (``sphere_env.frag``). :func:`brdf_usd.render.reference.render` is
the numpy reference of the same picture (tests compare every pixel).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .._progress import progress as bar
from ..edit.energy import NODES
from ..edit.transfer import shape_params, transfer_code
from ..errors import ParameterValueError
from .context import check_errors, get_context, park
from .scene import Lights, Scene
from .shaders import program
from .shading import (  # noqa: F401 (re-exported: the renderer's front)
    GLSL_PARAMS,
    INTERPOLATIONS,
    N_PARAMS,
    SHADES,
    Shading,
    get_model,
    pack_params,
)
from .tables import adapter, table_texels  # noqa: F401 (re-exported: bench, tests)

#: Lights per render pass (uniform array size); more lights take more passes.
MAX_LIGHTS = 16
#: Environment samples per render pass (each: two BRDF evaluations).
ENV_BATCH = 16


# -- the renderer --------------------------------------------------------------------------


class Renderer:
    """Renders :class:`Shading` on the lookdev sphere into a float framebuffer.

    Parameters
    ----------
    width, height : image size in pixels (height defaults to width).
    scene : camera, lights or environment (integrated by multiple importance sampling) and
        background (:class:`~brdf_usd.render.scene.Scene`).
    hardware_filter : take the measured table's trilinear weights from the texture unit (one
        fetch per lookup) instead of computing them (eight fetches). ``None``: where
        :func:`hardware_filter_exact` finds the unit's weights exact (llvmpipe), else not
        (GPUs quantise them to ~8 bits, which would break the 1e-3 agreement with numpy).
    """

    def __init__(self, width: int = 512, height: int | None = None, scene: Scene | None = None,
                 hardware_filter: bool | None = None):
        height = width if height is None else height
        if width < 1 or height < 1 or width > 8192 or height > 8192:
            raise ParameterValueError(f"image size {width}x{height} must be within 1..8192")
        self.width, self.height = int(width), int(height)
        self.scene = scene or Scene()
        self.ctx = get_context()
        self._colour = self.ctx.texture((self.width, self.height), 4, dtype="f4")
        self.fbo = self.ctx.framebuffer(color_attachments=[self._colour])
        self._table = None
        self._table_key = None
        #: The 2D textures of a format adapter that has them (RGL), by name.
        self._rgl: dict = {}
        self._rgl_key = None
        self._rgl_uniforms: dict = {}
        self._vaos: dict = {}
        #: The environment's textures (map, row CDF, column CDFs) and the key they hold.
        self._env: tuple = ()
        self._env_key = None
        #: Whether the texture unit's trilinear weights are exact (then one fetch per lookup).
        self.hardware_filter = hardware_filter_exact(self.ctx) if hardware_filter is None else (
            bool(hardware_filter))

    # -- resources ---------------------------------------------------------------------

    def upload(self, measured) -> None:
        """Put ``measured``'s table on the GPU (once; the same table again is free)."""
        table = adapter(measured)
        if not table.texture3d:
            self._upload_textures(table, measured)
            return
        merl = table.table(measured)
        if self._table_key is not None and self._table_key() is merl:
            return
        self.write_table(table.texels(merl))
        self._table_key = weakref.ref(merl)

    def _upload_textures(self, table, measured) -> None:
        if self._rgl_key is not None and self._rgl_key() is measured:
            return
        for tex in self._rgl.values():
            tex.release()
        self._rgl = {}
        for name, a in table.textures(measured).items():
            comps = a.shape[2] if a.ndim == 3 else 1
            tex = self.ctx.texture((a.shape[1], a.shape[0]), comps, np.ascontiguousarray(a),
                                   dtype="f4")
            tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            self._rgl[table.prefix + name] = tex
        self._rgl_uniforms = table.uniforms(measured)
        self._rgl_key = weakref.ref(measured)

    def write_table(self, texels: np.ndarray) -> None:
        """Write prepared texels (:func:`table_texels`) to the table texture."""
        size = (texels.shape[2], texels.shape[1], texels.shape[0])
        if self._table is None or self._table.size != size:
            if self._table is not None:
                self._table.release()
            self._table = self.ctx.texture3d(size, 4, dtype="f4")
            # LINEAR for MERL_HW_FILTER (texelFetch ignores it); phi_d repeats, thetas clamp.
            self._table.filter = (self.ctx.LINEAR, self.ctx.LINEAR)
            self._table.repeat_x = True
            self._table.repeat_y = False
            self._table.repeat_z = False
        self._table.write(texels)

    def _program(self, shading: Shading, fragment: str = "sphere.frag", model: str | None = None):
        defines = {"N_PARAMS": N_PARAMS, "MAX_LIGHTS": MAX_LIGHTS, "ENERGY_NODES": NODES,
                   **shading.defines(self.hardware_filter)}
        aliases = {"MODEL_SOURCE": f"{model or shading.model}.glsl"}
        vertex = "fullscreen.vert" if fragment == "probe.frag" else "sphere.vert"
        prog = program(self.ctx, vertex, fragment, defines, aliases)
        vao = self._vaos.get(id(prog))
        if vao is None:
            vao = self._vaos[id(prog)] = (prog, self.ctx.vertex_array(prog, []))
        return vao

    def _bind(self, prog, shading: Shading) -> None:
        table = shading.table
        if table is not None and not table.texture3d:
            self.upload(shading.measured)
            for unit, (name, tex) in enumerate(self._rgl.items(), start=3):
                tex.use(unit)
                _set(prog, name, unit)
            for name, value in self._rgl_uniforms.items():
                if isinstance(value, np.ndarray):
                    _write(prog, name, value)
                else:
                    _set(prog, name, value)
        elif table is not None:
            self.upload(shading.measured)
            self._table.use(0)
            _set(prog, "u_table", 0)
        _write(prog, "u_fit", pack_params(shading.model, shading.fit_params))
        if shading.shade == "edited":
            _write(prog, "u_edit", pack_params(shading.model, shading.edited_params))
            _set(prog, "u_blend", float(shading.blend))
            _set(prog, "u_transfer", transfer_code(shading.transfer))
            _set(prog, "u_eps", tuple(float(v) for v in shading.eps_rho))
            _set(prog, "u_tau2", float(shading.tau) ** 2)
            m = get_model(shading.model)
            fit = m.check(shading.fit_params or {})
            shape = shape_params(m, fit, m.check(shading.edited_params or {}, base=fit))
            _write(prog, "u_shape", pack_params(shading.model, shape))
            _write(prog, "u_energy", shading.energy_table.astype(np.float32))

    # -- rendering ---------------------------------------------------------------------

    def _upload_environment(self, env) -> None:
        if self._env_key == env.key:
            return
        for tex in self._env:
            tex.release()
        dist = env.distribution
        h, w = dist.p.shape
        rgba = np.concatenate([env.image, dist.density[..., None]], axis=2).astype(np.float32)
        textures = (
            self.ctx.texture((w, h), 4, np.ascontiguousarray(rgba), dtype="f4"),
            self.ctx.texture((h + 1, 1), 2, np.ascontiguousarray(dist.row_table), dtype="f4"),
            self.ctx.texture((w + 1, h), 2, np.ascontiguousarray(dist.col_table), dtype="f4"),
        )
        for tex in textures:
            tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        self._env = textures
        self._env_key = env.key

    def _view(self, prog) -> None:
        cam = self.scene.camera
        right, up, forward = cam.basis(self.width, self.height)
        _set(prog, "u_resolution", (float(self.width), float(self.height)))
        _set(prog, "u_eye", tuple(cam.eye))
        _set(prog, "u_right", tuple(right))
        _set(prog, "u_up", tuple(up))
        _set(prog, "u_forward", tuple(forward))
        _set(prog, "u_background", tuple(float(v) for v in self.scene.background))
        _set(prog, "u_extent", self._extent())
        self.fbo.use()
        self.ctx.viewport = (0, 0, self.width, self.height)
        bg = tuple(float(v) for v in self.scene.background)
        self.fbo.clear(*bg, 0.0)

    def draw(self, shading: Shading, lights: Lights | None = None, progress: bool | None = None):
        """Render into the framebuffer (no read back).

        Lit by ``lights``, else by the scene's environment (multiple importance sampling,
        sphere_env.frag), else by the scene's lights.
        """
        if lights is None and self.scene.environment is not None:
            self._draw_environment(shading, self.scene.environment, progress)
            return
        lights = self.scene.lights if lights is None else lights
        prog, vao = self._program(shading)
        self._bind(prog, shading)
        self._view(prog)
        batches = list(lights.batches(MAX_LIGHTS)) or [Lights(np.zeros((0, 3)), np.zeros((0, 3)))]

        def lights_of(batch) -> None:
            k = len(batch)
            dirs = np.zeros((MAX_LIGHTS, 3), np.float32)
            rad = np.zeros((MAX_LIGHTS, 3), np.float32)
            dirs[:k], rad[:k] = batch.directions, batch.radiance
            _write(prog, "u_light_dir", dirs)
            _write(prog, "u_light_rad", rad)
            _set(prog, "u_count", k)

        self._passes(prog, vao, batches, lights_of, "render passes", progress)

    def _passes(self, prog, vao, items: list, set_pass, desc: str,
                progress: bool | None) -> None:
        """One draw per item (``set_pass(item)`` sets its uniforms): the first replaces the
        frame, the others add to it (blending ONE, ONE); a bar over them when asked."""
        show = progress if len(items) > 1 else False
        for i, item in enumerate(bar(items, desc=desc, enabled=show)):
            set_pass(item)
            _set(prog, "u_first", 1 if i == 0 else 0)
            if i == 0:
                self.ctx.disable(self.ctx.BLEND)
            else:
                self.ctx.enable(self.ctx.BLEND)
                self.ctx.blend_func = self.ctx.ONE, self.ctx.ONE
            vao.render(self.ctx.TRIANGLES, vertices=6)
        self.ctx.disable(self.ctx.BLEND)

    def _draw_environment(self, shading: Shading, env, progress: bool | None) -> None:
        from .lobes import sampling_lobe

        lobe_model, lobes = sampling_lobe(shading)
        model = lobe_model if shading.shade == "measured" else shading.model
        prog, vao = self._program(shading, "sphere_env.frag", model)
        self._bind(prog, shading)
        self._upload_environment(env)
        # after the table's units (a MERL table: 0; an RGL file's seven: 3-9), never on them
        base = 3 + max(len(self._rgl), RGL_TEXTURES)
        for unit, (name, tex) in enumerate(zip(("u_env", "u_env_rows", "u_env_cols"),
                                               self._env, strict=True), start=base):
            tex.use(unit)
            _set(prog, name, unit)
        if len(lobes) == 1:  # no second lobe: probability 0 (its parameters are not used)
            lobes = [*lobes, (lobes[0][0], 0.0)]
        for suffix, (params, prob) in zip(("", "2"), lobes, strict=True):
            _write(prog, "u_lobe" + suffix, pack_params(model, params))
            _set(prog, "u_spec_prob" + suffix, float(prob))
        _set(prog, "u_samples", env.samples)
        self._view(prog)
        def samples_from(first: int) -> None:
            _set(prog, "u_sample_first", first)
            _set(prog, "u_sample_count", min(ENV_BATCH, env.samples - first))

        starts = list(range(0, env.samples, ENV_BATCH))
        self._passes(prog, vao, starts, samples_from, "environment samples", progress)

    def _extent(self) -> tuple[float, float]:
        """NDC half-size of the quad over the sphere's silhouette (2 pixels of margin).

        The unit sphere seen from distance D subtends a cone of half-angle asin(1/D) around
        the optical axis, a circle of radius tan(asin(1/D)) on the image plane.
        """
        cam = self.scene.camera
        r = math.tan(math.asin(1.0 / cam.distance)) / math.tan(math.radians(cam.fov_deg) / 2)
        return (min(1.0, r * self.height / self.width + 4.0 / self.width),
                min(1.0, r + 4.0 / self.height))

    def read(self) -> np.ndarray:
        """The framebuffer as float32 (H, W, 4), row 0 at the top; alpha = sphere coverage."""
        data = self.fbo.read(components=4, dtype="f4")
        img = np.frombuffer(data, np.float32).reshape(self.height, self.width, 4)
        check_errors(self.ctx, "reading the preview back")
        return img[::-1].copy()

    def render(self, shading: Shading, lights: Lights | None = None,
               progress: bool | None = None) -> np.ndarray:
        """Render and read back: linear float32 (H, W, 4), row 0 at the top."""
        self.draw(shading, lights, progress)
        return self.read()

    def probe(self, shading: Shading, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """The shaders' BRDF (float32 computed, returned float64 (N, 3)) at direction pairs."""
        wi = np.asarray(wi, np.float32).reshape(-1, 3)
        wo = np.asarray(wo, np.float32).reshape(-1, 3)
        n = wi.shape[0]
        w = min(n, 1024)
        h = -(-n // w)
        pad = np.zeros((w * h, 3), np.float32)
        tex = []
        for i, v in enumerate((wi, wo)):
            data = pad.copy()
            data[:n] = v
            t = self.ctx.texture((w, h), 3, data, dtype="f4")
            t.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            t.use(1 + i)
            tex.append(t)
        prog, vao = self._program(shading, "probe.frag")
        self._bind(prog, shading)
        _set(prog, "u_wi", 1)
        _set(prog, "u_wo", 2)
        out_tex = self.ctx.texture((w, h), 4, dtype="f4")
        fbo = self.ctx.framebuffer(color_attachments=[out_tex])
        try:
            fbo.use()
            self.ctx.viewport = (0, 0, w, h)
            self.ctx.disable(self.ctx.BLEND)
            vao.render(self.ctx.TRIANGLES, vertices=3)
            data = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32)
            check_errors(self.ctx, "probing the BRDF")
        finally:
            self.fbo.use()  # never leave a released framebuffer bound
            fbo.release()
            out_tex.release()
            for t in tex:
                t.release()
        return data.reshape(-1, 4)[:n, :3].astype(np.float64)

    @property
    def device(self) -> str:
        """The GL renderer (``GL_RENDERER``), to say which device made a figure."""
        return str(self.ctx.info.get("GL_RENDERER", "unknown"))

    def release(self) -> None:
        """Free this renderer's GPU objects (the shared context and programs stay)."""
        for _prog, vao in self._vaos.values():
            vao.release()
        self._vaos.clear()
        park(self.ctx)
        for obj in (self.fbo, self._colour, self._table, *self._rgl.values(), *self._env):
            if obj is not None:
                obj.release()
        self._env = ()
        self._env_key = None
        self._table = None
        self._table_key = None
        self._rgl = {}
        self._rgl_key = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


_HW_TEST_VS = """#version 330
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""
_HW_TEST_FS = """#version 330
uniform sampler3D u_t;
out vec4 frag;
void main() {
    float f = (gl_FragCoord.x - 0.5) / 1023.0;
    frag = vec4(texture(u_t, vec3((0.5 + f) / 2.0, 0.5, 0.5)).r - f, 0.0, 0.0, 1.0);
}
"""


def hardware_filter_exact(ctx=None) -> bool:
    """True when the texture unit's linear filtering weights are exact (float) on this device.

    Samples a two-texel 0 -> 1 ramp at 1024 fractions and checks the result equals the fraction
    within 1e-6 (llvmpipe: yes; GPUs with 8-bit filter weights: no). Cached per context.
    """
    ctx = ctx or get_context()
    extra = ctx.extra if isinstance(ctx.extra, dict) else {}
    if "brdf_usd_hw_filter" not in extra:
        ramp = np.zeros((1, 1, 2, 4), np.float32)
        ramp[0, 0, 1] = 1.0
        objs = [ctx.texture3d((2, 1, 1), 4, ramp, dtype="f4"),
                ctx.texture((1024, 1), 4, dtype="f4")]
        objs[0].filter = (ctx.LINEAR, ctx.LINEAR)
        objs[0].repeat_x = False
        prog = ctx.program(vertex_shader=_HW_TEST_VS, fragment_shader=_HW_TEST_FS)
        fbo = ctx.framebuffer(color_attachments=[objs[1]])
        vao = ctx.vertex_array(prog, [])
        try:
            objs[0].use(0)
            prog["u_t"].value = 0
            fbo.use()
            ctx.viewport = (0, 0, 1024, 1)
            vao.render(ctx.TRIANGLES, vertices=3)
            err = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32)[0::4]
            check_errors(ctx, "testing texture filtering")
            extra["brdf_usd_hw_filter"] = bool(np.abs(err).max() < 1e-6)
        finally:
            park(ctx)
            for obj in (vao, fbo, prog, *objs):
                obj.release()
        ctx.extra = extra
    return extra["brdf_usd_hw_filter"]


def _set(prog, name: str, value) -> None:
    """Set a uniform the compiler kept (unused ones are optimised away)."""
    try:
        prog[name].value = value
    except KeyError:
        pass


def _write(prog, name: str, array: np.ndarray) -> None:
    try:
        u = prog[name]
    except KeyError:
        return
    u.write(np.ascontiguousarray(array, np.float32)[: u.array_length].tobytes())


#: Texture units an RGL file's tables take from unit 3 (vndf, conditional, marginal, rgb, mask,
#: ndf, sigma); environment maps are bound after them.
RGL_TEXTURES = 7


# -- preview files -------------------------------------------------------------------------

#: Bumped when the picture a preview shows changes (part of content-addressed names).
PREVIEW_VERSION = 3  # 3: RGL files under an environment read their own tables


def default_scene() -> Scene:
    """The scene of published previews: the built-in studio environment (MIS-sampled)."""
    from .environment import studio

    return Scene(environment=studio())


def write_material_preview(
    measured,
    out,
    name: str = "material",
    *,
    model: str | None = None,
    fit_params: Mapping | None = None,
    edited_params: Mapping | None = None,
    blend: float = 0.0,
    size: int = 256,
    exposure: float = 0.0,
    scene: Scene | None = None,
    renderer: Renderer | None = None,
    table_sha256: str | None = None,
) -> Path:
    """Render a material's preview: an sRGB PNG and its linear EXR master beside it.

    Parameters
    ----------
    measured : a :class:`~brdf_usd.measured.base.MeasuredBrdf` or the path of a measured file
        (for publish: the published, already edited table).
    out : a folder, where the files get content-addressed names
        ``<name>.preview.<key>.png/.exr`` (key: a hash of the table and of everything below, so
        publishing twice with no change writes nothing new), or a ``.png`` path.
    name : material name for the file name and the metadata.
    model, fit_params, edited_params, blend : with ``model`` and ``edited_params``, show the
        shader-side differential edit of ``measured`` against ``fit_params``; otherwise show
        ``measured`` itself.
    size, exposure, scene : image size in pixels, exposure in stops (PNG only), scene (default
        :func:`default_scene`, the built-in studio; ``Scene()`` for the three-light rig).
    table_sha256 : the sha256 of ``measured.to_bytes()`` where the caller knows it (publish
        has just written or verified the table): spares serialising and hashing it again.

    Returns
    -------
    The PNG path (the EXR is the same path with ``.exr``).
    """
    import hashlib
    import json

    from ..files import sha256_bytes, sha256_file
    from ..measured import load
    from .images import write_image_pair

    if isinstance(measured, (str, Path)):
        src = Path(measured)
        measured = load(src)
        table_sha = sha256_file(src)
    else:
        table_sha = table_sha256 or sha256_bytes(measured.to_bytes())
    if model is not None and edited_params is not None:
        shading = Shading("edited", model, fit_params, edited_params, blend, measured)
        params = {"fit": dict(fit_params or {}), "edited": dict(edited_params), "blend": blend}
    else:
        shading = Shading("measured", model or "ggx", None, None, 0.0, measured)
        params = {}
    scene = scene or default_scene()
    meta = {"material": name, "shade": shading.shade, "model": model or "",
            "params": params, "measured_sha256": table_sha, "size": int(size)}
    key_src = json.dumps({**meta, "exposure": float(exposure), "scene": repr(scene),
                          "version": PREVIEW_VERSION}, sort_keys=True, default=str)
    key = hashlib.sha256(key_src.encode()).hexdigest()[:16]
    out = Path(out)
    if out.suffix.lower() == ".png":
        png = out
    else:
        if not out.is_dir():
            from ..errors import OutputError

            raise OutputError(f"{out}: preview folder does not exist")
        png = out / f"{name}.preview.{key}.png"
        if png.is_file() and png.with_suffix(".exr").is_file():
            return png
    own = renderer is None
    renderer = renderer or Renderer(size, scene=scene)
    try:
        image = renderer.render(shading)
        meta["renderer"] = renderer.device
    finally:
        if own:
            renderer.release()
    return write_image_pair(png, image, exposure, meta)[0]

