// The page's controls: the panel, the light disk, mouse, wheel, touch and keyboard on the image, the
// help overlay.  The keys follow the desktop viewer's where they mean the same here.

import { lightFromDisk } from './state.js';

const $ = (id) => document.getElementById(id);

const KEYS = [
  ['1 .. 9', 'show the model of that number in the list'],
  ['C', 'next view of the model (components, normals, enhancements)'],
  ['V', 'split view on / off (the divider: drag it)'],
  ['A / Insert', 'add a light'],
  ['Delete', 'remove the selected light'],
  ['] / [', 'select the next / previous light'],
  ['+ / -', 'exposure +/- 1/4 stop'],
  ['arrows', 'pan'],
  ['PageUp / PageDown', 'zoom in / out'],
  ['Z', 'zoom 1:1: one image pixel a screen pixel'],
  ['R', 'reset zoom, exposure and divider'],
  ['Ctrl+S', 'save the image at full resolution (PNG)'],
  ['H / F1', 'this help'],
  ['Esc', 'close the help'],
];

const MOUSE = [
  ['drag', 'pan'],
  ['Shift+drag', 'move the selected light: the view is its hemisphere, the centre straight above'],
  ['wheel / pinch', 'zoom about the pointer'],
  ['drag the divider', 'move the split'],
  ['drag on the disk', 'move the selected light (the disk is the hemisphere seen from above)'],
  ['double-click', 'fit the image to the window'],
];

const fmt = (v) => v.toFixed(2);

export class Controls {
  constructor(app) {
    this.app = app;
    const m = app.manifest;
    const options = (select, items) => {
      select.replaceChildren(...items.map(([value, label]) => new Option(label, value)));
    };
    options($('model'), m.models.map((x) => [x.name, x.label]));
    options($('right'), m.models.map((x) => [x.name, x.label]));
    $('model').addEventListener('change', (e) => this.showModel(e.target.value));
    $('viewmode').addEventListener('change', (e) => app.set({ view: e.target.value }));
    $('split').addEventListener('change', (e) => this.split(e.target.checked));
    $('right').addEventListener('change', (e) => app.set({ right: e.target.value }));
    $('exposure').addEventListener('input', (e) => app.set({ exposure: 2 ** Number(e.target.value) }));
    for (const k of ['kd', 'ks', 'exponent', 'gain']) $(k).addEventListener('input', (e) => app.set({ [k]: Number(e.target.value) }));
    $('add-light').addEventListener('click', () => this.addLight());
    $('remove-light').addEventListener('click', () => this.removeLight());
    $('save').addEventListener('click', () => app.save());
    $('help-button').addEventListener('click', () => this.toggleHelp());
    $('help').innerHTML =
      '<h2>Keys</h2><table>' + KEYS.map(([k, w]) => `<tr><td>${k}</td><td>${w}</td></tr>`).join('') + '</table>' +
      '<h2>Mouse and touch</h2><table>' + MOUSE.map(([k, w]) => `<tr><td>${k}</td><td>${w}</td></tr>`).join('') + '</table>' +
      '<p>The view lives in the address: copy it to share this view.</p>';
    this.pointers = new Map();
    this.bindDisk();
    this.bindImage();
    window.addEventListener('keydown', (e) => this.key(e));
    this.sync();
  }

  showModel(name) {
    const s = this.app.state;
    const views = this.app.renderer.model(name).views;
    this.app.set({ model: name, view: views.some((v) => v.id === s.view) ? s.view : 'model', right: s.right === name ? '' : s.right });
  }

  split(on) {
    const s = this.app.state;
    if (!on) return this.app.set({ right: '' });
    const other = this.app.manifest.models.find((x) => x.name !== s.model) ?? this.app.manifest.models[0];
    this.app.set({ right: other.name });
  }

  addLight() {
    const s = this.app.state;
    if (s.lights.length >= this.app.manifest.max_lights) return;
    const l = s.lights[s.active];
    this.app.set({ lights: [...s.lights, [-l[0], l[1], l[2]]], active: s.lights.length });
  }

  removeLight() {
    const s = this.app.state;
    if (s.lights.length <= 1) return;
    const lights = s.lights.filter((_, i) => i !== s.active);
    this.app.set({ lights, active: Math.min(s.active, lights.length - 1) });
  }

  moveLight(l) {
    const s = this.app.state;
    const lights = s.lights.slice();
    lights[s.active] = l;
    this.app.set({ lights });
  }

  toggleHelp(show) {
    const help = $('help');
    help.hidden = show === undefined ? !help.hidden : !show;
  }

  // The panel shows the state.
  sync() {
    const s = this.app.state;
    const model = this.app.renderer.model(s.model);
    $('model').value = s.model;
    $('viewmode').replaceChildren(...model.views.map((v) => new Option(v.label, v.id)));
    $('viewmode').value = s.view;
    $('split').checked = Boolean(s.right);
    $('right').disabled = !s.right;
    if (s.right) $('right').value = s.right;
    $('exposure').value = String(Math.log2(s.exposure));
    $('exposure-out').textContent = fmt(s.exposure);
    const enhance = s.view.startsWith('enhance-');
    $('enhance').hidden = !enhance;
    for (const label of $('enhance').querySelectorAll('label')) label.hidden = label.dataset.for !== s.view;
    for (const k of ['kd', 'ks', 'exponent', 'gain']) $(k).value = String(s[k]);
    $('lights').replaceChildren(
      ...s.lights.map((l, i) => {
        const b = document.createElement('button');
        b.type = 'button';
        b.textContent = `light ${i + 1}: ${l.map(fmt).join(', ')}`;
        b.setAttribute('aria-pressed', String(i === s.active));
        b.addEventListener('click', () => this.app.set({ active: i }));
        return b;
      }),
    );
    $('remove-light').disabled = s.lights.length <= 1;
    $('add-light').disabled = s.lights.length >= this.app.manifest.max_lights;
    this.drawDisk();
  }

  showTiming(frames) {
    const ms = frames.reduce((a, b) => a + b, 0) / frames.length;
    $('fps').textContent = `${ms.toFixed(1)} ms a frame (${(1000 / Math.max(ms, 1e-3)).toFixed(0)} fps)`;
  }

  drawDisk() {
    const c = $('disk');
    const g = c.getContext('2d');
    const r = c.width / 2 - 6;
    g.clearRect(0, 0, c.width, c.height);
    g.strokeStyle = '#555';
    g.fillStyle = '#222';
    g.beginPath();
    g.arc(c.width / 2, c.height / 2, r, 0, 2 * Math.PI);
    g.fill();
    g.stroke();
    for (const f of [Math.cos(Math.PI / 6), Math.cos(Math.PI / 3)]) {
      g.beginPath();
      g.arc(c.width / 2, c.height / 2, r * f, 0, 2 * Math.PI);
      g.stroke();
    }
    this.app.state.lights.forEach((l, i) => {
      g.fillStyle = i === this.app.state.active ? '#fc3' : '#aaa';
      g.beginPath();
      g.arc(c.width / 2 + l[0] * r, c.height / 2 - l[1] * r, i === this.app.state.active ? 6 : 4, 0, 2 * Math.PI);
      g.fill();
    });
  }

  bindDisk() {
    const c = $('disk');
    const at = (e) => {
      const b = c.getBoundingClientRect();
      const r = (b.width / 2) * (1 - 12 / c.width);
      return lightFromDisk((e.clientX - b.left - b.width / 2) / r, -(e.clientY - b.top - b.height / 2) / r);
    };
    c.addEventListener('pointerdown', (e) => {
      c.setPointerCapture(e.pointerId);
      // the light nearest the pointer becomes the selected one
      const l = at(e);
      let best = this.app.state.active, dist = Infinity;
      this.app.state.lights.forEach((x, i) => {
        const d = Math.hypot(x[0] - l[0], x[1] - l[1]);
        if (d < dist) [best, dist] = [i, d];
      });
      if (dist < 0.15) this.app.state.active = best;
      this.moveLight(l);
    });
    c.addEventListener('pointermove', (e) => {
      if (c.hasPointerCapture(e.pointerId)) this.moveLight(at(e));
    });
  }

  // The divider's x in canvas pixels (client units), or null without a split.
  dividerX() {
    const s = this.app.state;
    if (!s.right) return null;
    const b = this.app.gl.canvas.getBoundingClientRect();
    return b.left + s.split * b.width;
  }

  // Zoom by `factor` about the client point (px, py).
  zoomAbout(factor, px, py) {
    const app = this.app;
    const canvas = app.gl.canvas;
    const b = canvas.getBoundingClientRect();
    const { zoom, rect } = app.viewRect(canvas.width, canvas.height);
    const ix = rect[0] + ((px - b.left) / b.width) * (rect[2] - rect[0]);
    const iy = rect[1] + ((py - b.top) / b.height) * (rect[3] - rect[1]);
    const z = Math.min(Math.max((zoom / devicePixelRatio) * factor, 1 / 256), 64);
    const f = zoom / devicePixelRatio / z; // how much larger the view's extent becomes
    app.set({ zoom: z, x: ix + (app.state.zoom === null ? app.manifest.width / 2 - ix : app.state.x - ix) * f, y: iy + (app.state.zoom === null ? app.manifest.height / 2 - iy : app.state.y - iy) * f });
  }

  // Pan by (dx, dy) client pixels.
  pan(dx, dy) {
    const app = this.app;
    const canvas = app.gl.canvas;
    const { zoom, rect } = app.viewRect(canvas.width, canvas.height);
    const cx = (rect[0] + rect[2]) / 2, cy = (rect[1] + rect[3]) / 2;
    const z = zoom / devicePixelRatio;
    app.set({ zoom: z, x: cx - dx / z, y: cy - dy / z });
  }

  bindImage() {
    const canvas = this.app.gl.canvas;
    canvas.addEventListener('pointerdown', (e) => {
      canvas.setPointerCapture(e.pointerId);
      canvas.focus();
      const x = this.dividerX();
      const mode = e.shiftKey ? 'light' : x !== null && Math.abs(e.clientX - x) < 6 ? 'divider' : 'pan';
      this.pointers.set(e.pointerId, { x: e.clientX, y: e.clientY, mode });
      if (mode === 'light') this.moveLight(this.app.lightAt(e.clientX, e.clientY));
    });
    canvas.addEventListener('pointermove', (e) => {
      const p = this.pointers.get(e.pointerId);
      if (!p) {
        const x = this.dividerX();
        canvas.style.cursor = x !== null && Math.abs(e.clientX - x) < 6 ? 'col-resize' : 'grab';
        return;
      }
      if (this.pointers.size === 2) {
        // pinch: the distance between the two pointers zooms about their middle
        const [a, b] = [...this.pointers.values()];
        const before = Math.hypot(a.x - b.x, a.y - b.y);
        p.x = e.clientX;
        p.y = e.clientY;
        const after = Math.hypot(a.x - b.x, a.y - b.y);
        if (before > 0) this.zoomAbout(after / before, (a.x + b.x) / 2, (a.y + b.y) / 2);
        return;
      }
      const dx = e.clientX - p.x, dy = e.clientY - p.y;
      p.x = e.clientX;
      p.y = e.clientY;
      if (p.mode === 'light') this.moveLight(this.app.lightAt(e.clientX, e.clientY));
      else if (p.mode === 'divider') {
        const b = canvas.getBoundingClientRect();
        this.app.set({ split: Math.min(Math.max((e.clientX - b.left) / b.width, 0), 1) });
      } else this.pan(dx, dy);
    });
    const up = (e) => this.pointers.delete(e.pointerId);
    canvas.addEventListener('pointerup', up);
    canvas.addEventListener('pointercancel', up);
    canvas.addEventListener('wheel', (e) => {
      e.preventDefault();
      this.zoomAbout(Math.exp(-e.deltaY * 0.002), e.clientX, e.clientY);
    }, { passive: false });
    canvas.addEventListener('dblclick', () => this.app.set({ zoom: null }));
  }

  key(e) {
    if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) {
      if (e.key !== 'Escape' && !(e.ctrlKey && e.key.toLowerCase() === 's')) return;
    }
    const app = this.app, s = app.state;
    const canvas = app.gl.canvas;
    const b = canvas.getBoundingClientRect();
    const k = e.key;
    const lower = k.length === 1 ? k.toLowerCase() : k;
    if (e.ctrlKey || e.metaKey) {
      if (lower === 's') {
        e.preventDefault();
        app.save();
      }
      return;
    }
    const models = app.manifest.models;
    if (/^[1-9]$/.test(k) && Number(k) <= models.length) this.showModel(models[Number(k) - 1].name);
    else if (lower === 'c') {
      const views = app.renderer.model(s.model).views;
      const i = views.findIndex((v) => v.id === s.view);
      app.set({ view: views[(i + 1) % views.length].id });
    } else if (lower === 'v') this.split(!s.right);
    else if (lower === 'a' || k === 'Insert') this.addLight();
    else if (k === 'Delete') this.removeLight();
    else if (k === ']') app.set({ active: (s.active + 1) % s.lights.length });
    else if (k === '[') app.set({ active: (s.active + s.lights.length - 1) % s.lights.length });
    else if (k === '+' || k === '=') app.set({ exposure: s.exposure * 2 ** 0.25 });
    else if (k === '-') app.set({ exposure: s.exposure / 2 ** 0.25 });
    else if (k === 'ArrowLeft') this.pan(40, 0);
    else if (k === 'ArrowRight') this.pan(-40, 0);
    else if (k === 'ArrowUp') this.pan(0, 40);
    else if (k === 'ArrowDown') this.pan(0, -40);
    else if (k === 'PageUp') this.zoomAbout(1.25, b.left + b.width / 2, b.top + b.height / 2);
    else if (k === 'PageDown') this.zoomAbout(0.8, b.left + b.width / 2, b.top + b.height / 2);
    else if (lower === 'z') {
      const { rect } = app.viewRect(canvas.width, canvas.height);
      app.set({ zoom: 1 / devicePixelRatio, x: (rect[0] + rect[2]) / 2, y: (rect[1] + rect[3]) / 2 });
    } else if (lower === 'r') app.set({ zoom: null, exposure: 1, split: 0.5 });
    else if (lower === 'h' || k === 'F1') this.toggleHelp();
    else if (k === 'Escape') this.toggleHelp(false);
    else return;
    e.preventDefault();
  }
}
