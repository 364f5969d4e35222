// The WebGL2 side: the desktop's programs (mesh.vert and model.frag as the export's shader loader made
// them for GLSL ES 3.00), the lights' uniform block, a model's tables, and tiles drawn as quads.
//
// A tile is a quad in image pixels (x right, y down) whose uv reaches into its textures (its overlap
// included); the tangent frame is the image's (T = +x, B = up, N = toward the viewer), so a light
// (x, y, z) is what `cbm relight --light x,y,z` takes.

export class PageError extends Error {}

export function createContext(canvas) {
  const gl = canvas.getContext('webgl2', { antialias: false, alpha: false, premultipliedAlpha: false });
  if (!gl) {
    throw new PageError(
      'This browser gives the page no WebGL2, which it needs to relight the image. ' +
        'Open it in a current Firefox, Chrome, Edge or Safari, with hardware acceleration on.',
    );
  }
  return gl;
}

// A shader, or a program of a compiled vertex shader and a fragment source, handed to the driver
// to compile (and link).  Nothing here waits for the driver: a software rasteriser compiles while
// the page fetches and decodes the first tiles, until `linked` asks for the result.
function startShader(gl, type, source) {
  const shader = gl.createShader(type);
  gl.shaderSource(shader, source);
  gl.compileShader(shader);
  return shader;
}

function startProgram(gl, vertex, fragmentSource) {
  const program = gl.createProgram();
  gl.attachShader(program, vertex);
  gl.attachShader(program, startShader(gl, gl.FRAGMENT_SHADER, fragmentSource));
  gl.linkProgram(program);
  return program;
}

// A started program once linked (this waits for the driver): its active uniforms by name ({loc,
// type}; an array by its name without [0]) and its samplers, its Lights block bound at 0 (its size
// checked against what the page packs: the lights, then two ints; drivers differ on the padding
// after them).  A shader that did not compile is named: `label` for the fragment.
function linked(gl, program, label, manifest) {
  if (!gl.getProgramParameter(program, gl.LINK_STATUS)) {
    for (const shader of gl.getAttachedShaders(program)) {
      if (gl.getShaderParameter(shader, gl.COMPILE_STATUS)) continue;
      const which = gl.getShaderParameter(shader, gl.SHADER_TYPE) === gl.VERTEX_SHADER ? 'vertex' : label;
      throw new PageError(`The ${which} shader does not compile on this browser:\n${gl.getShaderInfoLog(shader)}`);
    }
    throw new PageError(`The ${label} program does not link: ${gl.getProgramInfoLog(program)}`);
  }
  const uniforms = new Map();
  const samplers = [];
  for (let i = 0; i < gl.getProgramParameter(program, gl.ACTIVE_UNIFORMS); i++) {
    const info = gl.getActiveUniform(program, i);
    const loc = gl.getUniformLocation(program, info.name);
    if (loc === null) continue; // a member of the lights' block
    uniforms.set(info.name.replace(/\[0\]$/, ''), { loc, type: info.type });
    if (info.type === gl.SAMPLER_2D) samplers.push(info.name);
  }
  const block = gl.getUniformBlockIndex(program, 'Lights');
  if (block !== gl.INVALID_INDEX) {
    const size = gl.getActiveUniformBlockParameter(program, block, gl.UNIFORM_BLOCK_DATA_SIZE);
    const packed = manifest.max_lights * 32 + 8;
    if (size < packed || size > manifest.lights_block_bytes) {
      throw new PageError(`the Lights block is ${size} bytes; the page packs ${packed} (of ${manifest.lights_block_bytes})`);
    }
    gl.uniformBlockBinding(program, block, 0);
  }
  return { program, uniforms, samplers };
}

// Set uniform `name` of `prog` to `value` by its declared type; one the program lacks is skipped.
function setUniform(gl, prog, name, value) {
  const u = prog.uniforms.get(name);
  if (!u) return;
  switch (u.type) {
    case gl.FLOAT: gl.uniform1f(u.loc, value); break;
    case gl.BOOL: case gl.INT: case gl.SAMPLER_2D: gl.uniform1i(u.loc, Number(value)); break;
    case gl.FLOAT_VEC2: gl.uniform2fv(u.loc, value); break;
    case gl.FLOAT_VEC3: gl.uniform3fv(u.loc, value); break;
    case gl.FLOAT_VEC4: gl.uniform4fv(u.loc, value); break;
    case gl.FLOAT_MAT4: gl.uniformMatrix4fv(u.loc, false, value); break;
    default: throw new PageError(`uniform ${name}: type ${u.type} is not set by the page`);
  }
}

// Column-major matrix taking image pixels (x right, y down) of `rect` = [x0, y0, x1, y1] to clip space.
export function imageToClip(rect) {
  const [x0, y0, x1, y1] = rect;
  const sx = 2 / (x1 - x0), sy = -2 / (y1 - y0);
  return new Float32Array([sx, 0, 0, 0, 0, sy, 0, 0, 0, 0, 1, 0, -1 - x0 * sx, 1 - y0 * sy, 0, 1]);
}

export class Renderer {
  constructor(gl, manifest) {
    this.gl = gl;
    this.manifest = manifest;
    this.programs = new Map(); // key -> linked program
    this.started = new Map(); // key -> program handed to the driver, not yet linked
    this.vertex = startShader(gl, gl.VERTEX_SHADER, manifest.vertex);
    this.buffer = gl.createBuffer();
    this.vao = gl.createVertexArray();
    this.lights = gl.createBuffer();
    gl.bindBuffer(gl.UNIFORM_BUFFER, this.lights);
    gl.bufferData(gl.UNIFORM_BUFFER, manifest.lights_block_bytes, gl.DYNAMIC_DRAW);
    this.tables = new Map();
    this.passes = new Map(); // model -> its per-light pass: program, target texture, framebuffer
    for (const model of manifest.models) {
      if (model.light_pass) this.passes.set(model.name, this.lightPass(model));
      for (const [name, t] of Object.entries(model.tables)) {
        const tex = gl.createTexture();
        gl.bindTexture(gl.TEXTURE_2D, tex);
        gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGB32F, t.columns, t.rows, 0, gl.RGB, gl.FLOAT, new Float32Array(t.data));
        for (const p of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D, p, gl.NEAREST);
        this.tables.set(name, tex);
      }
    }
  }

  // A model's per-light table pass (the RBF's basis at each light, rbf_lit.frag): a (columns x
  // max_lights) RGBA32F texture the model's program reads as a table.
  lightPass(model) {
    const gl = this.gl;
    const p = model.light_pass;
    if (!gl.getExtension('EXT_color_buffer_float')) {
      throw new PageError('This browser cannot render to float textures (EXT_color_buffer_float), which the RBF needs.');
    }
    const screen = startShader(gl, gl.VERTEX_SHADER, this.manifest.screen_vertex);
    const label = `${model.label} per-light`;
    const { program, uniforms, samplers } = linked(gl, startProgram(gl, screen, p.fragment), label, this.manifest);
    const texture = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, texture);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, p.columns, this.manifest.max_lights, 0, gl.RGBA, gl.FLOAT, null);
    for (const f of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D, f, gl.NEAREST);
    const fbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, texture, 0);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    this.tables.set(p.texture, texture);
    return { program, uniforms, samplers, fbo, columns: p.columns, model, vao: gl.createVertexArray() };
  }

  // Draw every model's per-light table for the lights of the block (before a frame's target is bound).
  drawLightPasses(count) {
    const gl = this.gl;
    for (const pass of this.passes.values()) {
      gl.bindFramebuffer(gl.FRAMEBUFFER, pass.fbo);
      gl.viewport(0, 0, pass.columns, Math.max(1, count));
      gl.disable(gl.SCISSOR_TEST);
      gl.useProgram(pass.program);
      gl.bindBufferBase(gl.UNIFORM_BUFFER, 0, this.lights);
      pass.samplers.forEach((name, unit) => {
        gl.activeTexture(gl.TEXTURE0 + unit);
        gl.bindTexture(gl.TEXTURE_2D, this.tables.get(name));
        setUniform(gl, pass, name, unit);
      });
      for (const [k, v] of Object.entries(pass.model.uniforms)) setUniform(gl, pass, k, v);
      gl.bindVertexArray(pass.vao);
      gl.drawArrays(gl.TRIANGLES, 0, 3);
    }
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  }

  model(name) {
    return this.manifest.models.find((m) => m.name === name);
  }

  // Hand the program of model `name` in view `viewId` to the driver (the view's #defines after the
  // source's #version) without waiting for it; `program` waits.
  start(name, viewId) {
    const key = `${name}/${viewId}`;
    if (!this.started.has(key) && !this.programs.has(key)) {
      const model = this.model(name);
      const view = model.views.find((v) => v.id === viewId) ?? model.views[0];
      const lines = model.fragment.split('\n');
      lines.splice(1, 0, ...view.defines.map((d) => `#define ${d}`));
      this.started.set(key, { program: startProgram(this.gl, this.vertex, lines.join('\n')), model, view });
    }
    return key;
  }

  // Whether the program of model `name` in view `viewId` is linked (asking waits for the driver).
  isLinked(name, viewId) {
    return this.programs.has(`${name}/${viewId}`);
  }

  // The linked program of model `name` in view `viewId`.
  program(name, viewId) {
    const key = this.start(name, viewId);
    if (this.programs.has(key)) return this.programs.get(key);
    const gl = this.gl;
    const { program: started, model, view } = this.started.get(key);
    this.started.delete(key);
    const { program, uniforms, samplers } = linked(gl, started, `${model.label} ${view.label}`, this.manifest);
    const attributes = {};
    for (const a of ['in_position', 'in_normal', 'in_tangent', 'in_bitangent', 'in_uv']) {
      attributes[a] = gl.getAttribLocation(program, a);
    }
    const prog = { program, uniforms, samplers, attributes, model, view };
    // the textures this view reads (a normals view reads fewer), each at its own unit
    prog.textures = samplers.filter((s) => !this.tables.has(s));
    const absent = prog.textures.find((s) => !(s in model.slots));
    if (absent) throw new PageError(`the ${model.label} program samples ${absent}, which manifest.json does not hold`);
    this.programs.set(key, prog);
    return prog;
  }

  // The lights' std140 block (viewer/lights.py BLOCK_DTYPE): MAX_LIGHTS x (vec4 vector, vec4 rgb),
  // then the count and the directional count; every light here is directional, white, intensity 1.
  // The models' per-light tables are drawn for them: call it before binding a frame's target.
  setLights(lights) {
    const key = JSON.stringify(lights);
    if (key === this.lightsKey) return; // the block and the tables hold these lights already
    this.lightsKey = key;
    const gl = this.gl;
    const max = this.manifest.max_lights;
    const data = new ArrayBuffer(this.manifest.lights_block_bytes);
    const f = new Float32Array(data), n = new Int32Array(data);
    lights.slice(0, max).forEach((l, i) => {
      f.set([l[0], l[1], l[2], 0, 1, 1, 1, 0], i * 8);
    });
    n[max * 8] = Math.min(lights.length, max);
    n[max * 8 + 1] = Math.min(lights.length, max);
    gl.bindBuffer(gl.UNIFORM_BUFFER, this.lights);
    gl.bufferSubData(gl.UNIFORM_BUFFER, 0, data);
    this.drawLightPasses(Math.min(lights.length, max));
  }

  // Draw `tiles` (each {rect: image pixels [x0, y0, x1, y1], uv: [u0, v0, u1, v1], textures: Map}) with
  // `prog`, the image rectangle `view` filling the viewport; `settings`: the frame's uniforms.
  draw(prog, tiles, view, settings) {
    const gl = this.gl;
    gl.useProgram(prog.program);
    gl.bindBufferBase(gl.UNIFORM_BUFFER, 0, this.lights);
    const model = prog.model;
    setUniform(gl, prog, 'u_view_projection', imageToClip(view));
    setUniform(gl, prog, 'u_uv_region', [0, 0, 1, 1]);
    setUniform(gl, prog, 'u_exposure', settings.exposure);
    setUniform(gl, prog, 'u_display_srgb', this.manifest.color_space === 'srgb');
    setUniform(gl, prog, 'u_encode', true);
    for (const k of ['kd', 'ks', 'exponent', 'gain']) setUniform(gl, prog, `u_${k}`, settings[k]);
    for (const [k, v] of Object.entries(model.uniforms)) setUniform(gl, prog, k, v);
    let unit = 0;
    const units = new Map();
    for (const s of prog.samplers) {
      setUniform(gl, prog, s, unit);
      units.set(s, unit);
      if (this.tables.has(s)) {
        gl.activeTexture(gl.TEXTURE0 + unit);
        gl.bindTexture(gl.TEXTURE_2D, this.tables.get(s));
      }
      const q = this.manifest.planes[s];
      if (q) {
        setUniform(gl, prog, `${s}_scale`, q.scale);
        setUniform(gl, prog, `${s}_offset`, q.offset);
      }
      unit++;
    }
    gl.bindVertexArray(this.vao);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.buffer);
    const a = prog.attributes;
    const constant = { in_normal: [0, 0, 1], in_tangent: [1, 0, 0], in_bitangent: [0, 1, 0] };
    for (const [name, v] of Object.entries(constant)) {
      if (a[name] >= 0) {
        gl.disableVertexAttribArray(a[name]);
        gl.vertexAttrib3f(a[name], ...v);
      }
    }
    if (a.in_position >= 0) {
      gl.enableVertexAttribArray(a.in_position);
      gl.vertexAttribPointer(a.in_position, 3, gl.FLOAT, false, 20, 0);
    }
    if (a.in_uv >= 0) {
      gl.enableVertexAttribArray(a.in_uv);
      gl.vertexAttribPointer(a.in_uv, 2, gl.FLOAT, false, 20, 12);
    }
    const data = new Float32Array(tiles.length * 30);
    tiles.forEach((t, i) => {
      const [x0, y0, x1, y1] = t.rect, [u0, v0, u1, v1] = t.uv;
      // two triangles counter-clockwise on screen (image y runs down, clip y up)
      const corners = [[x0, y0, u0, v0], [x0, y1, u0, v1], [x1, y0, u1, v0], [x1, y0, u1, v0], [x0, y1, u0, v1], [x1, y1, u1, v1]];
      corners.forEach((c, j) => data.set([c[0], c[1], 0, c[2], c[3]], i * 30 + j * 5));
    });
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STREAM_DRAW);
    tiles.forEach((t, i) => {
      for (const name of prog.textures) {
        gl.activeTexture(gl.TEXTURE0 + units.get(name));
        gl.bindTexture(gl.TEXTURE_2D, t.textures.get(name));
      }
      gl.drawArrays(gl.TRIANGLES, i * 6, 6);
    });
  }

  // A texture of a tile's packed channels (`data`: width x height x 4, row 0 the top): RGBA8 of
  // bytes, or RGBA32F of a Float32Array (filtered bilinearly where the browser can, else nearest),
  // clamped at its edges.
  upload(width, height, data) {
    const gl = this.gl;
    const tex = gl.createTexture();
    const float = data instanceof Float32Array;
    gl.bindTexture(gl.TEXTURE_2D, tex);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    if (float) gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, width, height, 0, gl.RGBA, gl.FLOAT, data);
    else gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, width, height, 0, gl.RGBA, gl.UNSIGNED_BYTE, data);
    if (this.floatLinear === undefined) this.floatLinear = Boolean(gl.getExtension('OES_texture_float_linear'));
    const filter = float && !this.floatLinear ? gl.NEAREST : gl.LINEAR;
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, filter);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, filter);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    return tex;
  }
}
