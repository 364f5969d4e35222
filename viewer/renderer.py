"""The one render core: a model's textures, a mesh, lights, a camera -> an offscreen image.

Imports neither glfw nor imgui: the interactive app and the headless renderer both drive a
:class:`Renderer` on a moderngl context they made.  A frame is one draw of the mesh with the
program of a :class:`Variant` (mode, component, and the model file's CBM settings, all as
``#define``s), into an RGBA8 framebuffer (display values, ``Output.UINT8``) or an RGBA32F one
(raw linear radiance times exposure, ``Output.FLOAT``, for comparisons with the numpy twins).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import moderngl
import numpy as np

from cbm.fitting.core import colour
from cbm.fitting.core.lights import within_fit
from cbm.fitting.models import registry
from cbm.fitting.models.enhance import MAX_BLUR_RADIUS, Enhance, EnhanceParams, blur_weights
from cbm.fitting.models.model import Model
from cbm.fitting.models.views import Mode
from cbm.viewer.camera import Camera
from cbm.viewer.frame_spec import (
    Output,
    Variant,
    View,
    constant_defines,
    program_label,
    shader_file,
)
from cbm.viewer.gl.shaders import Program, ShaderLoader, build_program
from cbm.viewer.lights import BLOCK_DTYPE, BLOCK_NAME, PointLight, SceneLight, check_block, pack_lights
from cbm.viewer.meshes import VERTEX_LAYOUT, Mesh
from cbm.viewer.textures import GeneratedSources, ModelTextures

VERTEX_SHADER = "mesh.vert"
SCREEN_VERTEX_SHADER = "screen.vert"
UNSHARP_SHADER = "unsharp.frag"
LIGHTS_BINDING = 0


# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Shading:
    """What a model file gives the programs of one model it holds, read once per file (its kind's
    ``Shader``), not every frame: its form's #defines, the uniforms, and the function of the
    lights' directions giving its per-light table (None: it has none)."""

    defines: dict[str, object]
    uniforms: dict[str, object]
    per_light: Callable[[np.ndarray], np.ndarray] | None

    @classmethod
    def of(cls, model: Model, name: str) -> Shading:
        shader = registry.kind(name).shader
        per_light = None if shader.per_light is None else shader.per_light(model)
        return cls(shader.defines(model), shader.uniforms(model), per_light)


class Renderer:
    """Renders models on meshes into offscreen framebuffers of a moderngl context.

    Usage: ``set_model``, ``set_mesh``, then ``render`` (or ``draw`` + ``read`` to time frames).
    ``target``: the GLSL its programs are built as, the files' own desktop GLSL 3.30 (``gl330``) or
    WebGL2's GLSL ES 3.00 (``webgl2``, :data:`cbm.viewer.gl.shaders.TARGETS`): the same sources, for
    the web as for the desktop.
    """

    def __init__(self, ctx: moderngl.Context, target: str = "gl330") -> None:
        self.ctx = ctx
        self.target = target
        self._outer_fbo = ctx.fbo  # the caller's framebuffer (None on a standalone context)
        self.loader = ShaderLoader(generated=GeneratedSources())
        self._vertex = self.loader.load(VERTEX_SHADER, target=target)
        self._screen_vertex = self.loader.load(SCREEN_VERTEX_SHADER, target=target)
        self._passes: dict[str, tuple[Program, moderngl.VertexArray]] = {}
        self._images: dict[tuple[tuple[int, int], str], tuple[moderngl.Texture, moderngl.Framebuffer]] = {}
        self._programs: dict[Variant, Program] = {}
        self._lights = ctx.buffer(reserve=BLOCK_DTYPE.itemsize)
        self._model: Model | None = None
        self._textures: ModelTextures | None = None
        #: a finer region of the model drawn instead of it (viewer/paging.py), with its uv transform
        self._detail: tuple[ModelTextures, tuple[float, float, float, float]] | None = None
        self.detail_key: object | None = None
        #: each model's uniforms and per-light table of the current model file, read once
        self._shading: dict[str, Shading] = {}
        self._lit_textures: dict[str, moderngl.Texture] = {}
        self._mesh: Mesh | None = None
        self._buffers: tuple[moderngl.Buffer, moderngl.Buffer] | None = None
        self._vaos: dict[Program, moderngl.VertexArray] = {}
        self._targets: dict[tuple[tuple[int, int], Output], moderngl.Framebuffer] = {}
        self._current: tuple[tuple[int, int], Output] | None = None

    # -- resources ---------------------------------------------------------------------------------

    def set_model(self, model: Model) -> None:
        """Upload ``model``'s textures (every model it holds), replacing the previous model's."""
        self.set_detail(None)
        if self._textures is not None:
            self._textures.release()
        self._textures = ModelTextures(self.ctx, model)
        self._model = model
        self._shading = {m: Shading.of(model, m) for m in model.models}

    def set_detail(
        self, model: Model | None, uv_transform: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0), key=None
    ) -> None:
        """Draw ``model``, a finer region of the current model (same channels), through the plane's
        uv mapped by ``uv_transform`` (offset u, v, scale u, v) instead of the model; None: the
        model again.  ``key`` names the region (part of a frame's view key)."""
        if self._detail is not None:
            self._detail[0].release()
            self._detail = None
        self.detail_key = None
        if model is not None:
            self._detail = (ModelTextures(self.ctx, model), tuple(float(v) for v in uv_transform))
            self.detail_key = key

    @property
    def texture_bytes(self) -> int:
        """GPU memory of the model's textures and the detail's."""
        return sum(t.nbytes for t in (self._textures, self._detail[0] if self._detail else None) if t is not None)

    @property
    def textures(self) -> Mapping[str, moderngl.Texture]:
        if self._detail is not None:
            return self._detail[0].textures
        return self._textures.textures if self._textures else {}

    def set_mesh(self, mesh: Mesh) -> None:
        """Upload ``mesh``'s vertices and faces."""
        if mesh is self._mesh:
            return
        self._release_mesh()
        self._buffers = (self.ctx.buffer(mesh.vertex_data().tobytes()), self.ctx.buffer(mesh.faces.tobytes()))
        self._mesh = mesh

    def program(self, variant: Variant) -> Program:
        """The compiled program of ``variant`` (compiled once per renderer)."""
        if variant not in self._programs:
            defines = {**constant_defines(), **variant.defines, **variant.values}
            fragment = self.loader.load(shader_file(variant.mode), defines, self.target)
            self._programs[variant] = build_program(self.ctx, self._vertex, fragment, variant.label)
        return self._programs[variant]

    def build(self, fragment: str, defines: Mapping[str, object], loader: ShaderLoader | None = None) -> Program:
        """Compile ``fragment`` (from ``loader``, default the shipped shaders) against mesh.vert, uncached."""
        source = (loader or self.loader).load(fragment, {**constant_defines(), **defines}, self.target)
        return build_program(self.ctx, self._vertex, source, program_label(fragment, defines))

    # -- frames ------------------------------------------------------------------------------------

    def render(
        self,
        lights: Sequence[SceneLight],
        view: View,
        camera: Camera,
        size: tuple[int, int],
        output: Output = Output.UINT8,
    ) -> np.ndarray:
        """One frame: (H, W, 3) uint8 display values, or float32 linear radiance for Output.FLOAT."""
        self.draw(lights, view, camera, size, output)
        return self.read()[..., :3]

    def draw(
        self,
        lights: Sequence[SceneLight],
        view: View,
        camera: Camera,
        size: tuple[int, int],
        output: Output = Output.UINT8,
        *,
        target: moderngl.Framebuffer | None = None,
        origin: tuple[int, int] = (0, 0),
    ) -> None:
        """Draw one frame of the current model and mesh into the offscreen target (no readback).

        With ``target`` (e.g. a window's ``ctx.screen``), draw into its ``size`` rectangle whose
        lower-left corner is ``origin`` (GL pixels, y up) instead; only that rectangle is cleared,
        and the split divider is placed within it.
        """
        if self._model is None or self._textures is None:
            raise RuntimeError("Renderer.draw: call set_model first")
        for m in view.models:
            self._model.require(m)
        # on the plane a directional light is seen from one direction by every fragment: a model's
        # per-light table (the RBF's interpolated basis) is computed once per light here, not per fragment
        directional = (
            self._mesh is not None
            and self._mesh.name == "plane"
            and not any(isinstance(light, PointLight) for light in lights)
        )
        per_light = self._per_light_textures(view.models, lights) if directional else {}
        forms = {m: s.defines for m, s in self._shading.items()}
        variant = Variant.for_model(view.mode, view.component, forms, view.enhance, view.pair, bool(per_light))
        self._textures.set_filter(view.filter)
        if self._detail is not None:
            self._detail[0].set_filter(view.filter)
        uniforms: dict[str, object] = {
            "u_uv_region": self._detail[1] if self._detail is not None else (0.0, 0.0, 1.0, 1.0),
            "u_exposure": float(view.exposure),
            "u_display_srgb": self._model.color_space == "srgb",
            "u_encode": output is Output.UINT8,
            "u_lowest_lz": self._model.lowest_light_z,
        }
        for m in view.models:
            uniforms.update(self._shading[m].uniforms)
        if view.mode is Mode.SPLIT:
            # gl_FragCoord counts from the framebuffer's corner; on a pixel edge: a line of whole pixels
            uniforms["u_split_x"] = float(origin[0] + round(view.split * size[0]))
            uniforms["u_divider_width"] = float(view.divider_px)
        if view.mode is Mode.DIFF:
            uniforms["u_diff_range"] = float(view.diff_range)
        if variant.enhance is not None:
            p = view.enhance_params
            uniforms.update(u_kd=float(p.kd), u_ks=float(p.ks), u_exponent=float(p.exponent), u_gain=float(p.gain))
        background = np.asarray(view.background, np.float32)
        if output is Output.UINT8:  # the clear colour bypasses the shader's encoding
            background = colour.encode(background, self._model.color_space)
        background = tuple(float(v) for v in background)
        # unsharp masking needs each pixel's neighbours: render to a float image, then two passes
        unsharp = view.enhance is Enhance.UNSHARP
        image, fbo = self._image(size, "render") if unsharp else (None, target)
        self.run(
            self.program(variant),
            camera,
            size,
            output,
            lights=lights,
            uniforms=uniforms,
            background=background,
            target=fbo,
            origin=(0, 0) if unsharp else origin,
            textures={**self.textures, **per_light} if per_light else None,
        )
        if unsharp:
            self.unsharp(image, view.enhance_params, size, output, target=target, origin=origin)

    def unsharp(
        self,
        image: moderngl.Texture,
        params: EnhanceParams,
        size: tuple[int, int],
        output: Output,
        *,
        target: moderngl.Framebuffer | None = None,
        origin: tuple[int, int] = (0, 0),
    ) -> None:
        """Image unsharp masking of ``image`` (twin: :func:`cbm.fitting.models.enhance.unsharp_value`) into the
        ``size`` target of ``output`` (clipped to [0, 1] for UINT8), or into ``target`` at ``origin``."""
        weights = blur_weights(params.sigma)
        radius = len(weights) // 2
        half = np.zeros(MAX_BLUR_RADIUS + 1, np.float32)
        half[: radius + 1] = weights[radius:]
        common = {"u_weights": tuple(float(v) for v in half), "u_radius": radius}
        blurred, blur_fbo = self._image(size, "blur_x")
        self._pass("UNSHARP_BLUR_X", blur_fbo, (0, 0, *size), {"u_image": image}, {**common, "u_origin": (0, 0)})
        if target is None:
            fbo, viewport = self._target(size, output), (0, 0, int(size[0]), int(size[1]))
        else:
            fbo, viewport = target, (int(origin[0]), int(origin[1]), int(size[0]), int(size[1]))
        self._pass(
            "UNSHARP_COMBINE",
            fbo,
            viewport,
            {"u_image": image, "u_blurred_x": blurred},
            {
                **common,
                "u_amount": float(params.amount),
                "u_clamp": output is Output.UINT8,
                "u_origin": (int(viewport[0]), int(viewport[1])),
            },
        )

    def unsharp_program(self, stage: str) -> Program:
        """The compiled unsharp.frag pass ``stage`` (UNSHARP_BLUR_X or UNSHARP_COMBINE)."""
        return self._screen_pass(stage)[0]

    def _screen_pass(self, stage: str) -> tuple[Program, moderngl.VertexArray]:
        if stage not in self._passes:
            defines = {stage: None}
            source = self.loader.load(UNSHARP_SHADER, {**constant_defines(), **defines}, self.target)
            program = build_program(self.ctx, self._screen_vertex, source, program_label(UNSHARP_SHADER, defines))
            self._passes[stage] = (program, self.ctx.vertex_array(program.gl, []))
        return self._passes[stage]

    def _pass(
        self,
        stage: str,
        fbo: moderngl.Framebuffer,
        viewport: tuple[int, int, int, int],
        textures: Mapping[str, moderngl.Texture],
        uniforms: Mapping[str, object],
    ) -> None:
        program, vao = self._screen_pass(stage)
        fbo.viewport = viewport
        fbo.use()
        self.ctx.disable(moderngl.DEPTH_TEST)
        for unit, (name, tex) in enumerate(textures.items()):
            tex.use(unit)
            program[name] = unit
        for name, value in uniforms.items():
            program[name] = value
        vao.render(moderngl.TRIANGLES, vertices=3)

    def _image(self, size: tuple[int, int], role: str) -> tuple[moderngl.Texture, moderngl.Framebuffer]:
        """An RGBA32F texture of ``size`` with a framebuffer (and depth) drawing into it, per role."""
        key = ((int(size[0]), int(size[1])), role)
        if key not in self._images:
            tex = self.ctx.texture(key[0], 4, dtype="f4")
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            tex.repeat_x = tex.repeat_y = False
            self._images[key] = (tex, self.ctx.framebuffer([tex], self.ctx.depth_renderbuffer(key[0])))
        return self._images[key]

    def run(
        self,
        program: Program,
        camera: Camera,
        size: tuple[int, int],
        output: Output,
        *,
        lights: Sequence[SceneLight] = (),
        textures: Mapping[str, moderngl.Texture] | None = None,
        uniforms: Mapping[str, object] | None = None,
        background: Sequence[float] = (0.0, 0.0, 0.0),
        target: moderngl.Framebuffer | None = None,
        origin: tuple[int, int] = (0, 0),
    ) -> None:
        """Draw the current mesh with any ``program`` (its samplers bound by name from ``textures``,
        default the model's) into the ``size`` target of ``output``, cleared to ``background``;
        or into the ``size`` rectangle at ``origin`` of ``target`` (see :meth:`draw`)."""
        if self._buffers is None:
            raise RuntimeError("Renderer.run: call set_mesh first")
        textures = self.textures if textures is None else textures
        if target is None:
            fbo, viewport = self._target(size, output), (0, 0, int(size[0]), int(size[1]))
        else:
            fbo, viewport = target, (int(origin[0]), int(origin[1]), int(size[0]), int(size[1]))
        fbo.viewport = viewport
        fbo.use()
        fbo.clear(*background, 1.0, depth=1.0, viewport=viewport)
        self.ctx.enable(moderngl.DEPTH_TEST)
        block = program.block(BLOCK_NAME) if BLOCK_NAME in program.declared else None
        if block is not None:
            check_block(block.size, program.label)
            block.binding = LIGHTS_BINDING
            self._lights.write(pack_lights(lights))
            self._lights.bind_to_uniform_block(LIGHTS_BINDING)
        for unit, name in enumerate(program.samplers):
            if name not in textures:
                raise RuntimeError(
                    f"program {program.label} samples {name!r}, which is not uploaded "
                    f"(have: {', '.join(sorted(textures)) or 'none'})"
                )
            textures[name].use(unit)
            program[name] = unit
        program["u_view_projection"] = camera.view_projection(size[0] / size[1])
        if "u_uv_region" in program.declared:  # the whole texture unless the caller says (GLSL ES has no defaults)
            program["u_uv_region"] = (0.0, 0.0, 1.0, 1.0)
        for name, value in (uniforms or {}).items():
            program[name] = value
        self._vao(program).render(moderngl.TRIANGLES)

    def read(self) -> np.ndarray:
        """The last offscreen frame, row 0 at the top: (H, W, 4) uint8 or float32 per its Output."""
        if self._current is None:
            raise RuntimeError("Renderer.read: nothing drawn yet")
        (w, h), output = self._current
        data = self._targets[self._current].read(components=4, dtype=output.gl_dtype)
        return np.frombuffer(data, output.value).reshape(h, w, 4)[::-1].copy()

    def finish(self) -> None:
        """Wait until the GPU has finished every command issued (for timing)."""
        self.ctx.finish()

    # -- internals ---------------------------------------------------------------------------------

    def _target(self, size: tuple[int, int], output: Output) -> moderngl.Framebuffer:
        key = ((int(size[0]), int(size[1])), output)
        if key not in self._targets:
            colour_rb = self.ctx.renderbuffer(key[0], 4, dtype=output.gl_dtype)
            self._targets[key] = self.ctx.framebuffer([colour_rb], self.ctx.depth_renderbuffer(key[0]))
        self._current = key
        return self._targets[key]

    def _vao(self, program: Program) -> moderngl.VertexArray:
        if program not in self._vaos:
            vbo, ibo = self._buffers
            kept = program.attributes
            # attributes the driver removed (unused in this variant) are skipped as padding
            fmt = " ".join(f"{n}f" if name in kept else f"{4 * n}x" for name, n in VERTEX_LAYOUT)
            names = [name for name, _ in VERTEX_LAYOUT if name in kept]
            self._vaos[program] = self.ctx.vertex_array(
                program.gl, [(vbo, fmt, *names)], index_buffer=ibo, index_element_size=4
            )
        return self._vaos[program]

    def _release_mesh(self) -> None:
        for vao in self._vaos.values():
            vao.release()
        self._vaos.clear()
        if self._buffers is not None:
            for buf in self._buffers:
                buf.release()
        self._buffers = None
        self._mesh = None

    def _per_light_textures(self, shown: Sequence[str], lights: Sequence[SceneLight]) -> dict[str, moderngl.Texture]:
        """The per-light tables of the models ``shown`` that have one (texture ``<model>_lit``: a
        row per light, RGB32F, read by texelFetch), computed from the lights' directions."""
        out = {}
        directions = np.array([light.direction for light in lights], np.float64).reshape(-1, 3)
        directions = within_fit(directions, self._model.lowest_light_z)[0]  # rbf_lit.frag's
        for m in shown:
            table = self._shading[m].per_light
            if table is None:
                continue
            rows = np.ascontiguousarray(table(directions), np.float32)
            name, size = f"{m}_lit", (rows.shape[1], rows.shape[0])
            tex = self._lit_textures.get(name)
            if tex is None or tex.size != size:
                if tex is not None:
                    tex.release()
                tex = self._lit_textures[name] = self.ctx.texture(size, 3, dtype="f4")
                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            tex.write(rows.tobytes())
            out[name] = tex
        return out

    def release(self) -> None:
        """Free every GL object this renderer made (the context stays its owner's)."""
        self._release_mesh()
        for tex in self._lit_textures.values():
            tex.release()
        self._lit_textures.clear()
        self.set_detail(None)
        if self._textures is not None:
            self._textures.release()
        if self.ctx.fbo in [*self._targets.values(), *(fbo for _, fbo in self._images.values())]:
            # rebind the outer framebuffer: moderngl re-binds ctx.fbo after making a framebuffer,
            # and a deleted one there makes the next renderer's first target fail
            (self._outer_fbo or self.ctx.detect_framebuffer(0)).use()
        for fbo in self._targets.values():
            for attachment in (*fbo.color_attachments, fbo.depth_attachment):
                attachment.release()
            fbo.release()
        self._targets.clear()
        for program in self._programs.values():
            program.release()
        self._programs.clear()
        for program, vao in self._passes.values():
            vao.release()
            program.release()
        self._passes.clear()
        for tex, fbo in self._images.values():
            fbo.depth_attachment.release()
            fbo.release()
            tex.release()
        self._images.clear()
        self._lights.release()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.release()
