// The view's state and its place in the URL: #model=cbm&view=model&light=0.31,0.20,0.93&zoom=2&x=..&y=..
// A link with the hash opens the same view.  Several lights: light=a,b,c;d,e,f.  zoom is screen pixels
// per image pixel (absent: the whole image fitted); x, y the image point at the view's centre.

export function normalise(v) {
  const n = Math.hypot(v[0], v[1], v[2]);
  return n > 0 ? [v[0] / n, v[1] / n, v[2] / n] : [0, 0, 1];
}

// The light toward (u, v) of the unit disk (the disk's centre: straight above), pulled onto the rim
// if outside it.
export function lightFromDisk(u, v) {
  const r = Math.hypot(u, v);
  if (r >= 1) return [u / r, v / r, 0];
  return [u, v, Math.sqrt(1 - r * r)];
}

export function defaultState(manifest) {
  const first = manifest.models[0].name;
  return {
    model: manifest.own_model && manifest.models.some((m) => m.name === manifest.own_model) ? manifest.own_model : first,
    view: 'model',
    right: '',
    split: 0.5,
    lights: [normalise([0.3, 0.3, 0.9])],
    active: 0,
    zoom: null,
    x: manifest.width / 2,
    y: manifest.height / 2,
    exposure: 1,
    kd: manifest.enhance.kd,
    ks: manifest.enhance.ks,
    exponent: manifest.enhance.exponent,
    gain: manifest.enhance.gain,
  };
}

const fmt = (v) => String(Math.round(v * 1e4) / 1e4);

export function toHash(s, manifest) {
  const p = new URLSearchParams();
  p.set('model', s.model);
  if (s.view !== 'model') p.set('view', s.view);
  if (s.right) p.set('split', `${s.right},${fmt(s.split)}`);
  p.set('light', s.lights.map((l) => l.map(fmt).join(',')).join(';'));
  if (s.zoom !== null) {
    p.set('zoom', fmt(s.zoom));
    p.set('x', fmt(s.x));
    p.set('y', fmt(s.y));
  }
  if (s.exposure !== 1) p.set('exposure', fmt(s.exposure));
  for (const k of ['kd', 'ks', 'exponent', 'gain']) if (s[k] !== manifest.enhance[k]) p.set(k, fmt(s[k]));
  return '#' + p.toString().replaceAll('%2C', ',').replaceAll('%3B', ';');
}

function numbers(text, count) {
  const v = text.split(',').map(Number);
  return v.length === count && v.every(Number.isFinite) ? v : null;
}

// The state a hash describes, starting from `base`; what it gets wrong is listed in `problems`.
export function fromHash(hash, manifest, base) {
  const s = { ...base, lights: base.lights.slice() };
  const problems = [];
  const p = new URLSearchParams(hash.replace(/^#/, ''));
  const names = manifest.models.map((m) => m.name);
  if (p.has('model')) {
    if (names.includes(p.get('model'))) s.model = p.get('model');
    else problems.push(`model=${p.get('model')}: this image holds ${names.join(', ')}`);
  }
  if (p.has('view')) s.view = p.get('view');
  const model = manifest.models.find((m) => m.name === s.model);
  if (!model.views.some((v) => v.id === s.view)) {
    if (p.has('view')) problems.push(`view=${s.view}: the ${model.label} has ${model.views.map((v) => v.id).join(', ')}`);
    s.view = 'model';
  }
  if (p.has('split')) {
    const [right, at] = p.get('split').split(',');
    const f = Number(at ?? 0.5);
    if (names.includes(right) && Number.isFinite(f)) {
      s.right = right;
      s.split = Math.min(Math.max(f, 0), 1);
    } else problems.push(`split=${p.get('split')}: give split=MODEL,FRACTION`);
  }
  if (p.has('light')) {
    const lights = p.get('light').split(';').map((t) => numbers(t, 3));
    if (lights.length && lights.length <= manifest.max_lights && lights.every((l) => l !== null)) {
      s.lights = lights.map(normalise);
      s.active = 0;
    } else problems.push(`light=${p.get('light')}: give x,y,z of each light, ; between lights`);
  }
  for (const k of ['zoom', 'x', 'y', 'exposure', 'kd', 'ks', 'exponent', 'gain']) {
    if (!p.has(k)) continue;
    const v = Number(p.get(k));
    if (Number.isFinite(v) && (k !== 'zoom' || v > 0)) s[k] = v;
    else problems.push(`${k}=${p.get(k)}: not a number`);
  }
  return { state: s, problems };
}
