// autorig view --edit: move the joints of the rig and re-rig the folder with them.
//
// The joints are edited in the input pose (the posed joints of report.json, in the GLB's
// frame). Click a joint and drag it: it follows the cursor, and its depth is the middle of
// the mesh's cross-section under the cursor (the midpoint of where the view ray enters and
// leaves the surface), so a joint dropped on a limb lands inside it. "mirror" moves the
// partner joint by the mirror image of the move (about the body's left-right plane). Undo,
// redo, reset to the automatic rig; "re-rig" posts the joints to the server, which re-rigs
// the folder with all of them given and answers when the new files are in place; the page
// then reloads them. "save joints.json" writes them for `autorig rig --joints`.
import * as THREE from 'three';

// Left/right partners by name (the 22 joints of autorig/skeleton.py).
const partner = (n) => (n.startsWith('Left') ? 'Right' + n.slice(4) : n.startsWith('Right') ? 'Left' + n.slice(5) : null);
const PICK_PIXELS = 14;  // a click this close to a joint on screen selects it

export function setupEditor(ctx) {
  const { scene, camera, renderer, controls, skinned, bones, names, height, api, renderNow, report, token, $ } = ctx;
  const parentOf = names.map((n, i) => {
    const p = bones[i].parent;
    return p && p.isBone ? names.indexOf(p.name.replace(/^mixamorig[:_]?/, '')) : -1;
  });
  const fromReport = (obj) => names.map((n) => {
    const v = obj[n];
    if (!v) throw new Error('report.json has no joint ' + n);
    return new THREE.Vector3(...(Array.isArray(v) ? v : v.posed));
  });
  const current = fromReport(report.joints);
  // the automatic rig: what a re-rig started from, or this rig when nothing was given
  const automatic = report.automatic_joints ? fromReport(report.automatic_joints) : current.map((v) => v.clone());
  const given = new Set((report.given_joints && report.given_joints.names) || []);

  // The body's left-right axis, for mirroring, from the automatic rig's paired joints and spine.
  const lateral = new THREE.Vector3();
  for (const n of ['LeftArm', 'LeftUpLeg', 'LeftShoulder', 'LeftForeArm', 'LeftLeg']) {
    const a = automatic[names.indexOf(n)], b = automatic[names.indexOf(partner(n))];
    if (a && b) lateral.add(a.clone().sub(b).normalize());
  }
  // the mirror plane holds the spine: the axis is taken across it
  const up = automatic[names.indexOf('Neck')].clone().sub(automatic[names.indexOf('Hips')]).normalize();
  lateral.sub(up.clone().multiplyScalar(lateral.dot(up)));
  if (lateral.lengthSq() < 1e-12) lateral.set(1, 0, 0);
  lateral.normalize();
  const mirrorDelta = (d) => d.clone().sub(lateral.clone().multiplyScalar(2 * d.dot(lateral)));

  // ------------------------------------------------------------------ drawing
  const group = new THREE.Group();
  group.renderOrder = 20;
  scene.add(group);
  const dot = new THREE.SphereGeometry(height * 0.014, 12, 10);
  const mat = (c) => new THREE.MeshBasicMaterial({ color: c, depthTest: false, depthWrite: false, transparent: true });
  const colours = { auto: mat(0xffb13b), low: mat(0xff4d4d), given: mat(0x4dd2ff), moved: mat(0x7dff7a), sel: mat(0xffffff) };
  const conf = names.map((n) => (report.joints[n] && report.joints[n].confidence != null ? report.joints[n].confidence : 1));
  const markers = names.map(() => {
    const m = new THREE.Mesh(dot, colours.auto);
    m.renderOrder = 21;
    group.add(m);
    return m;
  });
  const lineGeom = new THREE.BufferGeometry();
  const linePos = new Float32Array(names.length * 6);
  lineGeom.setAttribute('position', new THREE.BufferAttribute(linePos, 3));
  const lines = new THREE.LineSegments(lineGeom, new THREE.LineBasicMaterial({ color: 0xd0e4ff, depthTest: false, transparent: true }));
  lines.renderOrder = 20;
  group.add(lines);

  let selected = -1;
  function redraw() {
    names.forEach((n, i) => {
      markers[i].position.copy(current[i]);
      const moved = current[i].distanceTo(automatic[i]) > 1e-6 * height;
      markers[i].material = i === selected ? colours.sel : moved ? colours.moved : given.has(n) ? colours.given
        : conf[i] < 0.3 ? colours.low : colours.auto;
      const p = parentOf[i] >= 0 ? current[parentOf[i]] : current[i];
      linePos.set([p.x, p.y, p.z, current[i].x, current[i].y, current[i].z], 6 * i);
    });
    lineGeom.attributes.position.needsUpdate = true;
    $('edit-joint').textContent = selected >= 0 ? names[selected] : '(click a joint)';
    $('undo').disabled = !undoStack.length;
    $('redo').disabled = !redoStack.length;
    renderNow();
  }

  // ------------------------------------------------------------------ history
  const undoStack = [], redoStack = [];
  const snapshot = () => current.map((v) => v.clone());
  const restore = (s) => s.forEach((v, i) => current[i].copy(v));
  function remember() { undoStack.push(snapshot()); redoStack.length = 0; }
  function undo() { if (undoStack.length) { redoStack.push(snapshot()); restore(undoStack.pop()); redraw(); } }
  function redo() { if (redoStack.length) { undoStack.push(snapshot()); restore(redoStack.pop()); redraw(); } }
  function reset() { remember(); restore(automatic); redraw(); }

  // ------------------------------------------------------------------ picking and dragging
  const raycaster = new THREE.Raycaster();
  const both = new THREE.MeshBasicMaterial({ side: THREE.DoubleSide });
  function ndc(e) {
    const r = renderer.domElement.getBoundingClientRect();
    return new THREE.Vector2(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
  }
  function screenOf(i) {
    const r = renderer.domElement.getBoundingClientRect();
    const p = current[i].clone().project(camera);
    return [r.left + (p.x + 1) / 2 * r.width, r.top + (1 - p.y) / 2 * r.height];
  }
  function pick(e) {
    let best = -1, bestD = PICK_PIXELS;
    names.forEach((_, i) => {
      const [x, y] = screenOf(i);
      const d = Math.hypot(x - e.clientX, y - e.clientY);
      if (d < bestD) { best = i; bestD = d; }
    });
    return best;
  }
  // Where a dragged joint goes: the middle of the first cross-section of the mesh under the
  // cursor; off the mesh, the plane through the joint facing the camera.
  function surfaceHits(e) {
    raycaster.setFromCamera(ndc(e), camera);
    const saved = skinned.map((m) => m.material);
    skinned.forEach((m) => { m.material = both; });
    const hits = raycaster.intersectObjects(skinned, false);
    skinned.forEach((m, k) => { m.material = saved[k]; });
    return hits;
  }
  function placeAt(e, i) {
    const hits = surfaceHits(e);
    if (hits.length >= 2) return hits[0].point.clone().add(hits[1].point).multiplyScalar(0.5);
    if (hits.length === 1) return hits[0].point.clone();
    const n = camera.getWorldDirection(new THREE.Vector3());
    const plane = new THREE.Plane().setFromNormalAndCoplanarPoint(n, current[i]);
    return raycaster.ray.intersectPlane(plane, new THREE.Vector3());
  }
  let drag = null;
  const canvas = renderer.domElement;
  canvas.addEventListener('pointerdown', (e) => {
    if (e.button !== 0) return;
    const i = pick(e);
    if (i < 0 || !group.visible) return;
    controls.enabled = false;  // this press moves a joint, not the camera
    selected = i;
    const j = names.indexOf(partner(names[i]));
    drag = { i, j: api.edit.mirror && j >= 0 ? j : -1, before: snapshot(), moved: false };
    if (canvas.setPointerCapture) { try { canvas.setPointerCapture(e.pointerId); } catch (_) { /* synthetic */ } }
    redraw();
  }, { capture: true });
  canvas.addEventListener('pointermove', (e) => {
    if (!drag) return;
    const p = placeAt(e, drag.i);
    if (!p) return;
    const delta = p.clone().sub(drag.before[drag.i]);
    current[drag.i].copy(p);
    if (drag.j >= 0) current[drag.j].copy(drag.before[drag.j]).add(mirrorDelta(delta));
    drag.moved = true;
    redraw();
  });
  const endDrag = () => {
    if (!drag) return;
    if (drag.moved) { undoStack.push(drag.before); redoStack.length = 0; }
    drag = null;
    controls.enabled = true;
    redraw();
  };
  canvas.addEventListener('pointerup', endDrag);
  canvas.addEventListener('pointercancel', endDrag);
  window.addEventListener('keydown', (e) => {
    if (!(e.ctrlKey || e.metaKey)) return;
    const k = e.key.toLowerCase();
    if (k === 'z' && !e.shiftKey) { undo(); e.preventDefault(); }
    if ((k === 'z' && e.shiftKey) || k === 'y') { redo(); e.preventDefault(); }
  });

  // ------------------------------------------------------------------ the server
  const jointsBody = () => JSON.stringify({ joints: Object.fromEntries(names.map((n, i) => [n, current[i].toArray()])) });
  async function post(path) {
    const r = await fetch(path, { method: 'POST', headers: { 'Content-Type': 'application/json', 'X-Autorig-Token': token },
                                  body: jointsBody(), cache: 'no-store' });
    let answer = {};
    try { answer = await r.json(); } catch (_) { /* an empty or non-JSON answer */ }
    if (!r.ok) throw new Error(answer.error || `${path}: HTTP ${r.status}`);
    return answer;
  }
  function status(text, bad) {
    $('edit-status').textContent = text;
    $('edit-status').style.color = bad ? '#ff8080' : '';
  }
  async function rerig() {
    status('re-rigging ...');
    $('rerig').disabled = true;
    try {
      const a = await post('api/rig');
      status(`re-rigged in ${a.seconds.toFixed(2)} s; loading it`);
      api.lastRig = a;
      setTimeout(() => window.location.reload(), 0);
      return a;
    } catch (e) {
      status('re-rig failed: ' + e.message, true);
      throw e;
    } finally {
      $('rerig').disabled = false;
    }
  }
  async function saveJoints() {
    try {
      const a = await post('api/joints');
      status('wrote ' + a.path + ' (autorig rig IN -o OUT --joints ' + a.path + ')');
      return a;
    } catch (e) {
      status('saving failed: ' + e.message, true);
      throw e;
    }
  }

  // ------------------------------------------------------------------ controls
  $('edit-bar').hidden = false;
  $('undo').addEventListener('click', undo);
  $('redo').addEventListener('click', redo);
  $('reset').addEventListener('click', reset);
  $('rerig').addEventListener('click', () => rerig().catch(() => {}));
  $('save-joints').addEventListener('click', () => saveJoints().catch(() => {}));
  $('mirror').addEventListener('change', (e) => { api.edit.mirror = e.target.checked; });
  const v = report.verdict;
  const verdict = v == null ? '' : typeof v === 'string' ? v : (v.verdict || '') + (v.score != null ? ` (${Number(v.score).toFixed(2)})` : '');
  if (verdict) $('edit-verdict').textContent = 'verdict: ' + verdict;
  if (given.size) status(`${given.size} joint${given.size === 1 ? '' : 's'} given by hand in this rig`);

  api.edit = {
    names, mirror: false, undo, redo, reset, rerig, saveJoints,
    joints: () => current.map((p) => p.toArray()),
    automatic: () => automatic.map((p) => p.toArray()),
    screenOf: (name) => screenOf(names.indexOf(name)),
    // the surface points under a page position (CSS pixels), nearest first
    hitsAt: (x, y) => surfaceHits({ clientX: x, clientY: y }).map((h) => h.point.toArray()),
    selected: () => (selected >= 0 ? names[selected] : null),
    setMirror: (on) => { api.edit.mirror = !!on; $('mirror').checked = !!on; },
    moveTo: (name, xyz) => { remember(); current[names.indexOf(name)].set(...xyz); redraw(); },
    show: (on) => { group.visible = !!on; renderNow(); },
  };
  redraw();
  return api.edit;
}
