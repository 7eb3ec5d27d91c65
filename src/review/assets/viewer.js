// rigsynth review page: the 3D viewer of one cache's glb (three.js, vendored in
// src/review/assets/three, MIT). Orbit, a slider per shape grouped by region, the neutral/shape
// toggle, wireframe, and the cache's takes (rigsynth animate) played: the take's glb holds the
// same mesh with a glTF animation of the morph weights, whose keyframes drive the sliders.
// Written by hand for rigsynth: no framework, one module.
//
// For the browser test (tests/browser/review.mjs) it exposes window.rigsynthViewer: `ready`,
// `names`, `error`, `take` (the loaded take: `ready`, `duration`, `frames`, `error`),
// `setTime(seconds)`, and `regionPixels(name)`, the RGBA pixels of the screen rectangle the
// shape's moving vertices cover (so a test can see that a slider changes the mouth).
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const root = document.getElementById('viewer');
const glbUrl = root.dataset.glb;
const state = { ready: false, error: null, names: [] };
window.rigsynthViewer = state;

const GROUPS = [
  ['brows', /^brow/i],
  ['eyes', /^eye/i],
  ['jaw', /^jaw/i],
  ['mouth', /^(mouth|lip)/i],
  ['cheeks and nose', /^(cheek|nose)/i],
];
const groupOf = (name) => (GROUPS.find(([, re]) => re.test(name)) || ['other'])[0];

const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
const canvasBox = document.getElementById('canvas');
renderer.setSize(canvasBox.clientWidth, canvasBox.clientHeight);
canvasBox.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x2b2f36);
const camera = new THREE.PerspectiveCamera(30, canvasBox.clientWidth / canvasBox.clientHeight, 0.001, 100);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 1.6));
const key = new THREE.DirectionalLight(0xffffff, 2.2);
key.position.set(0.5, 0.6, 1.0);
scene.add(key);
const controls = new OrbitControls(camera, renderer.domElement);
controls.addEventListener('change', render);

let mesh = null;
let showNeutral = false;
const weights = [];

function render() {
  if (!mesh) return;
  const influences = mesh.morphTargetInfluences;
  for (let k = 0; k < influences.length; k++) influences[k] = showNeutral ? 0 : weights[k];
  renderer.render(scene, camera);
}

function slider(name, k) {
  const row = document.createElement('label');
  row.className = 'shape';
  const input = document.createElement('input');
  input.type = 'range';
  input.min = '0';
  input.max = '1';
  input.step = '0.01';
  input.value = '0';
  input.dataset.shape = name;
  const value = document.createElement('span');
  value.textContent = '0.00';
  input.addEventListener('input', () => {
    weights[k] = Number(input.value);
    value.textContent = weights[k].toFixed(2);
    render();
  });
  row.append(document.createTextNode(name), input, value);
  return row;
}

function buildSliders(names) {
  const panel = document.getElementById('shapes');
  const groups = new Map();
  names.forEach((name, k) => {
    const g = groupOf(name);
    if (!groups.has(g)) groups.set(g, []);
    groups.get(g).push([name, k]);
  });
  for (const [g] of [...GROUPS, ['other']]) {
    if (!groups.has(g)) continue;
    const box = document.createElement('details');
    box.open = true;
    box.className = 'group';
    box.dataset.group = g;
    const title = document.createElement('summary');
    title.textContent = `${g} (${groups.get(g).length})`;
    box.append(title, ...groups.get(g).map(([name, k]) => slider(name, k)));
    panel.append(box);
  }
}

// The screen rectangle (canvas pixels, origin top left) covered by the vertices shape `name`
// moves by more than a tenth of its largest motion.
function regionOf(name) {
  const k = state.names.indexOf(name);
  if (k < 0 || !mesh) return null;
  const base = mesh.geometry.attributes.position;
  const delta = mesh.geometry.morphAttributes.position[k];
  let largest = 0;
  for (let v = 0; v < base.count; v++) largest = Math.max(largest, Math.hypot(delta.getX(v), delta.getY(v), delta.getZ(v)));
  const p = new THREE.Vector3();
  const w = renderer.domElement.width;
  const h = renderer.domElement.height;
  let [x0, y0, x1, y1] = [w, h, 0, 0];
  for (let v = 0; v < base.count; v++) {
    if (Math.hypot(delta.getX(v), delta.getY(v), delta.getZ(v)) < 0.1 * largest) continue;
    p.fromBufferAttribute(base, v).applyMatrix4(mesh.matrixWorld).project(camera);
    const x = ((p.x + 1) / 2) * w;
    const y = ((1 - p.y) / 2) * h;
    x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y);
  }
  if (x1 <= x0 || y1 <= y0) return null;
  return { x: Math.floor(x0), y: Math.floor(y0), width: Math.ceil(x1 - x0), height: Math.ceil(y1 - y0) };
}

state.regionOf = regionOf;
state.regionPixels = (rect) => {
  render();
  const c = document.createElement('canvas');
  c.width = rect.width;
  c.height = rect.height;
  const g = c.getContext('2d');
  g.drawImage(renderer.domElement, rect.x, rect.y, rect.width, rect.height, 0, 0, rect.width, rect.height);
  return Array.from(g.getImageData(0, 0, rect.width, rect.height).data);
};

// Takes: the selected take's weight track, sampled linearly (as glTF's LINEAR sampler) at the
// clock's time; the sliders follow.
const take = { ready: false, error: null, duration: 0, frames: 0, times: null, values: null, playing: false };
state.take = take;
const takeSelect = document.getElementById('take');
const playButton = document.getElementById('play');
const timeInput = document.getElementById('time');
const clock = document.getElementById('clock');

function setTime(t) {
  if (!take.ready) return;
  const { times, values } = take;
  const n = weights.length;
  const tt = Math.min(Math.max(t, times[0]), times[times.length - 1]);
  let i = 0;
  while (i + 1 < times.length - 1 && times[i + 1] <= tt) i++;
  const j = Math.min(i + 1, times.length - 1);
  const f = j === i || times[j] === times[i] ? 0 : (tt - times[i]) / (times[j] - times[i]);
  document.querySelectorAll('input[data-shape]').forEach((input) => {
    const k = state.names.indexOf(input.dataset.shape);
    if (k < 0 || k >= n) return;
    weights[k] = (1 - f) * values[i * n + k] + f * values[j * n + k];
    input.value = String(weights[k]);
    input.nextSibling.textContent = weights[k].toFixed(2);
  });
  timeInput.value = String(take.duration > 0 ? tt / take.duration : 0);
  clock.textContent = `${tt.toFixed(2)} / ${take.duration.toFixed(2)} s`;
  render();
}
state.setTime = setTime;

let started = 0;
function tick(now) {
  if (!take.playing) return;
  const t = ((now - started) / 1000) % (take.duration || 1);
  setTime(t);
  requestAnimationFrame(tick);
}

if (takeSelect) {
  takeSelect.addEventListener('change', () => {
    take.ready = false;
    take.playing = false;
    playButton.textContent = 'play';
    playButton.disabled = true;
    timeInput.disabled = true;
    if (!takeSelect.value) return;
    new GLTFLoader().load(
      takeSelect.value,
      (gltf) => {
        const clip = gltf.animations[0];
        const track = clip && clip.tracks.find((t) => t.name.endsWith('.morphTargetInfluences'));
        if (!track || track.values.length !== track.times.length * weights.length) {
          take.error = 'the take has no weights animation for this rig';
          clock.textContent = take.error;
          return;
        }
        take.times = track.times;
        take.values = track.values;
        take.frames = track.times.length;
        take.duration = track.times[track.times.length - 1];
        take.error = null;
        take.ready = true;
        playButton.disabled = false;
        timeInput.disabled = false;
        setTime(0);
      },
      undefined,
      (err) => {
        take.error = String(err && err.message ? err.message : err);
        clock.textContent = `cannot load the take: ${take.error}`;
        console.error(take.error);
      },
    );
  });
  playButton.addEventListener('click', () => {
    take.playing = !take.playing;
    playButton.textContent = take.playing ? 'pause' : 'play';
    if (take.playing) {
      started = performance.now() - Number(timeInput.value) * take.duration * 1000;
      requestAnimationFrame(tick);
    }
  });
  timeInput.addEventListener('input', () => {
    take.playing = false;
    playButton.textContent = 'play';
    setTime(Number(timeInput.value) * take.duration);
  });
}

document.getElementById('neutral').addEventListener('change', (e) => {
  showNeutral = e.target.checked;
  render();
});
document.getElementById('wireframe').addEventListener('change', (e) => {
  if (mesh) mesh.material.wireframe = e.target.checked;
  render();
});
document.getElementById('reset').addEventListener('click', () => {
  document.querySelectorAll('input[data-shape]').forEach((input) => {
    input.value = '0';
    input.dispatchEvent(new Event('input'));
  });
});

new GLTFLoader().load(
  glbUrl,
  (gltf) => {
    gltf.scene.traverse((o) => {
      if (!mesh && o.isMesh && o.morphTargetInfluences) mesh = o;
    });
    if (!mesh) {
      state.error = 'the glb has no mesh with morph targets';
      document.getElementById('status').textContent = state.error;
      return;
    }
    mesh.material = new THREE.MeshStandardMaterial({ color: 0xd9b9a5, roughness: 0.65, metalness: 0.0, side: THREE.DoubleSide });
    const names = mesh.geometry.userData.targetNames || (gltf.parser.json.meshes[0].extras || {}).targetNames || [];
    state.names = names.length ? names : Object.keys(mesh.morphTargetDictionary);
    state.names.forEach(() => weights.push(0));
    scene.add(gltf.scene);
    gltf.scene.updateMatrixWorld(true);
    const box = new THREE.Box3().setFromObject(gltf.scene);
    const size = box.getSize(new THREE.Vector3());
    const centre = box.getCenter(new THREE.Vector3());
    const distance = (1.15 * Math.max(size.x, size.y)) / (2 * Math.tan((camera.fov * Math.PI) / 360));
    camera.position.set(centre.x, centre.y, centre.z + size.z / 2 + distance);
    camera.near = distance / 100;
    camera.far = distance * 100;
    camera.updateProjectionMatrix();
    controls.target.copy(centre);
    controls.update();
    buildSliders(state.names);
    document.getElementById('status').textContent = `${state.names.length} shapes`;
    render();
    state.ready = true;
  },
  undefined,
  (err) => {
    state.error = String(err && err.message ? err.message : err);
    document.getElementById('status').textContent = `cannot load ${glbUrl}: ${state.error}`;
    console.error(state.error);
  },
);
