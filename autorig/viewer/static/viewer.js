// autorig view: the rigged character, its skeleton and its clips (three.js, vendored).
//
// The page reads manifest.json (autorig/viewer/server.py): the main model (rigged.glb)
// and the other GLBs of the folder, whose clips ("autorig animate" output) are bound
// to the main model's joints by node name. window.autorigViewer is the page's state
// and a small control surface for tests and scripts (ready, error, clips, setTime...).
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';
import { MeshoptDecoder } from 'three/addons/libs/meshopt_decoder.module.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { setupEditor } from './editor.js';

const BACKGROUND = 0x1f232a;
const api = { ready: false, error: null, clips: [], joints: [], mode: 'clip', clip: null, playing: true };
// the dot colour of a joint the self-check has low confidence in (violet: apart from the
// orange dots and the red of the joint whose weights are shown)
const LOW_CONFIDENCE_COLOUR = 0xb04cff;
window.autorigViewer = api;

const $ = (id) => document.getElementById(id);

function fail(err) {
  api.error = String(err && err.message ? err.message : err);
  $('error').textContent = 'autorig view: ' + api.error;
  console.error('autorig view:', api.error);
}

// Weight colour ramp: 0 dark blue, 0.5 yellow, 1 red (the preview.png convention of "hot").
function ramp(t) {
  const a = [0.10, 0.14, 0.42], b = [0.95, 0.85, 0.20], c = [0.90, 0.12, 0.08];
  const [p, q, u] = t < 0.5 ? [a, b, t * 2] : [b, c, t * 2 - 1];
  return [0, 1, 2].map((k) => p[k] + (q[k] - p[k]) * u);
}

// Per-vertex colour from the skin attributes (glTF JOINTS_0 / WEIGHTS_0): the weight of
// joint j, summed over the four influences.
function weightColours(geometry, j) {
  const idx = geometry.attributes.skinIndex, wts = geometry.attributes.skinWeight;
  const n = idx.count, out = new Float32Array(n * 3);
  for (let i = 0; i < n; i++) {
    let w = 0;
    for (let k = 0; k < 4; k++) if (idx.getComponent(i, k) === j) w += wts.getComponent(i, k);
    const rgb = ramp(Math.min(1, Math.max(0, w)));
    out[3 * i] = rgb[0]; out[3 * i + 1] = rgb[1]; out[3 * i + 2] = rgb[2];
  }
  return new THREE.BufferAttribute(out, 3);
}

async function main() {
  const man = await (await fetch('manifest.json', { cache: 'no-store' })).json();
  const loader = new GLTFLoader();
  // rigged.glb written with --compress draco or meshopt (and web GLBs given to autorig view);
  // Draco's WebAssembly decoder is fetched only when a file uses it
  const draco = new DRACOLoader();
  draco.setDecoderPath('vendor/three/addons/libs/draco/gltf/');
  draco.setDecoderConfig({ type: 'wasm' });
  loader.setDRACOLoader(draco);
  loader.setMeshoptDecoder(MeshoptDecoder);
  const gltf = await loader.loadAsync('files/' + encodeURIComponent(man.main));
  const model = gltf.scene;

  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setSize(window.innerWidth, window.innerHeight);
  renderer.setClearColor(BACKGROUND);
  document.body.appendChild(renderer.domElement);

  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 2.0));
  const sun = new THREE.DirectionalLight(0xffffff, 2.0);
  sun.position.set(1, 2, 1.5);
  scene.add(sun);
  scene.add(model);

  const skinned = [];
  model.traverse((o) => { if (o.isSkinnedMesh) skinned.push(o); });
  if (!skinned.length) throw new Error(man.main + ' has no skinned mesh');
  for (const m of skinned) m.frustumCulled = false;  // root motion moves it past its bind-pose bounds
  const bones = skinned[0].skeleton.bones;
  // Shown without the Mixamo prefix (glTF node names lose the ':' in three.js: mixamorigHips).
  api.joints = bones.map((b) => b.name.replace(/^mixamorig[:_]?/, ''));
  const jointIndex = (name) => {
    const i = api.joints.indexOf(name);
    return i >= 0 ? i : bones.findIndex((b) => b.name === name);
  };

  // Framing from the bind pose, before the overlay is added to the bones.
  for (const m of skinned) m.skeleton.pose();
  model.updateMatrixWorld(true);
  const box = new THREE.Box3().setFromObject(model);
  const size = box.getSize(new THREE.Vector3()), centre = box.getCenter(new THREE.Vector3());
  const height = Math.max(size.x, size.y, size.z) || 1;

  const camera = new THREE.PerspectiveCamera(35, window.innerWidth / window.innerHeight, height / 100, height * 100);
  camera.position.set(centre.x + height * 0.9, centre.y + height * 0.25, centre.z + height * 2.2);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.copy(centre);
  controls.update();

  const grid = new THREE.GridHelper(height * 4, 20, 0x555a66, 0x363a44);
  grid.position.set(centre.x, box.min.y, centre.z);
  scene.add(grid);

  // Skeleton over the mesh: lines between joints and a dot per joint, never hidden by the surface.
  const overlay = [];
  const helper = new THREE.SkeletonHelper(model);
  helper.material.depthTest = false;
  helper.material.depthWrite = false;
  helper.material.transparent = true;
  helper.renderOrder = 10;
  scene.add(helper);
  overlay.push(helper);
  const dotGeom = new THREE.SphereGeometry(height * 0.011, 10, 8);
  const dotMat = new THREE.MeshBasicMaterial({ color: 0xffb13b, depthTest: false, depthWrite: false, transparent: true });
  const hotMat = new THREE.MeshBasicMaterial({ color: 0xff3030, depthTest: false, depthWrite: false, transparent: true });
  // The self-check (report.json): joints it is not confident about get a dot of their own colour.
  const check = man.selfcheck || null;
  const lowNames = new Set(check ? check.low_confidence_joints : []);
  const lowMat = new THREE.MeshBasicMaterial({ color: LOW_CONFIDENCE_COLOUR, depthTest: false, depthWrite: false,
                                               transparent: true });
  const restMat = (j) => (lowNames.has(api.joints[j]) ? lowMat : dotMat);
  const dots = bones.map((b, j) => {
    const d = new THREE.Mesh(dotGeom, restMat(j));
    d.renderOrder = 11;
    b.add(d);
    overlay.push(d);
    return d;
  });
  api.verdict = check ? check.verdict : null;
  api.score = check ? check.score : null;
  api.lowConfidenceJoints = api.joints.filter((n) => lowNames.has(n));
  api.dotColour = (name) => '#' + dots[api.joints.indexOf(name)].material.color.getHexString();
  if (check) {
    const badge = $('verdict');
    badge.textContent = `${check.verdict} (${Number(check.score).toFixed(2)})`;
    badge.className = 'verdict-' + check.verdict;
    badge.title = (check.reasons.length ? check.reasons.join(', ') : 'every check passed') +
      (lowNames.size ? ` · low-confidence joints: ${[...lowNames].join(', ')}` : '');
  }

  // Clips: the main model's, then those of every other model file in the folder.
  const mixer = new THREE.AnimationMixer(model);
  const clips = gltf.animations.map((clip) => ({ name: clip.name, file: man.main, clip }));
  for (const file of man.clip_files || []) {
    let other;
    try {
      other = await loader.loadAsync('files/' + encodeURIComponent(file));
    } catch (e) {
      console.warn('autorig view: skipped', file, String(e));
      continue;
    }
    for (const clip of other.animations) {
      // Only clips that move joints of this model (same joint names) are offered.
      const bound = clip.tracks.some((t) => model.getObjectByName(t.name.split('.')[0]));
      if (!bound) { console.warn('autorig view:', file, clip.name, 'names no joint of', man.main); continue; }
      const name = clips.some((c) => c.name === clip.name) ? `${clip.name} (${file})` : clip.name;
      clip.name = name;
      clips.push({ name, file, clip });
    }
  }
  api.clips = clips.map((c) => c.name);
  const inputPose = clips.find((c) => c.name === 'input_pose' && c.file === man.main);

  // ---------------------------------------------------------------- state
  let current = null, action = null, weightJoint = -1;
  const originalMaterials = skinned.map((m) => m.material);
  const weightMaterial = new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.9, metalness: 0 });

  function duration() { return action ? action.getClip().duration : 0; }

  function useAction(entry, time, playing) {
    mixer.stopAllAction();
    action = entry ? mixer.clipAction(entry.clip) : null;
    if (action) {
      action.reset();
      action.play();
      action.time = time;
      action.paused = !playing;
      mixer.update(0);
    }
  }

  function setMode(mode) {
    api.mode = mode;
    // the editor's joints are posed joints: drawn over the input pose only
    if (api.edit) api.edit.show(mode === 'input');
    for (const r of document.querySelectorAll('input[name=mode]')) r.checked = r.value === mode;
    if (mode === 'tpose') {
      useAction(null);
      for (const m of skinned) m.skeleton.pose();
    } else if (mode === 'input') {
      if (!inputPose) throw new Error('this model has no input_pose clip');
      useAction(inputPose, 0, false);
    } else {
      useAction(current, 0, api.playing);
    }
    syncControls();
    renderNow();
  }

  function selectClip(name) {
    const entry = clips.find((c) => c.name === name);
    if (!entry) throw new Error('no clip ' + name);
    current = entry;
    api.clip = name;
    $('clip').value = name;
    setMode('clip');
  }

  function setPlaying(on) {
    api.playing = on;
    if (api.mode === 'clip' && action) action.paused = !on;
    $('play').textContent = on ? 'pause' : 'play';
  }

  function setTime(t) {
    if (api.mode !== 'clip') setMode('clip');
    setPlaying(false);
    if (action) {
      action.time = Math.min(Math.max(0, Number(t)), duration());
      mixer.update(0);
    }
    syncControls();
    renderNow();
  }

  function setWeightJoint(name) {
    weightJoint = name ? jointIndex(name) : -1;
    if (name && weightJoint < 0) throw new Error('no joint ' + name);
    skinned.forEach((m, i) => {
      if (weightJoint < 0) { m.material = originalMaterials[i]; return; }
      m.geometry.setAttribute('color', weightColours(m.geometry, weightJoint));
      m.material = weightMaterial;
    });
    dots.forEach((d, j) => { d.material = j === weightJoint ? hotMat : restMat(j); });
    $('joint').value = weightJoint < 0 ? '' : api.joints[weightJoint];
    renderNow();
  }

  function showSkeleton(on) {
    for (const o of overlay) o.visible = on;
    $('skeleton').checked = on;
    renderNow();
  }

  function syncControls() {
    const d = duration(), t = action ? action.time : 0;
    const scrub = $('scrub');
    scrub.max = String(d || 1);
    scrub.step = String((d || 1) / 1000);
    scrub.value = String(t);
    scrub.disabled = api.mode !== 'clip' || !(d > 0);
    $('time').textContent = api.mode === 'clip' ? `${t.toFixed(2)} / ${d.toFixed(2)} s` : '';
  }

  function renderNow() { renderer.render(scene, camera); }

  // ---------------------------------------------------------------- controls
  for (const c of clips) {
    const o = document.createElement('option');
    o.value = o.textContent = c.name;
    $('clip').appendChild(o);
  }
  for (const n of api.joints) {
    const o = document.createElement('option');
    o.value = o.textContent = n;
    $('joint').appendChild(o);
  }
  // A GLB that is not autorig rig's (an animate output viewed alone) may have no input pose.
  document.querySelector('input[name=mode][value=input]').disabled = !inputPose;
  $('clip').addEventListener('change', (e) => selectClip(e.target.value));
  $('play').addEventListener('click', () => {
    if (api.mode !== 'clip') setMode('clip');
    setPlaying(!api.playing);
  });
  $('scrub').addEventListener('input', (e) => setTime(Number(e.target.value)));
  for (const r of document.querySelectorAll('input[name=mode]')) {
    r.addEventListener('change', (e) => { if (e.target.checked) setMode(e.target.value); });
  }
  $('joint').addEventListener('change', (e) => setWeightJoint(e.target.value));
  $('skeleton').addEventListener('change', (e) => showSkeleton(e.target.checked));
  window.addEventListener('resize', () => {
    camera.aspect = window.innerWidth / window.innerHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(window.innerWidth, window.innerHeight);
    renderNow();
  });

  const verts = skinned.reduce((s, m) => s + m.geometry.attributes.position.count, 0);
  const facts = man.report && man.report.warnings ? ` · ${man.report.warnings} warning${man.report.warnings === 1 ? "" : "s"} in report.json` : '';
  $('info').textContent = `${man.title}/${man.main} · ${verts} vertices · ${bones.length} joints · ` +
    `${clips.length} clip${clips.length === 1 ? "" : "s"}${facts} · drag to orbit, wheel to zoom`;

  // An added clip is the more interesting first view; input_pose otherwise.
  const first = clips.find((c) => c !== inputPose) || inputPose;
  if (first) selectClip(first.name); else setMode('tpose');

  const clock = new THREE.Clock();
  renderer.setAnimationLoop(() => {
    const dt = clock.getDelta();
    if (api.mode === 'clip' && api.playing && action) {
      mixer.update(dt);
      syncControls();
    }
    controls.update();
    renderNow();
  });

  const textured = skinned.filter((m) => [].concat(m.material).some((x) => x && x.map)).length;
  // the joints of the model as drawn now (world frame = the GLB's), in api.joints' order
  const bonePositions = () => bones.map((b) => b.getWorldPosition(new THREE.Vector3()).toArray());
  // [min, max] of the skinned meshes as drawn now (skinning applied), in the GLB's frame
  const skinnedBox = () => {
    const box = new THREE.Box3();
    for (const m of skinned) {
      m.computeBoundingBox();
      box.union(m.boundingBox.clone().applyMatrix4(m.matrixWorld));
    }
    return [box.min.toArray(), box.max.toArray()];
  };
  Object.assign(api, { selectClip, setTime, setMode, setPlaying, setWeightJoint, showSkeleton, renderNow,
                       duration, bonePositions, skinnedBox, vertices: verts, main: man.main, meshes: skinned.length, textured });

  if (man.edit) {
    // autorig view --edit: the joints are edited in the input pose, over the mesh
    const token = new URLSearchParams(window.location.search).get('token');
    if (!token) throw new Error('edit mode: open the URL autorig view printed (it carries the token)');
    const report = await (await fetch('files/report.json', { cache: 'no-store' })).json();
    if (!inputPose) throw new Error('edit mode needs the input_pose clip of autorig rig');
    setMode('input');
    showSkeleton(false);  // the editor draws the joints being edited instead
    for (const m of skinned) { m.computeBoundingBox(); m.computeBoundingSphere(); }  // picking in the input pose
    setupEditor({ scene, camera, renderer, controls, skinned, bones, names: api.joints, height, api, renderNow,
                  report, token, $ });
  }
  api.ready = true;
}

main().catch(fail);
