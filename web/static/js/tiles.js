// The Deep Zoom pyramids of the plane images (web/planes.py): which tiles a view needs at which level,
// and a cache that fetches them (a few at a time, the coarse ones first), decodes them, packs each
// texture's four channels from the images its slots name, and lets the least recently used go.

import { PageError } from './gl.js';

export class Pyramid {
  constructor(manifest) {
    this.width = manifest.width;
    this.height = manifest.height;
    this.tile = manifest.tile_size;
    this.overlap = manifest.overlap;
    this.top = manifest.levels - 1;
    this.sizes = [];
    for (let k = 0; k <= this.top; k++) {
      const f = 2 ** (this.top - k);
      this.sizes.push([Math.ceil(this.width / f), Math.ceil(this.height / f)]);
    }
    // the coarsest level drawn: the finest that holds the whole image in one tile (the levels
    // below it are smaller than a tile, down to a pixel: nothing to see while the others arrive)
    this.first = this.sizes.findLastIndex(([w, h]) => w <= this.tile && h <= this.tile);
  }

  // The level whose pixels are about the screen's at `zoom` screen pixels per image pixel (the
  // nearest in scale: a level pixel is between 0.7 and 1.4 screen pixels unless the image ends).
  levelFor(zoom) {
    const k = this.top - Math.round(Math.log2(1 / zoom));
    return Math.min(Math.max(k, this.first), this.top);
  }

  scale(k) {
    return 2 ** (this.top - k);
  }

  // The tiles of level k over the image rectangle [x0, y0, x1, y1] (image pixels).
  tilesIn(k, rect) {
    const f = this.scale(k) * this.tile;
    const [w, h] = this.sizes[k];
    const c0 = Math.max(0, Math.floor(rect[0] / f)), r0 = Math.max(0, Math.floor(rect[1] / f));
    const c1 = Math.min(Math.ceil(w / this.tile), Math.ceil(rect[2] / f));
    const r1 = Math.min(Math.ceil(h / this.tile), Math.ceil(rect[3] / f));
    const out = [];
    for (let r = r0; r < r1; r++) for (let c = c0; c < c1; c++) out.push({ k, c, r });
    return out;
  }

  // Where tile t lies: its own pixels in image pixels, and their uv in its texture (overlap included).
  geometry(t) {
    const f = this.scale(t.k);
    const [w, h] = this.sizes[t.k];
    const x0 = t.c * this.tile, y0 = t.r * this.tile;
    const x1 = Math.min(x0 + this.tile, w), y1 = Math.min(y0 + this.tile, h);
    const tx0 = Math.max(0, x0 - this.overlap), ty0 = Math.max(0, y0 - this.overlap);
    const tx1 = Math.min(w, x1 + this.overlap), ty1 = Math.min(h, y1 + this.overlap);
    // a level rounds its size up: its last pixels may reach past the image, cut at its edge
    const ix1 = Math.min(x1 * f, this.width), iy1 = Math.min(y1 * f, this.height);
    const ux1 = x0 + (ix1 - x0 * f) / f, uy1 = y0 + (iy1 - y0 * f) / f;
    return {
      rect: [x0 * f, y0 * f, ix1, iy1],
      uv: [(x0 - tx0) / (tx1 - tx0), (y0 - ty0) / (ty1 - ty0), (ux1 - tx0) / (tx1 - tx0), (uy1 - ty0) / (ty1 - ty0)],
    };
  }

  parent(t) {
    return t.k > this.first ? { k: t.k - 1, c: t.c >> 1, r: t.r >> 1 } : null;
  }

  url(image, t) {
    return `planes/${image.name}_files/${t.k}/${t.c}_${t.r}.${image.format}`;
  }
}

const key = (t) => `${t.k}/${t.c}/${t.r}`;

export class TileCache {
  // renderer: uploads bitmaps; onLoad(): a tile arrived; onError(message): one could not be read
  constructor(pyramid, renderer, onLoad, onError, { concurrency = 8, capacity = 3000 } = {}) {
    this.pyramid = pyramid;
    this.renderer = renderer;
    this.onLoad = onLoad;
    this.onError = onError;
    this.concurrency = concurrency;
    this.capacity = capacity; // textures kept at most
    this.entries = new Map(); // key -> {tile, textures: Map name -> texture, used}
    this.queue = []; // [{tile, name}] not yet fetched
    this.pending = new Set(); // `${key}:${name}` queued or in flight
    this.running = 0;
    this.waiters = []; // load()s to check again when a fetch ends
    this.fetched = []; // every URL fetched, in order (what tests count)
    this.clock = 0;
    this.failed = false;
  }

  entry(t) {
    const k = key(t);
    if (!this.entries.has(k)) this.entries.set(k, { tile: t, images: new Map(), textures: new Map(), used: 0 });
    return this.entries.get(k);
  }

  // Tile t's textures `names` of `model` if all are there (marking it used), else null after asking
  // for the images they are missing.
  get(t, model, names) {
    const e = this.entry(t);
    e.used = ++this.clock;
    let ready = true;
    for (const name of names) {
      if (e.textures.has(name)) continue;
      const images = model.slots[name].filter((s) => s !== null).flatMap((s) => (s.length === 4 ? [s[0], s[2]] : [s[0]])).map((i) => model.images[i]);
      const missing = images.filter((im) => !e.images.has(im.name));
      if (!missing.length) {
        this.build(e, model, name);
        continue;
      }
      ready = false;
      for (const image of missing) {
        const id = `${key(t)}:${image.name}`;
        if (!this.pending.has(id) && !this.failed) {
          this.pending.add(id);
          this.queue.push({ tile: t, image, id });
        }
      }
    }
    if (!ready) this.pump();
    return ready ? e : null;
  }

  // Texture `name` of entry e from its images: slot s is channel c of image i (8 bits), or the
  // high and low bytes of a 16-bit word (two of them), or 0.  An RGBA8 texture of bytes, or where a
  // slot is 16-bit an RGBA32F one of word / 65535 (byte / 255 for the others): the unit the
  // shader's offset + scale * unit reads.
  build(e, model, name) {
    const slots = model.slots[name];
    const first = e.images.get(model.images[slots.find((s) => s !== null)[0]].name);
    const { width, height } = first;
    const wide = slots.some((s) => s !== null && s.length === 4);
    const out = wide ? new Float32Array(width * height * 4) : new Uint8Array(width * height * 4);
    const data = (i) => e.images.get(model.images[i].name).data;
    slots.forEach((slot, s) => {
      if (slot === null) return;
      const src = data(slot[0]);
      if (slot.length === 4) {
        const lo = data(slot[2]);
        for (let p = s, q = slot[1], r = slot[3]; p < out.length; p += 4, q += 4, r += 4) out[p] = (src[q] * 256 + lo[r]) / 65535;
      } else if (wide) {
        for (let p = s, q = slot[1]; p < out.length; p += 4, q += 4) out[p] = src[q] / 255;
      } else {
        for (let p = s, q = slot[1]; p < out.length; p += 4, q += 4) out[p] = src[q];
      }
    });
    e.textures.set(name, this.renderer.upload(width, height, out));
    // an image every texture of the model built from it has no further use
    model.images.forEach((image, i) => {
      if (!e.images.has(image.name)) return;
      const users = Object.entries(model.slots).filter(([, sl]) => sl.some((x) => x !== null && (x[0] === i || x[2] === i)));
      if (users.every(([t]) => e.textures.has(t))) e.images.delete(image.name);
    });
  }

  // Whether any tile's image or texture has arrived.
  holdsAny() {
    for (const e of this.entries.values()) if (e.images.size || e.textures.size) return true;
    return false;
  }

  // The built textures of t (null if some are missing), without asking for any.
  peek(t, names) {
    const e = this.entries.get(key(t));
    if (!e || !names.every((n) => e.textures.has(n))) return null;
    e.used = ++this.clock;
    return e;
  }

  // A promise of t's textures `names` of `model`.
  load(t, model, names) {
    return new Promise((resolve, reject) => {
      const check = () => {
        if (this.failed) return reject(new PageError('a tile could not be read'));
        const e = this.get(t, model, names);
        if (e) resolve(e);
        else this.waiters.push(check);
      };
      check();
    });
  }

  pump() {
    // coarse levels first: they are drawn while the finer ones arrive
    this.queue.sort((a, b) => a.tile.k - b.tile.k);
    while (this.running < this.concurrency && this.queue.length) {
      const job = this.queue.shift();
      this.running++;
      this.fetchOne(job).finally(() => {
        this.running--;
        this.pending.delete(job.id);
        this.pump();
        const waiting = this.waiters.splice(0);
        waiting.forEach((w) => w());
        this.onLoad();
      });
    }
  }

  async fetchOne({ tile, image }) {
    const url = this.pyramid.url(image, tile);
    this.fetched.push(url);
    try {
      const response = await fetch(url);
      if (!response.ok) throw new PageError(`${url}: the server answered ${response.status} ${response.statusText}`);
      const blob = await response.blob();
      // the bytes as stored: no colour conversion (they are coefficients, not colours)
      const bitmap = await createImageBitmap(blob, { premultiplyAlpha: 'none', colorSpaceConversion: 'none' });
      const canvas = new OffscreenCanvas(bitmap.width, bitmap.height);
      const g = canvas.getContext('2d', { willReadFrequently: true });
      g.drawImage(bitmap, 0, 0);
      bitmap.close();
      this.entry(tile).images.set(image.name, g.getImageData(0, 0, canvas.width, canvas.height));
      this.evict();
    } catch (err) {
      if (this.failed) return;
      this.failed = true;
      const what = err instanceof PageError ? err.message : `${url}: ${err.message || err}`;
      this.onError(`A tile of the image could not be read: ${what}. The folder is incomplete or damaged: export it again (cbm export MODEL --format web -o FOLDER).`);
    }
  }

  // Let the least recently used tiles go while more than `capacity` textures are held.
  evict() {
    let held = 0;
    for (const e of this.entries.values()) held += e.textures.size + e.images.size;
    if (held <= this.capacity) return;
    const old = [...this.entries.values()].filter((e) => e.tile.k > this.pyramid.first).sort((a, b) => a.used - b.used);
    for (const e of old) {
      if (held <= this.capacity * 0.8) break;
      for (const tex of e.textures.values()) this.renderer.gl.deleteTexture(tex);
      held -= e.textures.size + e.images.size;
      this.entries.delete(key(e.tile));
    }
  }
}
