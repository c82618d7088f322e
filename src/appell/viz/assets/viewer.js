// appell 3D viewer: a simulated run of any model that declares its geometry.
// Module loaded from a blob: URL by the bootstrap script of the page written by
// appell.viz.animation.write_html. Data: <script id="appell-data" type="application/json">.
// World axes are the ground frame F0 (z up). The scene (bodies made of primitives:
// cylinder, torus, box, sphere, rod, in body axes) comes from the model's geometry()
// (appell.models.geometry.Scene); per-frame body poses come precomputed (positions in m,
// quaternions x, y, z, w), and so do the traced points drawn on the ground.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const D = JSON.parse(document.getElementById('appell-data').textContent);
const F = D.frames;
const N = F.t.length;
const T0 = F.t[0];
const T_END = F.t[N - 1];
const viewer = (window.appellViewer = Object.assign(window.appellViewer || {}, {
  ready: false,
  frame: 0,
  nFrames: N,
  webgl: false,
  playing: false,
  firstFrameMs: null,
}));

const $ = (id) => document.getElementById(id);
const ui = {
  play: $('play'),
  slider: $('slider'),
  time: $('time'),
  speed: $('speed'),
  follow: $('follow'),
  reset: $('reset-view'),
  view: $('view'),
  plots: $('plots'),
  banner: $('end-banner'),
  msg: $('webgl-msg'),
  status: $('status'),
};

ui.slider.min = '0';
ui.slider.max = String(N - 1);
ui.slider.step = '1';
ui.slider.value = '0';
ui.status.textContent = D.status_line;
document.title = D.title;
$('title').textContent = D.title;

let frame = 0;
let playing = false;
let simTime = T0;
let needsRender = true;

function fmtTime(t) {
  return 't = ' + t.toFixed(3) + ' s';
}

function frameAt(t) {
  // frames are uniform at D.fps except that the last one is the run's final time
  const k = Math.floor((t - T0) * D.fps + 1e-3);
  if (t >= T_END - 1e-12) return N - 1;
  return Math.max(0, Math.min(N - 1, k));
}

// ------------------------------------------------------------------ 3D scene
const scene3d = { ok: false };

function webglAvailable() {
  try {
    const c = document.createElement('canvas');
    return !!(c.getContext('webgl2') || c.getContext('webgl'));
  } catch (e) {
    return false;
  }
}

const UP = { cylinder: [0, 1, 0], torus: [0, 0, 1] }; // three.js default axes

function primitiveMesh(p) {
  const mat = new THREE.MeshLambertMaterial({ color: p.color });
  if (p.opacity < 1) Object.assign(mat, { transparent: true, opacity: p.opacity, depthWrite: false });
  let geom;
  let from = null;
  let to = null;
  const mesh = new THREE.Mesh();
  if (p.kind === 'cylinder') {
    geom = new THREE.CylinderGeometry(p.radius, p.radius, p.length, 48);
    from = UP.cylinder;
    to = p.axis;
    mesh.position.fromArray(p.center);
  } else if (p.kind === 'torus') {
    geom = new THREE.TorusGeometry(p.radius, p.tube, 12, 64);
    from = UP.torus;
    to = p.axis;
    mesh.position.fromArray(p.center);
  } else if (p.kind === 'box') {
    geom = new THREE.BoxGeometry(p.size[0], p.size[1], p.size[2]);
    mesh.position.fromArray(p.center);
  } else if (p.kind === 'sphere') {
    geom = new THREE.SphereGeometry(p.radius, 16, 12);
    mesh.position.fromArray(p.center);
  } else if (p.kind === 'rod') {
    const a = new THREE.Vector3().fromArray(p.start);
    const b = new THREE.Vector3().fromArray(p.end);
    const d = b.clone().sub(a);
    geom = new THREE.CylinderGeometry(p.radius, p.radius, d.length(), 12);
    from = UP.cylinder;
    to = d.normalize().toArray();
    mesh.position.copy(a.add(b).multiplyScalar(0.5));
  } else {
    throw new Error('unknown primitive kind ' + p.kind);
  }
  if (from) {
    mesh.quaternion.setFromUnitVectors(new THREE.Vector3().fromArray(from), new THREE.Vector3().fromArray(to));
  }
  mesh.geometry = geom;
  mesh.material = mat;
  mesh.name = p.name;
  return mesh;
}

function buildScene() {
  const S = D.scene;
  const V = D.view;
  const renderer = new THREE.WebGLRenderer({ antialias: true });
  renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
  renderer.setClearColor(0xeef2f6, 1);
  ui.view.appendChild(renderer.domElement);
  renderer.domElement.id = 'scene';

  const scene = new THREE.Scene();
  scene.fog = new THREE.Fog(0xeef2f6, 15 * V.size, 70 * V.size);
  const camera = new THREE.PerspectiveCamera(40, 1, 0.01 * V.size, 800 * V.size);
  camera.up.set(0, 0, 1);

  scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 2.0));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(3, -4, 6);
  scene.add(sun);

  // ground: one plane with a tiled grid texture (1 m cells, 0.25 m minor lines). A texture
  // rather than long grid lines: some software rasterizers drop lines that cross the near plane.
  const groundZ = S.ground === null ? 0 : S.ground;
  if (S.ground !== null) {
    const b = D.bounds;
    const gx0 = Math.floor(b.xmin) - 20;
    const gy0 = Math.floor(b.ymin) - 20;
    const size = Math.ceil(Math.max(b.xmax - gx0, b.ymax - gy0)) + 20;
    const tile = document.createElement('canvas');
    tile.width = tile.height = 256;
    const tc = tile.getContext('2d');
    tc.fillStyle = '#dfe5dc';
    tc.fillRect(0, 0, 256, 256);
    tc.fillStyle = '#c2ccc0';
    for (let i = 1; i < 4; i++) {
      tc.fillRect(i * 64 - 1, 0, 2, 256);
      tc.fillRect(0, i * 64 - 1, 256, 2);
    }
    tc.fillStyle = '#97a697';
    tc.fillRect(0, 0, 2, 256);
    tc.fillRect(254, 0, 2, 256);
    tc.fillRect(0, 0, 256, 2);
    tc.fillRect(0, 254, 256, 2);
    const tex = new THREE.CanvasTexture(tile);
    tex.colorSpace = THREE.SRGBColorSpace;
    tex.wrapS = tex.wrapT = THREE.RepeatWrapping;
    tex.repeat.set(size, size);
    tex.anisotropy = renderer.capabilities.getMaxAnisotropy();
    const ground = new THREE.Mesh(new THREE.PlaneGeometry(size, size), new THREE.MeshBasicMaterial({ map: tex }));
    ground.position.set(gx0 + size / 2, gy0 + size / 2, groundZ);
    scene.add(ground);
    const axes = new THREE.AxesHelper(0.5);
    axes.position.set(0, 0, groundZ + 0.003);
    scene.add(axes);
  }

  // traced points: their path on the ground, drawn up to the current frame
  const traces = F.traces.map((tr, i) => {
    const geom = new THREE.BufferGeometry();
    const pos = new Float32Array(3 * N);
    for (let k = 0; k < N; k++) {
      pos[3 * k] = tr.points[3 * k];
      pos[3 * k + 1] = tr.points[3 * k + 1];
      pos[3 * k + 2] = groundZ + 0.004;
    }
    geom.setAttribute('position', new THREE.BufferAttribute(pos, 3));
    geom.setDrawRange(0, 1);
    // a tyre run colours its contact trace where the tyre slides (data.slip, issue #14)
    const slip = D.slip && D.slip.trace === tr.name ? D.slip : null;
    let material;
    if (slip) {
      const base = new THREE.Color(S.traced[i].color);
      const hot = new THREE.Color(slip.color);
      const col = new Float32Array(3 * N);
      for (let k = 0; k < N; k++) {
        const c = slip.flags[k] ? hot : base;
        col[3 * k] = c.r;
        col[3 * k + 1] = c.g;
        col[3 * k + 2] = c.b;
      }
      geom.setAttribute('color', new THREE.BufferAttribute(col, 3));
      material = new THREE.LineBasicMaterial({ vertexColors: true });
    } else {
      material = new THREE.LineBasicMaterial({ color: S.traced[i].color });
    }
    const line = new THREE.Line(geom, material);
    line.frustumCulled = false;
    line.name = tr.name;
    scene.add(line);
    return geom;
  });

  // static decorations in world coordinates: reference paths (lines) and cones (markers)
  for (const d of S.decorations || []) {
    const K = d.points.length / 3;
    if (d.kind === 'polyline') {
      const geom = new THREE.BufferGeometry();
      const pos = new Float32Array(3 * K);
      for (let k = 0; k < K; k++) {
        pos[3 * k] = d.points[3 * k];
        pos[3 * k + 1] = d.points[3 * k + 1];
        pos[3 * k + 2] = Math.max(d.points[3 * k + 2], groundZ + 0.003);
      }
      geom.setAttribute('position', new THREE.BufferAttribute(pos, 3));
      const line = new THREE.Line(geom, new THREE.LineDashedMaterial({ color: d.color, dashSize: 0.1, gapSize: 0.05 }));
      line.computeLineDistances();
      line.frustumCulled = false;
      line.name = d.name;
      scene.add(line);
    } else {
      const cone = new THREE.ConeGeometry(d.size, 3 * d.size, 16);
      const mat = new THREE.MeshStandardMaterial({ color: d.color });
      for (let k = 0; k < K; k++) {
        const mesh = new THREE.Mesh(cone, mat);
        mesh.rotation.x = Math.PI / 2; // three.js cones point along +y; ours stand on the ground (+z)
        mesh.position.set(d.points[3 * k], d.points[3 * k + 1], Math.max(d.points[3 * k + 2], groundZ) + 1.5 * d.size);
        mesh.name = d.name;
        scene.add(mesh);
      }
    }
  }

  // bodies: one group per body (origin and axes = its pose), one mesh per primitive
  const groups = S.bodies.map((body) => {
    const g = new THREE.Group();
    g.name = body.name;
    for (const p of body.primitives) g.add(primitiveMesh(p));
    scene.add(g);
    return g;
  });
  const followIndex = Math.max(0, S.bodies.findIndex((b) => b.name === S.follow));
  const followP = F.bodies[followIndex].p;

  const controls = new OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;
  controls.addEventListener('change', () => {
    needsRender = true;
  });

  const s = V.size / 0.9; // the camera offsets below suit a body about 0.9 m tall
  function resetView() {
    const target = new THREE.Vector3(followP[3 * frame], followP[3 * frame + 1], V.target_z);
    camera.position.set(target.x - 1.3 * s, target.y - 1.7 * s, target.z + 0.8 * s);
    controls.target.copy(target);
    controls.update();
    needsRender = true;
  }

  const q = new THREE.Quaternion();
  function pose(k) {
    for (let i = 0; i < groups.length; i++) {
      const fb = F.bodies[i];
      groups[i].position.set(fb.p[3 * k], fb.p[3 * k + 1], fb.p[3 * k + 2]);
      q.set(fb.q[4 * k], fb.q[4 * k + 1], fb.q[4 * k + 2], fb.q[4 * k + 3]);
      groups[i].quaternion.copy(q);
    }
    for (const geom of traces) geom.setDrawRange(0, k + 1);
    if (ui.follow.checked) {
      const target = new THREE.Vector3(followP[3 * k], followP[3 * k + 1], V.target_z);
      const delta = target.clone().sub(controls.target);
      camera.position.add(delta);
      controls.target.copy(target);
      controls.update();
    }
  }

  function resize() {
    const w = Math.max(1, ui.view.clientWidth);
    const hgt = Math.max(1, ui.view.clientHeight);
    renderer.setSize(w, hgt, true);
    camera.aspect = w / hgt;
    camera.updateProjectionMatrix();
    needsRender = true;
  }

  // for debugging and tests; not enumerable so the viewer state stays a small plain object
  Object.defineProperty(viewer, 'three', { value: { THREE, scene, camera, controls, renderer } });
  Object.assign(scene3d, {
    ok: true,
    render: () => renderer.render(scene, camera),
    pose,
    resize,
    resetView,
  });
  resize();
  resetView();
}

function buildLegend() {
  const el = $('legend3d');
  const items = D.scene.bodies.map((b) => [b.color, b.label]).concat(D.scene.traced.map((t) => [t.color, t.name]));
  for (const [color, label] of items) {
    const sw = document.createElement('span');
    sw.style.background = color;
    el.appendChild(sw);
    el.appendChild(document.createTextNode(label));
  }
  viewer.legend = items.map((it) => it[1]);
}

// ------------------------------------------------------------------ time plots
const plot = { ctx: null, bg: null, panels: [], w: 0, h: 0, dpr: 1 };

function niceTicks(lo, hi, n) {
  const span = hi - lo || 1;
  const raw = span / n;
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= raw) || 10 * mag;
  const ticks = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9 * span; v += step) ticks.push(+v.toPrecision(12));
  return ticks;
}

function layoutPlots() {
  const canvas = ui.plots;
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, canvas.clientWidth);
  const h = Math.max(1, canvas.clientHeight);
  canvas.width = Math.round(w * dpr);
  canvas.height = Math.round(h * dpr);
  Object.assign(plot, { ctx: canvas.getContext('2d'), w, h, dpr });
  const groups = D.plots.groups;
  const left = 58;
  const right = 12;
  const top = 8;
  const gap = 34;
  const bottom = 30;
  const ph = (h - top - bottom - gap * (groups.length - 1)) / groups.length;
  const t = D.plots.t;
  const tmin = t[0];
  const tmax = t[t.length - 1] > tmin ? t[t.length - 1] : tmin + 1;
  plot.panels = groups.map((g, i) => {
    let lo = Infinity;
    let hi = -Infinity;
    for (const s of g.series) for (const v of s.values) { if (v < lo) lo = v; if (v > hi) hi = v; }
    if (!isFinite(lo)) { lo = -1; hi = 1; }
    if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
    const pad = 0.06 * (hi - lo);
    return { g, x0: left, x1: w - right, y0: top + i * (ph + gap), y1: top + i * (ph + gap) + ph,
             lo: lo - pad, hi: hi + pad, tmin, tmax };
  });
  // static layer
  const bg = document.createElement('canvas');
  bg.width = canvas.width;
  bg.height = canvas.height;
  const c = bg.getContext('2d');
  c.scale(dpr, dpr);
  c.fillStyle = '#ffffff';
  c.fillRect(0, 0, w, h);
  c.font = '11px system-ui, sans-serif';
  for (const p of plot.panels) {
    const X = (tt) => p.x0 + ((tt - p.tmin) / (p.tmax - p.tmin)) * (p.x1 - p.x0);
    const Y = (v) => p.y1 - ((v - p.lo) / (p.hi - p.lo)) * (p.y1 - p.y0);
    c.strokeStyle = '#e3e3e3';
    c.fillStyle = '#555';
    c.lineWidth = 1;
    c.textAlign = 'right';
    c.textBaseline = 'middle';
    for (const v of niceTicks(p.lo, p.hi, 4)) {
      c.beginPath(); c.moveTo(p.x0, Y(v)); c.lineTo(p.x1, Y(v)); c.stroke();
      c.fillText(String(+v.toPrecision(4)), p.x0 - 4, Y(v));
    }
    c.textAlign = 'center';
    c.textBaseline = 'top';
    for (const v of niceTicks(p.tmin, p.tmax, 6)) {
      c.beginPath(); c.moveTo(X(v), p.y0); c.lineTo(X(v), p.y1); c.stroke();
      c.fillText(String(+v.toPrecision(4)), X(v), p.y1 + 3);
    }
    c.strokeStyle = '#999';
    c.strokeRect(p.x0, p.y0, p.x1 - p.x0, p.y1 - p.y0);
    c.save();
    c.beginPath(); c.rect(p.x0, p.y0, p.x1 - p.x0, p.y1 - p.y0); c.clip();
    for (const s of p.g.series) {
      c.strokeStyle = s.color;
      c.lineWidth = 1.4;
      c.beginPath();
      s.values.forEach((v, i) => (i ? c.lineTo(X(t[i]), Y(v)) : c.moveTo(X(t[i]), Y(v))));
      c.stroke();
    }
    c.restore();
    // y label and legend
    c.save();
    c.translate(12, 0.5 * (p.y0 + p.y1));
    c.rotate(-Math.PI / 2);
    c.textAlign = 'center';
    c.textBaseline = 'middle';
    c.fillStyle = '#333';
    c.fillText(p.g.label, 0, 0);
    c.restore();
    let lx = p.x0 + 8;
    c.textAlign = 'left';
    c.textBaseline = 'middle';
    for (const s of p.g.series) {
      c.fillStyle = s.color;
      c.fillRect(lx, p.y0 + 9, 14, 3);
      c.fillStyle = '#222';
      c.fillText(s.label, lx + 18, p.y0 + 10);
      lx += 24 + c.measureText(s.label).width;
    }
  }
  c.fillStyle = '#333';
  c.textAlign = 'center';
  c.textBaseline = 'bottom';
  c.fillText('t (s)', 0.5 * (left + w - right), h - 1);
  plot.bg = bg;
}

function drawPlots() {
  const { ctx, bg, dpr } = plot;
  if (!ctx) return;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.drawImage(bg, 0, 0);
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const t = F.t[frame];
  for (const p of plot.panels) {
    const x = p.x0 + ((t - p.tmin) / (p.tmax - p.tmin)) * (p.x1 - p.x0);
    ctx.strokeStyle = '#e0115f';
    ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.moveTo(x, p.y0); ctx.lineTo(x, p.y1); ctx.stroke();
  }
}

function timeFromPlotX(clientX) {
  const rect = ui.plots.getBoundingClientRect();
  const p = plot.panels[0];
  if (!p) return null;
  const x = clientX - rect.left;
  return p.tmin + ((x - p.x0) / (p.x1 - p.x0)) * (p.tmax - p.tmin);
}

// ------------------------------------------------------------------ state and UI
function setFrame(k, fromTime = false) {
  frame = Math.max(0, Math.min(N - 1, k | 0));
  if (!fromTime) simTime = F.t[frame];
  viewer.frame = frame;
  ui.slider.value = String(frame);
  ui.time.textContent = frame === N - 1 ? D.t_end_text : fmtTime(F.t[frame]);
  ui.banner.hidden = !(D.end_text && frame === N - 1);
  if (scene3d.ok) scene3d.pose(frame);
  drawPlots();
  needsRender = true;
}

function setPlaying(on) {
  playing = on;
  viewer.playing = on;
  ui.play.textContent = on ? 'Pause' : 'Play';
  ui.play.setAttribute('aria-pressed', on ? 'true' : 'false');
}

ui.play.addEventListener('click', () => {
  if (!playing && frame >= N - 1) setFrame(0);
  setPlaying(!playing);
});
ui.slider.addEventListener('input', () => {
  setPlaying(false);
  setFrame(parseInt(ui.slider.value, 10));
});
ui.speed.addEventListener('change', () => {
  ui.speed.blur();
});
ui.follow.addEventListener('change', () => {
  if (scene3d.ok) scene3d.pose(frame);
  needsRender = true;
});
ui.reset.addEventListener('click', () => {
  if (scene3d.ok) scene3d.resetView();
});
let dragging = false;
ui.plots.addEventListener('pointerdown', (e) => {
  dragging = true;
  setPlaying(false);
  const t = timeFromPlotX(e.clientX);
  if (t !== null) setFrame(frameAt(t));
});
window.addEventListener('pointerup', () => { dragging = false; });
ui.plots.addEventListener('pointermove', (e) => {
  if (!dragging) return;
  const t = timeFromPlotX(e.clientX);
  if (t !== null) setFrame(frameAt(t));
});
window.addEventListener('keydown', (e) => {
  if (e.target && e.target.tagName === 'INPUT' && e.target.type !== 'range' && e.target.type !== 'checkbox') return;
  if (e.code === 'Space') { e.preventDefault(); ui.play.click(); }
  else if (e.code === 'ArrowRight' && e.target === document.body) setFrame(frame + 1);
  else if (e.code === 'ArrowLeft' && e.target === document.body) setFrame(frame - 1);
});
window.addEventListener('resize', () => {
  if (scene3d.ok) scene3d.resize();
  layoutPlots();
  drawPlots();
});

let last = performance.now();
function tick(now) {
  const dt = Math.min(0.1, Math.max(0, (now - last) / 1000));
  last = now;
  if (playing) {
    simTime += dt * parseFloat(ui.speed.value || '1');
    if (simTime >= T_END) {
      simTime = T_END;
      setPlaying(false);
    }
    const k = frameAt(simTime);
    if (k !== frame) setFrame(k, true);
  }
  if (needsRender && scene3d.ok) {
    scene3d.render();
    needsRender = false;
  }
  requestAnimationFrame(tick);
}

// ------------------------------------------------------------------ start
if (webglAvailable()) {
  try {
    buildScene();
    viewer.webgl = true;
  } catch (err) {
    ui.msg.hidden = false;
    ui.msg.textContent = '3D view unavailable (' + err.message + '); the time plots still work.';
  }
} else {
  ui.msg.hidden = false;
  ui.msg.textContent = 'WebGL is not available in this browser, so the 3D view is off; the time plots, slider and playback still work.';
}
buildLegend();
layoutPlots();
setFrame(0);
if (scene3d.ok) {
  scene3d.render();
  needsRender = false;
}
requestAnimationFrame(() => {
  viewer.ready = true;
  viewer.firstFrameMs = performance.now();
  document.body.dataset.ready = '1';
});
requestAnimationFrame(tick);
