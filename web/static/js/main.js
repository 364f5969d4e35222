// The page: reads manifest.json, draws the view from the tiles it needs, keeps the view in the URL.
// The root element's data-state is "ready" while the view is completely drawn (every tile in view
// at its final level) and empty while it is not; errors show in #message, in words.

import { createContext, PageError, Renderer } from './gl.js';
import { defaultState, fromHash, lightFromDisk, toHash } from './state.js';
import { Pyramid, TileCache } from './tiles.js';
import { Controls } from './ui.js';

const root = document.getElementById('cbm');
const canvas = document.getElementById('view');
const message = document.getElementById('message');

// The canvas's size in device pixels.
function canvasSize() {
  return [Math.max(1, Math.round(canvas.clientWidth * devicePixelRatio)), Math.max(1, Math.round(canvas.clientHeight * devicePixelRatio))];
}

// The canvas's drawing buffer made its size in device pixels.  A resize waits for the GPU to
// finish what it was given (on a software rasteriser, a program's compile): the page sizes the
// canvas before it starts any.
function fitCanvas() {
  const [width, height] = canvasSize();
  if (canvas.width !== width || canvas.height !== height) {
    canvas.width = width;
    canvas.height = height;
  }
  return [width, height];
}

// The split's divider, two pixels white left and right of where the right side starts, over rows
// y .. y + h of the bound target (scissor on).
function drawDivider(gl, sides, y, h) {
  if (sides.length < 2) return;
  gl.scissor(Math.max(0, sides[1][2] - 1), y, 2, h);
  gl.clearColor(1, 1, 1, 1);
  gl.clear(gl.COLOR_BUFFER_BIT);
}

function showError(text) {
  message.textContent = text;
  message.hidden = false;
  root.dataset.state = 'error';
}

const REQUIRED = ['width', 'height', 'levels', 'tile_size', 'overlap', 'models', 'planes', 'vertex'];

async function readManifest() {
  let response;
  try {
    response = await fetch('manifest.json');
  } catch (err) {
    throw new PageError(`manifest.json could not be fetched (${err.message}). Open the page through a web server: cbm serve FOLDER`);
  }
  if (!response.ok) throw new PageError(`manifest.json: the server answered ${response.status} ${response.statusText}; this folder is not a cbm web folder, or it is incomplete.`);
  let doc;
  try {
    doc = await response.json();
  } catch (err) {
    throw new PageError(`manifest.json is not valid JSON (${err.message}); export the folder again: cbm export MODEL --format web -o FOLDER`);
  }
  if (doc === null || typeof doc !== 'object' || doc.format !== 'cbm-web') {
    throw new PageError('manifest.json is not a cbm web manifest (its "format" is not "cbm-web"); export the folder again.');
  }
  const missing = REQUIRED.filter((k) => !(k in doc));
  if (missing.length) throw new PageError(`manifest.json lacks ${missing.join(', ')}; export the folder again.`);
  if (!Array.isArray(doc.models) || !doc.models.length) throw new PageError('manifest.json lists no model.');
  return doc;
}

class App {
  constructor(manifest) {
    this.manifest = manifest;
    fitCanvas();
    this.gl = createContext(canvas);
    this.renderer = new Renderer(this.gl, manifest);
    this.pyramid = new Pyramid(manifest);
    this.cache = new TileCache(this.pyramid, this.renderer, () => this.request(false), (m) => this.fail(m), { capacity: 900 });
    this.base = defaultState(manifest);
    const { state, problems } = fromHash(location.hash, manifest, this.base);
    this.state = state;
    if (problems.length) document.getElementById('status').textContent = `link: ${problems.join('; ')}`;
    this.frames = [];
    this.failed = false;
    this.scheduled = false;
    this.controls = new Controls(this);
    this.prefetch();
    for (const [model, viewId] of this.sides(canvasSize()[0])) this.renderer.start(model, viewId);
    window.addEventListener('resize', () => this.request());
    window.addEventListener('hashchange', () => {
      if (location.hash === this.hash) return;
      this.state = fromHash(location.hash, manifest, this.state).state;
      this.controls.sync();
      this.request();
    });
    this.request();
  }

  // Ask for the first view's tiles before its program compiles (a compile takes the main thread
  // for a while on a software rasteriser; the tiles arrive meanwhile).  The full model view reads
  // every texture of the model.
  prefetch() {
    const s = this.state;
    if (s.view !== 'model' || s.right) return;
    const model = this.renderer.model(s.model);
    const view = this.viewRect(...canvasSize());
    const k = this.pyramid.levelFor(view.zoom);
    for (const t of this.pyramid.tilesIn(k, view.rect)) this.cache.get(t, model, Object.keys(model.slots));
  }

  fail(text) {
    this.failed = true;
    showError(text);
  }

  // Redraw at the next frame; `changed`: the view changed (the URL follows, data-state clears).
  request(changed = true) {
    if (this.failed) return;
    if (changed) {
      root.dataset.state = '';
      this.hash = toHash(this.state, this.manifest);
      if (location.hash !== this.hash) history.replaceState(null, '', this.hash);
    }
    if (!this.scheduled) {
      this.scheduled = true;
      requestAnimationFrame((t) => {
        this.scheduled = false;
        this.frame(t);
      });
    }
  }

  set(changes) {
    Object.assign(this.state, changes);
    this.controls.sync();
    this.request();
  }

  // Screen pixels per image pixel of the view, and the image rectangle the canvas shows.
  viewRect(width, height) {
    const s = this.state;
    const fit = Math.min(width / this.manifest.width, height / this.manifest.height);
    const zoom = s.zoom === null ? fit : s.zoom * devicePixelRatio;
    const cx = s.zoom === null ? this.manifest.width / 2 : s.x;
    const cy = s.zoom === null ? this.manifest.height / 2 : s.y;
    return { zoom, rect: [cx - width / 2 / zoom, cy - height / 2 / zoom, cx + width / 2 / zoom, cy + height / 2 / zoom] };
  }

  // The sides drawn: [model, view, x0, x1] in canvas pixels.
  sides(width) {
    const s = this.state;
    if (!s.right) return [[s.model, s.view, 0, width]];
    const at = Math.round(s.split * width);
    const rightView = this.renderer.model(s.right).views.some((v) => v.id === s.view) ? s.view : 'model';
    return [[s.model, s.view, 0, at], [s.right, rightView, at, width]];
  }

  // Draw the tiles of `prog` over `rect` at level k: those not loaded yet drawn from the finest
  // ancestor that is; true when every tile was drawn at level k.
  drawSide(prog, k, rect, settings) {
    const names = prog.textures;
    const finals = [], coarse = new Map();
    let complete = true;
    for (const t of this.pyramid.tilesIn(k, rect)) {
      const e = this.cache.get(t, prog.model, names);
      if (e) {
        finals.push({ ...this.pyramid.geometry(t), textures: e.textures });
        continue;
      }
      complete = false;
      for (let p = this.pyramid.parent(t); p; p = this.pyramid.parent(p)) {
        const pe = p.k === this.pyramid.first ? this.cache.get(p, prog.model, names) : this.cache.peek(p, names);
        if (pe) {
          coarse.set(`${p.k}/${p.c}/${p.r}`, { k: p.k, ...this.pyramid.geometry(p), textures: pe.textures });
          break;
        }
      }
    }
    const under = [...coarse.values()].sort((a, b) => a.k - b.k);
    this.renderer.draw(prog, [...under, ...finals], rect, settings);
    return complete;
  }

  frame(time) {
    if (this.failed) return;
    const [width, height] = fitCanvas();
    const start = performance.now();
    let complete;
    try {
      complete = this.render(null, width, height);
    } catch (err) {
      this.fail(err instanceof PageError ? err.message : `The view could not be drawn: ${err.message}`);
      return;
    }
    this.frames.push(performance.now() - start);
    if (this.frames.length > 30) this.frames.shift();
    this.controls.showTiming(this.frames);
    if (complete && !this.cache.failed) root.dataset.state = 'ready';
  }

  settings() {
    const s = this.state;
    return { exposure: s.exposure, kd: s.kd, ks: s.ks, exponent: s.exponent, gain: s.gain };
  }

  // One frame into `fbo` (null: the canvas) of width x height; true when it is complete.
  render(fbo, width, height, view = this.viewRect(width, height)) {
    const gl = this.gl;
    this.renderer.setLights(this.state.lights);
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    gl.viewport(0, 0, width, height);
    gl.disable(gl.SCISSOR_TEST);
    gl.disable(gl.DEPTH_TEST);
    gl.clearColor(0, 0, 0, 1);
    gl.clear(gl.COLOR_BUFFER_BIT);
    const k = this.pyramid.levelFor(view.zoom);
    let complete = true;
    gl.enable(gl.SCISSOR_TEST);
    const sides = this.sides(width);
    for (const [model, viewId, x0, x1] of sides) {
      if (x1 <= x0) continue;
      gl.scissor(x0, 0, x1 - x0, height);
      // until a tile is in there is nothing to draw, and no need to wait for the driver's compile
      if (!this.renderer.isLinked(model, viewId) && !this.cache.holdsAny()) {
        complete = false;
        continue;
      }
      const prog = this.renderer.program(model, viewId);
      complete = this.drawSide(prog, k, view.rect, this.settings()) && complete;
    }
    drawDivider(gl, sides, 0, height);
    gl.disable(gl.SCISSOR_TEST);
    return complete;
  }

  // The current render at the model's full resolution, as PNG bytes (what cbm relight writes for the
  // same lights): drawn band by band of full-resolution tiles into one framebuffer, then read back.
  async savedImage() {
    const gl = this.gl;
    const { width, height } = this.manifest;
    const max = gl.getParameter(gl.MAX_RENDERBUFFER_SIZE);
    if (width > max || height > max) throw new PageError(`the image is ${width}x${height}; this browser renders at most ${max} pixels a side`);
    const rb = gl.createRenderbuffer();
    gl.bindRenderbuffer(gl.RENDERBUFFER, rb);
    gl.renderbufferStorage(gl.RENDERBUFFER, gl.RGBA8, width, height);
    const fbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.RENDERBUFFER, rb);
    const pixels = new Uint8Array(width * height * 4);
    try {
      const top = this.pyramid.top;
      const tile = this.pyramid.tile;
      const rows = Math.ceil(height / tile);
      const sides = this.sides(width);
      for (let r = 0; r < rows; r++) {
        const band = [0, r * tile, width, Math.min((r + 1) * tile, height)];
        const tiles = this.pyramid.tilesIn(top, band);
        const loaded = [];
        for (const [model, viewId] of sides) {
          const prog = this.renderer.program(model, viewId);
          loaded.push(await Promise.all(tiles.map((t) => this.cache.load(t, prog.model, prog.textures))));
        }
        this.renderer.setLights(this.state.lights);
        gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
        gl.viewport(0, 0, width, height);
        gl.disable(gl.DEPTH_TEST);
        gl.enable(gl.SCISSOR_TEST);
        sides.forEach(([model, viewId, x0, x1], i) => {
          // GL's rows count from the bottom: this band's are height - band[3] .. height - band[1]
          gl.scissor(x0, height - band[3], x1 - x0, band[3] - band[1]);
          const prog = this.renderer.program(model, viewId);
          const quads = tiles.map((t, j) => ({ ...this.pyramid.geometry(t), textures: loaded[i][j].textures }));
          this.renderer.draw(prog, quads, [0, 0, width, height], this.settings());
        });
        drawDivider(gl, sides, height - band[3], band[3] - band[1]);
        gl.disable(gl.SCISSOR_TEST);
      }
      gl.readPixels(0, 0, width, height, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    } finally {
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      gl.deleteFramebuffer(fbo);
      gl.deleteRenderbuffer(rb);
    }
    const image = new ImageData(width, height);
    const stride = width * 4;
    for (let y = 0; y < height; y++) image.data.set(pixels.subarray((height - 1 - y) * stride, (height - y) * stride), y * stride);
    const out = new OffscreenCanvas(width, height);
    out.getContext('2d').putImageData(image, 0, 0);
    const blob = await out.convertToBlob({ type: 'image/png' });
    this.request(false);
    return blob;
  }

  async save() {
    const status = document.getElementById('status');
    status.textContent = 'rendering the image at full resolution...';
    try {
      const blob = await this.savedImage();
      const a = document.createElement('a');
      a.href = URL.createObjectURL(blob);
      const s = this.state;
      a.download = `${(this.manifest.source || 'image').replace(/\.[^.]*$/, '')}_${s.model}${s.right ? '_' + s.right : ''}.png`;
      document.body.appendChild(a);
      a.click();
      a.remove();
      setTimeout(() => URL.revokeObjectURL(a.href), 10000);
      status.textContent = `saved ${a.download} (${this.manifest.width}x${this.manifest.height})`;
    } catch (err) {
      status.textContent = `could not save the image: ${err.message}`;
    }
  }

  // Milliseconds a frame of the current view takes, drawn `n` times with the GPU waited for.
  bench(n = 20) {
    const gl = this.gl;
    const width = canvas.width, height = canvas.height;
    const px = new Uint8Array(4);
    this.render(null, width, height);
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const start = performance.now();
    for (let i = 0; i < n; i++) {
      this.render(null, width, height);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    }
    return (performance.now() - start) / n;
  }

  // The light toward a canvas point seen as the light's hemisphere (Shift+drag in the image).
  lightAt(px, py) {
    const r = canvas.getBoundingClientRect();
    const half = Math.min(r.width, r.height) / 2;
    return lightFromDisk((px - r.left - r.width / 2) / half, -(py - r.top - r.height / 2) / half);
  }
}

async function start() {
  try {
    const manifest = await readManifest();
    document.getElementById('title').textContent = manifest.source || 'Relightable image';
    const app = new App(manifest);
    window.cbm = app; // for scripts and tests: cbm.state, cbm.set({...}), cbm.savedImage(), cbm.bench()
  } catch (err) {
    showError(err instanceof PageError ? err.message : `The page could not start: ${err.message}`);
    if (!(err instanceof PageError)) console.warn(err);
  }
}

start();
