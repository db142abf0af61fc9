// The studio page: the in-between beside its two inputs, the frame scrubber, t, the
// method, overlays, the camera orbit, Save image and Save as run. Over a 2D family the
// point (t, s) is dragged on the parameter plane, and the inputs shown are the members
// around it (plane.js).
import { getJSON, postJSON, query, ImageLoader, LatestJSON } from "./api.js";
import { drawCurves, clear } from "./overlay.js";
import { drawPlane, dragPlane, planeMembers, planeValue } from "./plane.js";

const $ = (sel) => document.querySelector(sel);
const PLAY_FPS = 12;
const SIZES = [128, 256, 384, 512, 768, 1024];

const state = { k: 0, t: 0.5, s: 0.5, method: "tube", yaw: 0, elevation: 0, size: 384, playing: false, rev: 0 };
const MEMBERS = ["member0", "member1", "member2", "member3"];
const GRAB_PX = 12;     // how near (screen pixels) a press must be to a curve point to drag it
let lastCurves = null;  // the curves drawn last, and the view they belong to
let session = null;

// what failed, by source (a view, the curves, an export), shown together until each
// source succeeds again
const errors = new Map();

function renderErrors() {
  const box = $("#error");
  box.textContent = [...errors.values()].join("\n");
  box.hidden = errors.size === 0;
}

function showError(message, source = "page") {
  errors.set(source, message);
  renderErrors();
}

function clearError(source) {
  if (errors.delete(source)) renderErrors();
}

// While a slider is dragged, the camera orbited or the frames played, the images come
// at half the edge (a quarter of the pixels to render) and without the shadows' light
// pass, and the full view follows once the control is let go: a fast preview, then the
// refined view.
function previewSize() {
  return Math.max(session.size.min, Math.min(state.size, Math.round(state.size / 2)));
}

function view(extra = {}) {
  const { k, t, s, method, yaw, elevation, size } = state;
  return { k, t, ...(session.plane ? { s } : {}), ...(heldOut() ? { held_out: 1 } : {}), method, yaw, elevation,
           size, ...extra };
}

// Over a 1D family the reference is a member held out: the t slider then stops at the
// members between two others, and the in-between is that of its neighbours.
function heldOut() {
  return Boolean(session.family && session.reference) && $("#show-reference").checked;
}

function snapHeldOut() {
  let best = session.reference.held_out[0];
  for (const m of session.reference.held_out) if (Math.abs(m.t - state.t) < Math.abs(best.t - state.t)) best = m;
  state.t = best.t;
  $("#t").value = String(best.t);
  return best;
}

window.studioLatency = [];
const loaders = {};
for (const what of ["first", "between", "second", "reference", "difference", ...MEMBERS]) {
  loaders[what] = new ImageLoader($(`#${what} img`), {
    onResult: (meta, ms, timing) => {
      clearError(what);
      if (what !== "between") return;
      // kept for clfluid bench studio: input event to image decoded, and the server's split
      window.studioLatency.push({ ms, size: meta.size, k: meta.k, t: meta.t, server: timing });
      $("#latency").textContent = `in-between on screen ${ms.toFixed(0)} ms after the request` +
        (timing ? ` (server, ms: ${timing.replaceAll(";dur=", " ")})` : "");
      if (state.playing) scheduleNextFrame(ms);
    },
    onError: (err) => {
      showError(err.message, what);
      if (state.playing) togglePlay();
    },
  });
}

// Over a family the t slider runs from its first member's value to its last: the value
// there, and the two members around it (as clfluid.studio.family.FamilyStudio.locate).
function showFamilyPoint() {
  const f = session.family;
  const v = f.values;
  const held = heldOut() ? snapHeldOut() : null;
  const p = v[0] + state.t * (v[v.length - 1] - v[0]);
  let i = 0;
  while (i + 1 < v.length - 1 && v[i + 1] <= p) i++;
  $("#t-value").textContent = `${state.t.toFixed(2)}: ${f.key} = ${Number(p.toPrecision(6))}`;
  let [lo, hi] = [i, i + 1];
  if (held) {
    const m = f.members.indexOf(held.name);
    [lo, hi] = [m - 1, m + 1];
    $("#reference .name").textContent = `${held.name} (held out: the in-between is of its neighbours)`;
  }
  $("#first .name").textContent = f.members[lo];
  $("#second .name").textContent = f.members[hi];
}

// Over a 2D family: the point's values, the members around it and their weights, the plane.
function planeUsed() {
  return planeMembers(session.plane, state.t, state.s);
}

function showPlanePoint() {
  const p = session.plane;
  const [x, y] = planeValue(p, state.t, state.s);
  $("#t-value").textContent = `${state.t.toFixed(2)}: ${p.keys[0]} = ${Number(x.toPrecision(6))}`;
  $("#s-value").textContent = `${state.s.toFixed(2)}: ${p.keys[1]} = ${Number(y.toPrecision(6))}`;
  const used = planeUsed();
  MEMBERS.forEach((id, i) => {
    const fig = $(`#${id}`);
    fig.hidden = i >= used.length;
    if (i < used.length) fig.querySelector(".name").textContent = `${used[i].name} × ${used[i].weight.toFixed(3)}`;
  });
  $("#plane-members").textContent = used.filter((u) => u.weight > 0).map((u) => `${u.name} × ${u.weight.toFixed(3)}`).join(", ");
  $("#between .t").textContent = `(${Number(x.toPrecision(6))}, ${Number(y.toPrecision(6))})`;
  drawPlane($("#plane"), p, state.t, state.s, used);
}

function update(preview = false) {
  $("#frame-value").textContent = `${state.k} / ${session.frames - 1}`;
  $("#t-value").textContent = state.t.toFixed(2);
  if (session.family) showFamilyPoint();
  $("#between .t").textContent = state.t.toFixed(2);
  if (session.plane) showPlanePoint();
  $("#between .method").textContent = session.methods.find((m) => m.id === state.method).label;
  $("#yaw").textContent = state.yaw.toFixed(0);
  $("#elevation").textContent = state.elevation.toFixed(0);
  const size = preview ? previewSize() : state.size;
  const v = view({ size, shadows: preview ? 0 : 1, rev: state.rev });
  loaders.between.request(`/api/image?${query({ what: "between", ...v })}`, v);
  if (session.plane) {
    MEMBERS.forEach((what) => {
      if ($(`#${what}`).hidden) return;
      const vi = view({ method: "tube", size, shadows: preview ? 0 : 1 });
      loaders[what].request(`/api/image?${query({ what, ...vi })}`, { k: vi.k, t: vi.t, s: vi.s, size: vi.size });
    });
    requestCurves();
    return;
  }
  const shown = ["first", "second", ...(showingReference() ? ["reference"] : [])];
  for (const what of shown) {
    const vi = view({ t: session.family ? state.t : 0, method: "tube", size, shadows: preview ? 0 : 1 });
    loaders[what].request(`/api/image?${query({ what, ...vi })}`, { k: vi.k, yaw: vi.yaw, elevation: vi.elevation, size: vi.size });
  }
  if (showingReference()) {
    const vd = view({ rev: state.rev });
    loaders.difference.request(`/api/image?${query({ what: "difference", ...vd })}`, vd);
    requestCompare(vd);
  }
  requestCurves();
}

function showingReference() {
  return Boolean(session.reference) && $("#show-reference").checked;
}

const compare = new LatestJSON({
  onResult: (c, v) => {
    $("#l1").textContent = Number.isFinite(c.image_l1) ? c.image_l1.toFixed(3) : "– (no smoke in the reference)";
    $("#l1").dataset.key = JSON.stringify(v);
    clearError("compare");
  },
  onError: (err) => showError(err.message, "compare"),
});

function requestCompare(v) {
  compare.request(`/api/compare?${query(v)}`, v);
}

function overlaysOn() {
  return { inputs: $("#overlay-inputs").checked, between: $("#overlay-between").checked };
}

function requestCurves() {
  const on = overlaysOn();
  if (!on.inputs && !on.between) {
    for (const what of ["first", "between", "second", ...MEMBERS]) clear($(`#${what} canvas`));
    return;
  }
  const v = view({ rev: state.rev });
  curvesLoader.request(`/api/curves?${query(v)}`, v);
}

const curvesLoader = new LatestJSON({
  onResult: (c, v) => {
    lastCurves = { curves: c, view: v };
    if (c.edits) showEdits(c.edits);             // over a family: the edits of the pair shown
    window.studioCurves = lastCurves;
    const on = overlaysOn();
    const names = session.plane ? MEMBERS.filter((m) => c[m]) : ["first", "second"];
    const inputs = on.inputs ? names : [];
    drawCurves($("#between canvas"), c, [...inputs, ...(on.between ? ["between"] : [])]);
    for (const name of names) drawCurves($(`#${name} canvas`), c, on.inputs ? [name] : []);
    $("#between canvas").dataset.key = JSON.stringify(v);
    clearError("curves");
  },
  onError: (err) => showError(err.message, "curves"),
});

// ------------------------------------------------------------ playback
let playTimer = null;

function scheduleNextFrame(ms) {
  clearTimeout(playTimer);
  playTimer = setTimeout(() => {
    if (!state.playing) return;
    state.k = (state.k + 1) % session.frames;
    $("#frame").value = String(state.k);
    update(true);
  }, Math.max(0, 1000 / PLAY_FPS - ms));
}

function togglePlay() {
  state.playing = !state.playing;
  $("#play").textContent = state.playing ? "Pause" : "Play";
  if (state.playing) scheduleNextFrame(0);
  else {
    clearTimeout(playTimer);
    update();
  }
}

// ------------------------------------------------------------ camera orbit
// the in-between curve's point under a press, in image pixels: {station, x, y} or null
function grabbed(stage, e) {
  if (!lastCurves || !$("#overlay-between").checked || !session.editable.includes(state.method)) return null;
  const c = lastCurves.curves;
  if (!c.between) return null;
  const rect = stage.getBoundingClientRect();
  const scale = c.width / rect.width;
  const x = (e.clientX - rect.left) * scale;
  const y = (e.clientY - rect.top) * scale;
  let best = null;
  c.between.pixels.forEach(([px, py], i) => {
    const d = Math.hypot(px - x, py - y) / scale;
    if (d < GRAB_PX && (!best || d < best.d)) best = { station: i, d };
  });
  return best && { station: best.station, scale, rect };
}

// A curve point dragged: each move is sent as a live edit (the newest only, once the
// one before has answered) and the in-between follows as a preview; the release sends
// the last point, which ends the drag (one edit), and the full view follows.
function dragCurve(stage, grab) {
  const c = lastCurves.curves;
  const base = lastCurves.view;
  const at = (e) => [(e.clientX - grab.rect.left) * grab.scale, (e.clientY - grab.rect.top) * grab.scale];
  let pending = null;      // the newest point not yet sent: {x, y, live}
  let sending = false;
  const send = async () => {
    if (sending || !pending) return;
    sending = true;
    const { x, y, live } = pending;
    pending = null;
    try {
      showEdits(await postJSON("/api/edit", { ...base, station: grab.station, x, y, live }));
      clearError("edit");
      update(live);
    } catch (err) {
      showError(err.message, "edit");
    } finally {
      sending = false;
      send();
    }
  };
  const move = (e) => {
    const [x, y] = at(e);
    const moved = structuredClone(c);
    moved.between.pixels[grab.station] = [x, y];
    const on = overlaysOn();
    drawCurves($("#between canvas"), moved, [...(on.inputs ? ["first", "second"] : []), "between"]);
    pending = { x, y, live: true };
    send();
  };
  const up = (e) => {
    stage.removeEventListener("pointermove", move);
    stage.removeEventListener("pointerup", up);
    const [x, y] = at(e);
    pending = { x, y, live: false };
    send();
  };
  stage.addEventListener("pointermove", move);
  stage.addEventListener("pointerup", up);
}

function showEdits(edits) {
  state.rev = edits.revision;
  const n = edits.edits.length;
  $("#edits").textContent = n ? `${n} edit${n > 1 ? "s" : ""} (key frames of both inputs' curves)` : "tracked curves";
  $("#edits").dataset.revision = String(edits.revision);
  $("#edits").dataset.count = String(n);
}

async function changeEdits(what) {
  try {
    showEdits(await postJSON(`/api/${what}`, { method: "tube" }));
    clearError("edit");
  } catch (err) {
    showError(err.message, "edit");
  }
  update();
}

function orbit(stage) {
  let start = null;
  stage.addEventListener("pointerdown", (e) => {
    stage.setPointerCapture(e.pointerId);
    const grab = grabbed(stage, e);
    if (grab) {
      dragCurve(stage, grab);
      return;
    }
    start = { x: e.clientX, y: e.clientY, yaw: state.yaw, elevation: state.elevation };
    stage.classList.add("dragging");
  });
  stage.addEventListener("pointermove", (e) => {
    if (!start) return;
    const scale = 180 / stage.clientWidth;          // a drag across the image turns half round
    let yaw = start.yaw - (e.clientX - start.x) * scale;
    yaw = ((yaw + 540) % 360) - 180;
    const elevation = Math.max(-89, Math.min(89, start.elevation + (e.clientY - start.y) * scale));
    if (Math.round(yaw) !== state.yaw || Math.round(elevation) !== state.elevation) {
      state.yaw = Math.round(yaw);
      state.elevation = Math.round(elevation);
      update(true);
    }
  });
  const end = () => {
    if (start) update();
    start = null;
    stage.classList.remove("dragging");
  };
  stage.addEventListener("pointerup", end);
  stage.addEventListener("pointercancel", end);
  stage.addEventListener("dblclick", resetCamera);
}

function resetCamera() {
  state.yaw = session.camera.yaw;
  state.elevation = session.camera.elevation;
  update();
}

// ------------------------------------------------------------ saving
function saveImage() {
  const img = $("#between img");
  const canvas = document.createElement("canvas");
  canvas.width = img.naturalWidth;
  canvas.height = img.naturalHeight;
  const g = canvas.getContext("2d");
  g.drawImage(img, 0, 0);
  g.drawImage($("#between canvas"), 0, 0, canvas.width, canvas.height);
  canvas.toBlob((blob) => {
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    const s = session.plane ? `_s${state.s.toFixed(3)}` : "";
    a.download = `clfluid_studio_k${state.k}_t${state.t.toFixed(3)}${s}_${state.method}.png`;
    a.click();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
  }, "image/png");
}

async function saveRun() {
  const status = $("#export-status");
  const bar = $("#export-progress");
  const name = $("#export-name").value.trim();
  try {
    let job = await postJSON("/api/export", { t: state.t, ...(session.plane ? { s: state.s } : {}), method: state.method,
                                              format: $("#export-format").value, ...(name ? { name } : {}) });
    bar.hidden = false;
    bar.max = job.total;
    status.dataset.state = job.state;
    while (job.state === "running") {
      bar.value = job.done;
      status.textContent = `saving ${job.name}: ${job.done} / ${job.total} frames`;
      await new Promise((r) => setTimeout(r, 300));
      job = await getJSON(`/api/export/${job.id}`);
    }
    bar.value = job.done;
    status.textContent = job.state === "complete" ? `saved ${job.folder} (config ${job.config})` : `export failed: ${job.message}`;
    status.dataset.state = job.state;
    status.dataset.folder = job.folder;
    if (job.state !== "complete") showError(`export failed: ${job.message}`, "export");
    else clearError("export");
  } catch (err) {
    status.dataset.state = "refused";
    showError(err.message, "export");
  }
}

// ------------------------------------------------------------ start
// a 2D family: the members' row instead of the two inputs, the s slider, the plane
function startPlane() {
  const p = session.plane;
  for (const id of ["first", "second"]) $(`#${id}`).hidden = true;
  $("#members-row").hidden = false;
  $("#plane-row").hidden = false;
  $("#s-control").hidden = false;
  $("#t-label").textContent = p.keys[0];
  $("#s-label").textContent = p.keys[1];
  $("#s").value = String(state.s);
  $("#between figcaption").innerHTML = 'in-between, <span class="method"></span>, at <span class="t"></span>';
  dragPlane($("#plane"), (t, s, final) => {
    state.t = t;
    state.s = s;
    $("#t").value = String(t);
    $("#s").value = String(s);
    update(!final);
  });
}

async function start() {
  try {
    session = await getJSON("/api/session");
  } catch (err) {
    showError(err.message);
    return;
  }
  Object.assign(state, { t: session.t, s: session.s ?? 0.5, method: session.method, yaw: session.camera.yaw,
                         elevation: session.camera.elevation, size: session.size.default });
  $("#source").textContent = `${session.name}: ${session.frames} frames, grid (nz, ny, nx) = (${session.grid_zyx.join(", ")})`;
  if (session.plane) startPlane();
  else {
    $("#first .name").textContent = session.inputs[0].name;
    $("#second .name").textContent = session.inputs[1].name;
  }
  const frame = $("#frame");
  frame.max = String(session.frames - 1);
  const t = $("#t");
  t.value = String(state.t);
  const method = $("#method");
  for (const m of session.methods) method.add(new Option(m.label, m.id, m.id === state.method, m.id === state.method));
  const size = $("#size");
  for (const s of SIZES.filter((s) => s >= session.size.min && s <= session.size.max)) {
    size.add(new Option(`${s}²`, String(s), s === state.size, s === state.size));
  }
  frame.addEventListener("input", () => { state.k = Number(frame.value); update(true); });
  frame.addEventListener("change", () => { state.k = Number(frame.value); update(); });
  t.addEventListener("input", () => { state.t = Number(t.value); update(true); });
  t.addEventListener("change", () => { state.t = Number(t.value); update(); });   // (update snaps a held-out t)
  const sl = $("#s");
  sl.addEventListener("input", () => { state.s = Number(sl.value); update(true); });
  sl.addEventListener("change", () => { state.s = Number(sl.value); update(); });
  method.addEventListener("change", () => { state.method = method.value; update(); });
  size.addEventListener("change", () => { state.size = Number(size.value); update(); });
  $("#overlay-inputs").addEventListener("change", requestCurves);
  $("#overlay-between").addEventListener("change", requestCurves);
  $("#play").addEventListener("click", togglePlay);
  $("#camera-reset").addEventListener("click", resetCamera);
  $("#save-image").addEventListener("click", saveImage);
  $("#export").addEventListener("click", saveRun);
  if (session.reference) {
    $("#reference-toggle").hidden = false;
    $("#reference .name").textContent = session.reference.name;
  }
  $("#show-reference").addEventListener("change", () => {
    $("#reference-row").hidden = !showingReference();
    update();
  });
  $("#undo").addEventListener("click", () => changeEdits("undo"));
  $("#reset-curve").addEventListener("click", () => changeEdits("reset"));
  showEdits(session.edits.tube || { revision: 0, edits: [] });
  $("#curve-row").hidden = session.editable.length === 0;     // a family's curves are not edited here
  orbit($("#between .stage"));
  document.body.dataset.ready = "true";
  update();
}

start();
