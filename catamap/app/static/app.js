// catamap interactive calibration tool: the page.  Plain JavaScript, no
// build step, nothing loaded from the network.  The page holds the
// calibration document and its undo history; the server (catamap.app.server)
// computes the views with catamap's tracer and answers pointer queries.
"use strict";

const $ = (id) => document.getElementById(id);

const S = {
  doc: null,            // the calibration document (Calibration.to_dict())
  specs: [],            // slider specs from the server
  image: null,          // {id, name, width, height}
  imageEl: null,        // HTMLImageElement of the camera image
  view: null,           // last /api/update answer: header + typed arrays
  features: null,       // /api/features answer for the current image
  maskEl: null,
  history: [], future: [],
  dragSnapshot: null,
  inflight: false, dirty: false, changeStart: null,
  pins: [],
  hover: null,
  latencies: [],        // slider-change -> views-redrawn, ms
  updates: 0,
  ready: false,
};
window.catamap = S;   // for the browser tests and for curious users

// ---------------------------------------------------------------------------
// messages and small helpers
// ---------------------------------------------------------------------------
function say(text, kind) {
  const m = $("message");
  m.textContent = text || "";
  m.className = kind || "";
}

async function api(path, body, opts = {}) {
  // a request that has not answered in 30 s is given up (the page stays usable)
  const ctl = new AbortController();
  const timer = setTimeout(() => ctl.abort(), opts.timeout_ms || 30000);
  try {
    return await apiOnce(path, body, opts, ctl.signal);
  } catch (e) {
    if (e.name === "AbortError") throw new Error(`${path}: no answer from the server in ${(opts.timeout_ms || 30000) / 1000} s`);
    throw e;
  } finally {
    clearTimeout(timer);
  }
}

async function apiOnce(path, body, opts, signal) {
  const init = body === undefined ? {signal} : {
    signal,
    method: "POST",
    body: body instanceof Blob || body instanceof ArrayBuffer ? body : JSON.stringify(body),
    headers: {"Content-Type": body instanceof Blob ? "application/octet-stream" : "application/json",
              "X-Catamap-Token": S.token || ""},
  };
  const res = await fetch(path, init);
  if (!res.ok) {
    let msg = `${res.status} ${res.statusText}`;
    try { const j = await res.json(); if (j.error) msg = j.error; } catch (e) { /* not JSON */ }
    throw new Error(msg);
  }
  if (opts.raw === "buffer") return res.arrayBuffer();
  if (opts.raw === "blob") return res.blob();
  return res.json();
}

function getKey(doc, key) {
  const m = key.match(/^(\w+)\.(\w+)(?:\[(\d+)\])?$/);
  const v = doc[m[1]][m[2]];
  return m[3] === undefined ? v : v[+m[3]];
}

function setKey(doc, key, value) {
  const m = key.match(/^(\w+)\.(\w+)(?:\[(\d+)\])?$/);
  if (m[3] === undefined) doc[m[1]][m[2]] = value;
  else doc[m[1]][m[2]][+m[3]] = value;
}

const clone = (o) => JSON.parse(JSON.stringify(o));
const fmt = (v, d = 1) => (v === null || v === undefined || !isFinite(v)) ? "-" : v.toFixed(d);

function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.appendChild(a);
  a.click();
  setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}

// ---------------------------------------------------------------------------
// parameters: one slider + number field per scalar, grouped by section
// ---------------------------------------------------------------------------
function decimals(step) {
  const s = String(step);
  if (s.includes("e-")) return +s.split("e-")[1];
  return s.includes(".") ? s.split(".")[1].length : 0;
}

function buildParams() {
  const box = $("params");
  box.textContent = "";
  const sections = {};
  for (const p of S.specs) {
    if (!sections[p.section]) {
      const fs = document.createElement("fieldset");
      const lg = document.createElement("legend");
      lg.textContent = p.section;
      fs.appendChild(lg);
      box.appendChild(fs);
      sections[p.section] = fs;
    }
    const row = document.createElement("div");
    row.className = "param";
    row.dataset.key = p.key;
    const label = document.createElement("label");
    label.textContent = p.label;
    label.title = `${p.key} (${p.unit || "no unit"})`;
    row.appendChild(label);
    if (p.kind === "bool") {
      const cb = document.createElement("input");
      cb.type = "checkbox";
      cb.checked = !!p.value;
      cb.dataset.key = p.key;
      cb.addEventListener("change", () => { commitBefore(); setKey(S.doc, p.key, cb.checked); changed(); });
      row.appendChild(cb);
      row.appendChild(document.createElement("span"));
      row.appendChild(document.createElement("span"));
    } else if (p.kind === "fixed") {
      const t = document.createElement("span");
      t.textContent = String(p.value);
      t.title = "edit this in the calibration file";
      row.appendChild(t);
      row.appendChild(document.createElement("span"));
      row.appendChild(document.createElement("span"));
    } else {
      const slider = document.createElement("input");
      slider.type = "range";
      slider.min = p.min; slider.max = p.max; slider.step = p.step;
      slider.value = p.value;
      slider.dataset.key = p.key;
      slider.setAttribute("aria-label", p.key);
      const num = document.createElement("input");
      num.type = "number";
      num.step = p.step;
      num.value = typeof p.value === "number" ? Number(p.value.toPrecision(7)) : p.value;
      num.dataset.key = p.key;
      num.setAttribute("aria-label", p.key + " value");
      const d = decimals(p.step);
      const parse = (s) => p.kind === "int" ? Math.round(+s) : +s;
      slider.addEventListener("input", () => {
        if (S.dragSnapshot === null) S.dragSnapshot = JSON.stringify(S.doc);
        const v = parse(slider.value);
        num.value = p.kind === "int" ? v : v.toFixed(d);
        num.classList.remove("bad");
        setKey(S.doc, p.key, v);
        changed(true);
      });
      slider.addEventListener("change", () => { commitDrag(); changed(false); });
      num.addEventListener("change", () => {
        const v = parse(num.value);
        if (!isFinite(v) || num.value.trim() === "") { num.classList.add("bad"); say(`${p.key}: expected a number`, "error"); return; }
        num.classList.remove("bad");
        commitBefore();
        setKey(S.doc, p.key, v);
        slider.value = v;
        changed();
      });
      row.appendChild(slider);
      row.appendChild(num);
      const u = document.createElement("span");
      u.className = "unit";
      u.textContent = p.unit;
      row.appendChild(u);
    }
    sections[p.section].appendChild(row);
  }
}

function syncParams() {
  // write the document's values into the controls (after undo, open, auto)
  for (const el of $("params").querySelectorAll("input[data-key]")) {
    const v = getKey(S.doc, el.dataset.key);
    if (el.type === "checkbox") el.checked = !!v;
    else if (el.type === "number" && typeof v === "number") el.value = Number(v.toPrecision(7));  // the document keeps full precision
    else el.value = v;
  }
}

async function replaceDoc(doc, why) {
  commitBefore();
  S.doc = clone(doc);
  await refreshSpecs();
  changed();
  if (why) say(why, "ok");
}

async function refreshSpecs() {
  // ranges follow the values (a value far from nominal widens its slider)
  const r = await api("/api/params", {calib: S.doc});
  S.specs = r.params;
  buildParams();
}

// ---------------------------------------------------------------------------
// undo / redo: a stack of whole documents
// ---------------------------------------------------------------------------
function commitBefore() {
  S.history.push(JSON.stringify(S.doc));
  if (S.history.length > 200) S.history.shift();
  S.future = [];
  updateUndo();
}

function commitDrag() {
  if (S.dragSnapshot !== null && S.dragSnapshot !== JSON.stringify(S.doc)) {
    S.history.push(S.dragSnapshot);
    S.future = [];
  }
  S.dragSnapshot = null;
  updateUndo();
}

function undo() {
  if (!S.history.length) return;
  S.future.push(JSON.stringify(S.doc));
  S.doc = JSON.parse(S.history.pop());
  afterHistory();
}

function redo() {
  if (!S.future.length) return;
  S.history.push(JSON.stringify(S.doc));
  S.doc = JSON.parse(S.future.pop());
  afterHistory();
}

async function afterHistory() {
  updateUndo();
  const sizeKeys = S.specs.map((p) => p.key).join();
  await refreshSpecs();
  if (S.specs.map((p) => p.key).join() === sizeKeys) syncParams();
  changed();
}

function updateUndo() {
  $("undo").disabled = !S.history.length;
  $("redo").disabled = !S.future.length;
}

// ---------------------------------------------------------------------------
// live views
// ---------------------------------------------------------------------------
function options() {
  const o = {mm_per_px: +$("be-scale").value, extent_mm: 600 * +$("be-scale").value};
  if (isOn("field")) {
    o.field = $("field-name").value;
    o.pose_x_mm = +$("pose-x").value || 0;
    o.pose_y_mm = +$("pose-y").value || 0;
    o.pose_heading_deg = +$("pose-h").value || 0;
  }
  return o;
}

function changed(draft) {
  // draft: a slider being dragged (coarser views); anything else asks for full ones
  if (!draft) S.wantFull = true;
  if (S.changeStart === null) S.changeStart = performance.now();
  if (S.inflight) { S.dirty = true; return; }
  sendUpdate();
}

async function sendUpdate() {
  S.inflight = true;
  S.dirty = false;
  const started = S.changeStart;
  S.changeStart = null;
  const draft = !S.wantFull;
  S.wantFull = false;
  let ok = false;
  const tSend = performance.now();
  let tBody = tSend, tDrawn = tSend;
  try {
    const buf = await api("/api/update", {calib: S.doc, image: S.image.id, options: Object.assign(options(), {draft})}, {raw: "buffer"});
    tBody = performance.now();
    S.view = unpack(buf);
    drawAll();
    tDrawn = performance.now();
    ok = true;
    // the server's notes (e.g. image and calibration sizes differ) replace
    // older notes, never other messages
    if (S.view.notes.length) { say(S.view.notes.join("; "), "error"); S.notesShown = true; }
    else if (S.notesShown) { say(""); S.notesShown = false; }
  } catch (e) {
    say(e.message, "error");
  }
  S.inflight = false;
  if (ok) {
    // the views are painted at the next frame: that is "redrawn"
    requestAnimationFrame(() => {
      const ms = performance.now() - (started === null ? performance.now() : started);
      // wait: queued behind the previous update; fetch: request + server + transfer
      S.latencies.push({ms, draft, cached: S.view.cached, server_ms: S.view.timings.total_ms, wait_ms: tSend - (started === null ? tSend : started),
                        fetch_ms: tBody - tSend, draw_ms: tDrawn - tBody});
      S.updates += 1;
      const t = S.view.timings;
      $("timing").textContent = `last change -> redrawn views: ${ms.toFixed(0)} ms${draft ? " (draft)" : ""} (server ${fmt(t.total_ms, 0)} ms: ` +
        `rim ${fmt(t.rim_ms, 0)}, bird's-eye ${fmt(t.birdseye_ms, 0)}, grid ${fmt(t.grid_ms, 0)}${S.view.cached ? ", cached" : ""})`;
      refreshPins();
      refreshHover();
    });
  }
  if (S.dirty) { if (S.changeStart === null) S.changeStart = started; sendUpdate(); }
  else if (ok && !draft) fetchMap();
}

// the traced ground point of every pixel, for the readout; fetched once the
// views are up to date (not while a slider is dragged)
async function fetchMap() {
  const key = JSON.stringify(S.doc);
  if ((S.map && S.map.key === key) || S.mapInflight) return;
  S.mapInflight = true;
  try {
    const m = unpack(await api("/api/map", {calib: S.doc}, {raw: "buffer"}));
    S.map = {key, width: m.width, height: m.height, x_mm: m.data.x_mm, y_mm: m.data.y_mm, status: m.data.status};
  } catch (e) { say(e.message, "error"); }
  S.mapInflight = false;
  if (JSON.stringify(S.doc) !== key && !S.inflight) fetchMap();
  refreshHover();
}

function unpack(buf) {
  const dv = new DataView(buf);
  const magic = String.fromCharCode(...new Uint8Array(buf, 0, 4));
  if (magic !== "CMAP") throw new Error("unexpected answer from /api/update");
  const n = dv.getUint32(4, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 8, n)));
  const base = 8 + n;
  const blocks = {};
  for (const b of header.blocks) {
    const off = base + b.offset;
    if (b.name === "x_mm" || b.name === "y_mm" || b.name === "curves") blocks[b.name] = new Float32Array(buf, off, b.bytes / 4);
    else if (b.name === "status") blocks[b.name] = new Uint8Array(buf, off, b.bytes);
    else blocks[b.name] = new Uint8ClampedArray(buf, off, b.bytes);
  }
  header.data = blocks;
  return header;
}

function isOn(name) {
  const el = document.querySelector(`input[data-overlay="${name}"]`);
  return el && el.checked && !el.disabled;
}

function drawAll() {
  drawCamera();
  drawBirdseye();
}

function curve(ref) {
  // a polyline of the update's packed float32 block: [first point, count]
  return S.view.data.curves.subarray(2 * ref[0], 2 * (ref[0] + ref[1]));
}

function polyline(ctx, pts, close) {
  // pts: flat [u0, v0, u1, v1, ...] with NaN (or null) for breaks; pixel
  // centres at whole numbers, canvas pixel i covers [i, i+1): shift by half
  ctx.beginPath();
  let pen = false;
  for (let i = 0; i < pts.length; i += 2) {
    const a = pts[i], b = pts[i + 1];
    if (a === null || b === null || a !== a || b !== b) { pen = false; continue; }
    if (pen) ctx.lineTo(a + 0.5, b + 0.5); else ctx.moveTo(a + 0.5, b + 0.5);
    pen = true;
  }
  if (close) ctx.closePath();
  ctx.stroke();
}

function circle(ctx, c, r) {
  ctx.beginPath();
  ctx.arc(c[0] + 0.5, c[1] + 0.5, r, 0, 2 * Math.PI);
  ctx.stroke();
}

function cross(ctx, c, s) {
  ctx.beginPath();
  ctx.moveTo(c[0] + 0.5 - s, c[1] + 0.5); ctx.lineTo(c[0] + 0.5 + s, c[1] + 0.5);
  ctx.moveTo(c[0] + 0.5, c[1] + 0.5 - s); ctx.lineTo(c[0] + 0.5, c[1] + 0.5 + s);
  ctx.stroke();
}

const GRID_COLOURS = {x: "rgb(255,80,60)", y: "rgb(60,160,255)", circle: "rgb(255,230,0)", field: "rgb(255,0,255)"};

function drawCamera() {
  const V = S.view;
  const cv = $("camera");
  if (cv.width !== V.width || cv.height !== V.height) { cv.width = V.width; cv.height = V.height; }
  const ctx = cv.getContext("2d");
  ctx.fillStyle = "#404040";
  ctx.fillRect(0, 0, cv.width, cv.height);
  if (S.imageEl && S.imageEl.naturalWidth === V.width && S.imageEl.naturalHeight === V.height) ctx.drawImage(S.imageEl, 0, 0);
  const O = V.overlays;
  ctx.lineWidth = 1;
  if (isOn("mask") && S.maskEl) ctx.drawImage(S.maskEl, 0, 0);
  if (isOn("grid") && O.grid) {
    for (const c of O.grid) {
      ctx.strokeStyle = GRID_COLOURS[c.kind] || "#fff";
      ctx.lineWidth = (c.kind !== "circle" && c.value_mm === 0) ? 2 : 1;
      polyline(ctx, curve(c.curve));
      if (c.label && c.label_px) {
        ctx.fillStyle = ctx.strokeStyle;
        ctx.font = "9px sans-serif";
        ctx.fillText(c.label, c.label_px[0] + 3, c.label_px[1] - 3);
      }
    }
    ctx.lineWidth = 1;
  }
  if (isOn("field") && O.field && O.field.image) {
    ctx.strokeStyle = GRID_COLOURS.field;
    ctx.lineWidth = 1.5;
    for (const ref of O.field.image) polyline(ctx, curve(ref));
    ctx.lineWidth = 1;
  }
  const F = S.features;
  if (isOn("rim")) {
    ctx.strokeStyle = "rgb(60,255,60)";
    polyline(ctx, curve(O.rim.curve));     // the rim the calibration predicts
    cross(ctx, O.rim.center_px, 6);
    if (F && F.rim) {                       // the rim found in the image
      ctx.setLineDash([4, 4]);
      ctx.strokeStyle = "rgb(180,255,180)";
      circle(ctx, F.rim.center_px, F.rim.radius_px);
      ctx.setLineDash([]);
    }
  }
  if (isOn("lens")) {
    ctx.strokeStyle = "rgb(0,255,255)";
    cross(ctx, O.lens.center_px, 5);
    if (F && F.lens) circle(ctx, F.lens.center_px, F.lens.radius_px);
  }
  if (isOn("body") && F && F.body) {
    ctx.strokeStyle = "rgb(255,255,0)";
    const pts = [].concat(...F.body.outline_px);
    polyline(ctx, pts, true);
    const c = F.body.center_px, h = F.body.heading_deg * Math.PI / 180, L = 1.4 * F.body.radius_px;
    ctx.strokeStyle = "rgb(255,60,60)";
    ctx.beginPath();
    ctx.moveTo(c[0] + 0.5, c[1] + 0.5);
    ctx.lineTo(c[0] + 0.5 + L * Math.cos(h), c[1] + 0.5 - L * Math.sin(h));
    ctx.stroke();
  }
  if (isOn("posts") && F && F.posts && F.rim) {
    ctx.strokeStyle = "rgb(255,0,255)";
    const c = F.rim.center_px, R = F.rim.radius_px;
    const r0 = F.body ? F.body.radius_px : 0.2 * R;
    for (const p of F.posts) {
      for (const da of [-p.width_deg / 2, p.width_deg / 2]) {
        const a = (p.angle_deg + da) * Math.PI / 180;
        ctx.beginPath();
        ctx.moveTo(c[0] + 0.5 + r0 * Math.cos(a), c[1] + 0.5 - r0 * Math.sin(a));
        ctx.lineTo(c[0] + 0.5 + R * Math.cos(a), c[1] + 0.5 - R * Math.sin(a));
        ctx.stroke();
      }
    }
  }
  drawPins(ctx, "camera");
}

function beGeom() {
  const B = S.view.birdseye;
  return {n: B.size, mm: B.mm_per_px};
}

// bird's-eye output pixel <-> robot-frame ground (catamap.views convention)
function groundFromBe(col, row) { const g = beGeom(); return [(g.n / 2 - 0.5 - row) * g.mm, (g.n / 2 - 0.5 - col) * g.mm]; }
function beFromGround(x, y) { const g = beGeom(); return [g.n / 2 - 0.5 - y / g.mm, g.n / 2 - 0.5 - x / g.mm]; }

function drawBirdseye() {
  const V = S.view;
  const cv = $("birdseye");
  const ctx = cv.getContext("2d");
  const n = V.birdseye.size;
  if (cv.width !== n) { cv.width = n; cv.height = n; }
  ctx.fillStyle = "#606060";
  ctx.fillRect(0, 0, n, n);
  // composite over grey: putImageData would replace, so go through a bitmap
  const img = new ImageData(V.data.birdseye, n, n);
  if (!S.beScratch || S.beScratch.width !== n) { S.beScratch = document.createElement("canvas"); S.beScratch.width = n; S.beScratch.height = n; }
  S.beScratch.getContext("2d").putImageData(img, 0, 0);
  ctx.drawImage(S.beScratch, 0, 0);
  const mm = V.birdseye.mm_per_px, half = n / 2 * mm;
  if (isOn("grid")) {
    ctx.lineWidth = 1;
    const sp = 500;
    for (let k = -Math.floor(half / sp); k <= Math.floor(half / sp); k++) {
      const [c0, r0] = beFromGround(k * sp, -half), [c1, r1] = beFromGround(k * sp, half);
      ctx.strokeStyle = GRID_COLOURS.x; ctx.globalAlpha = k === 0 ? 0.9 : 0.45;
      ctx.beginPath(); ctx.moveTo(c0 + 0.5, r0 + 0.5); ctx.lineTo(c1 + 0.5, r1 + 0.5); ctx.stroke();
      const [c2, r2] = beFromGround(-half, k * sp), [c3, r3] = beFromGround(half, k * sp);
      ctx.strokeStyle = GRID_COLOURS.y;
      ctx.beginPath(); ctx.moveTo(c2 + 0.5, r2 + 0.5); ctx.lineTo(c3 + 0.5, r3 + 0.5); ctx.stroke();
    }
    ctx.globalAlpha = 0.8;
    ctx.strokeStyle = GRID_COLOURS.circle;
    const o = beFromGround(0, 0);
    for (const r of [1000, 2000]) circle(ctx, o, r / mm);
    ctx.globalAlpha = 1;
  }
  if (isOn("field") && V.overlays.field && V.overlays.field.ground) {
    ctx.strokeStyle = GRID_COLOURS.field;
    for (const ref of V.overlays.field.ground) {
      const pts = curve(ref), q = [];
      for (let i = 0; i < pts.length; i += 2) {
        if (pts[i] !== pts[i]) { q.push(null, null); continue; }
        const p = beFromGround(pts[i], pts[i + 1]);
        q.push(p[0], p[1]);
      }
      polyline(ctx, q);
    }
  }
  drawPins(ctx, "birdseye");
}

// ---------------------------------------------------------------------------
// readout and pins
// ---------------------------------------------------------------------------
function pointerPixel(cv, ev) {
  // continuous canvas coordinates -> pixel coordinates (centres at integers)
  const r = cv.getBoundingClientRect();
  return [(ev.clientX - r.left) * cv.width / r.width - 0.5, (ev.clientY - r.top) * cv.height / r.height - 0.5];
}

const STATUS = {0: "valid", 1: "misses the mirror", 2: "at or above the horizon", 3: "masked", 4: "beyond the maximum range", 5: "outside the image"};

function lookupPixel(u, v) {
  // the traced map of pixel centres: exactly catamap trace for (u, v), float32;
  // null while the map of the current calibration is not here yet
  const M = S.map;
  if (!M || M.key !== JSON.stringify(S.doc)) return null;
  if (u < 0 || v < 0 || u >= M.width || v >= M.height) return {status: 5};
  const i = v * M.width + u;
  const st = M.status[i];
  if (st !== 0) return {status: st};
  const x = M.x_mm[i], y = M.y_mm[i];
  return {status: 0, x_mm: x, y_mm: y, r_mm: Math.hypot(x, y), phi_rad: Math.atan2(y, x)};
}

let traceBusy = false, traceNext = null;
async function traceHover(u, v) {
  // no map yet (a slider is moving): ask the tracer for this one pixel
  if (traceBusy) { traceNext = [u, v]; return; }
  traceBusy = true;
  try {
    const r = await api("/api/trace", {calib: S.doc, points: [[u, v]]});
    if (S.hover && S.hover.view === "camera" && S.hover.u === u && S.hover.v === v) showReadout("camera", u, v, r.points[0]);
  } catch (e) { /* the next move asks again */ }
  traceBusy = false;
  if (traceNext) { const q = traceNext; traceNext = null; traceHover(q[0], q[1]); }
}

function cameraReadout(u, v) {
  const g = lookupPixel(u, v);
  showReadout("camera", u, v, g);
  if (g === null) { $("ro-status").textContent = "…"; traceHover(u, v); }
}

function showReadout(view, u, v, g) {
  $("ro-view").textContent = view === "camera" ? "(camera image)" : "(bird's-eye view)";
  $("ro-u").textContent = u === null ? "-" : (Number.isInteger(u) ? String(u) : u.toFixed(2));
  $("ro-v").textContent = v === null ? "-" : (Number.isInteger(v) ? String(v) : v.toFixed(2));
  const ok = g && g.status === 0;
  $("ro-x").textContent = ok ? fmt(g.x_mm) : "-";
  $("ro-y").textContent = ok ? fmt(g.y_mm) : "-";
  $("ro-r").textContent = ok ? fmt(g.r_mm) : "-";
  $("ro-phi").textContent = ok ? fmt(g.phi_rad * 180 / Math.PI, 2) : "-";
  $("ro-status").textContent = g ? `${g.status} (${STATUS[g.status] || "?"})` : "-";
}

function onCameraMove(ev) {
  if (!S.view) return;
  const [uc, vc] = pointerPixel($("camera"), ev);
  const u = Math.round(uc), v = Math.round(vc);
  S.hover = {view: "camera", u, v};
  cameraReadout(u, v);
}

let projectBusy = false, projectNext = null;
async function projectHover(x, y) {
  // the pixel that sees a bird's-eye point: catamap.model.project.pixel_from_ground
  if (projectBusy) { projectNext = [x, y]; return; }
  projectBusy = true;
  try {
    const r = await api("/api/project", {calib: S.doc, points: [[x, y]]});
    const p = r.points[0];
    if (S.hover && S.hover.view === "birdseye" && S.hover.x === x && S.hover.y === y) {
      $("ro-u").textContent = p.u === null ? "-" : p.u.toFixed(2);
      $("ro-v").textContent = p.v === null ? "-" : p.v.toFixed(2);
      $("ro-status").textContent = `${p.status} (${p.status === 0 ? "seen in the image" : STATUS[p.status] || "?"})`;
    }
  } catch (e) { /* the next move asks again */ }
  projectBusy = false;
  if (projectNext) { const q = projectNext; projectNext = null; projectHover(q[0], q[1]); }
}

function onBirdseyeMove(ev) {
  if (!S.view) return;
  const [c, r] = pointerPixel($("birdseye"), ev);
  const [x, y] = groundFromBe(c, r);
  S.hover = {view: "birdseye", x, y};
  showReadout("birdseye", null, null, {status: 0, x_mm: x, y_mm: y, r_mm: Math.hypot(x, y), phi_rad: Math.atan2(y, x)});
  $("ro-status").textContent = "…";
  projectHover(x, y);
}

function refreshHover() {
  if (S.hover && S.hover.view === "camera") cameraReadout(S.hover.u, S.hover.v);
}

async function addPin(pin) {
  if (S.pins.length >= 2) S.pins = [];
  S.pins.push(pin);
  await refreshPins();
}

async function refreshPins() {
  // camera pins are re-traced exactly (float64) for the current calibration
  const cam = S.pins.filter((p) => p.view === "camera");
  if (cam.length) {
    try {
      const r = await api("/api/trace", {calib: S.doc, points: cam.map((p) => [p.u, p.v])});
      cam.forEach((p, i) => Object.assign(p, r.points[i]));
    } catch (e) { say(e.message, "error"); }
  }
  const bird = S.pins.filter((p) => p.view === "birdseye");
  if (bird.length) {
    try {
      const r = await api("/api/project", {calib: S.doc, points: bird.map((p) => [p.x_mm, p.y_mm])});
      bird.forEach((p, i) => { p.u = r.points[i].u; p.v = r.points[i].v; });
    } catch (e) { say(e.message, "error"); }
  }
  const ol = $("pins");
  ol.textContent = "";
  for (const p of S.pins) {
    const li = document.createElement("li");
    const ok = p.x_mm !== null && p.x_mm !== undefined;
    li.textContent = `${p.view === "camera" ? "image" : "bird's-eye"}: u ${fmt(p.u, 2)} v ${fmt(p.v, 2)} -> ` +
      (ok ? `x ${fmt(p.x_mm)} y ${fmt(p.y_mm)} mm, ${fmt(Math.hypot(p.x_mm, p.y_mm))} mm at ${fmt(Math.atan2(p.y_mm, p.x_mm) * 180 / Math.PI, 2)}°`
          : `no ground point (status ${p.status})`);
    ol.appendChild(li);
  }
  const [a, b] = S.pins;
  const both = S.pins.length === 2 && a.x_mm != null && b.x_mm != null;
  $("pin-distance").textContent = both ? `${fmt(Math.hypot(a.x_mm - b.x_mm, a.y_mm - b.y_mm))} mm` : "-";
  if (S.view) drawAll();
}

function drawPins(ctx, view) {
  ctx.save();
  ctx.lineWidth = 2;
  S.pins.forEach((p, i) => {
    let c = null;
    if (view === "camera" && p.u !== null && p.u !== undefined) c = [p.u, p.v];
    if (view === "birdseye" && p.x_mm !== null && p.x_mm !== undefined) c = beFromGround(p.x_mm, p.y_mm);
    if (!c) return;
    ctx.strokeStyle = "#fff";
    circle(ctx, c, 5);
    ctx.fillStyle = "#fff";
    ctx.font = "bold 11px sans-serif";
    ctx.fillText(String(i + 1), c[0] + 8, c[1] - 6);
  });
  ctx.restore();
}

// ---------------------------------------------------------------------------
// image, features, files, jobs
// ---------------------------------------------------------------------------
function loadImageElement(id) {
  return new Promise((resolve, reject) => {
    const img = new Image();
    img.onload = () => resolve(img);
    img.onerror = () => reject(new Error("the image could not be shown"));
    img.src = `/api/image?id=${encodeURIComponent(id)}`;
  });
}

async function setImage(info) {
  S.image = info;
  S.imageEl = await loadImageElement(info.id);
  $("image-name").textContent = `(${info.name}, ${info.width} x ${info.height})`;
  S.features = null; S.maskEl = null;
  const size = S.doc.camera.image_size_px;
  if (size[0] !== info.width || size[1] !== info.height) {
    commitBefore();
    S.doc.camera.image_size_px = [info.width, info.height];
    await refreshSpecs();
    say(`the image is ${info.width} x ${info.height} px: camera.image_size_px set to [${info.width}, ${info.height}] (undo to revert)`, "ok");
  }
  changed();
  findFeatures();
}

async function findFeatures() {
  const id = S.image.id;
  try {
    const f = await api("/api/features", {calib: S.doc, image: id});
    if (S.image.id !== id) return;
    S.features = f;
    const m = new Image();
    await new Promise((res) => { m.onload = res; m.onerror = res; m.src = "data:image/png;base64," + f.mask_png_base64; });
    S.maskEl = m;
    if (S.view) drawAll();
  } catch (e) {
    S.features = null;
    say(`features: ${e.message}`, "error");
  }
}

async function uploadImage(file) {
  if (file.size > S.maxUpload) { say(`${file.name}: ${file.size} bytes is over the upload limit of ${S.maxUpload} bytes`, "error"); return; }
  say(`uploading ${file.name} …`);
  try {
    const info = await api(`/api/upload?name=${encodeURIComponent(file.name)}`, file);
    await setImage(info);
    say(`opened ${file.name} (${info.width} x ${info.height})`, "ok");
  } catch (e) { say(e.message, "error"); }
}

async function openCalibFile(file) {
  try {
    const r = await api("/api/parse", {name: file.name, text: await file.text()});
    await replaceDoc(r.calib, `opened ${r.name}`);
  } catch (e) { say(e.message, "error"); }
}

function fillFolder(files) {
  const sel = $("folder-files");
  sel.textContent = "";
  for (const f of files.calibrations) { const o = document.createElement("option"); o.value = o.textContent = f; sel.appendChild(o); }
  $("open-folder").disabled = !files.calibrations.length;
}

async function openFromFolder() {
  const name = $("folder-files").value;
  if (!name) return;
  try {
    const r = await api("/api/open", {name});
    $("save-name").value = r.name;
    await replaceDoc(r.calib, `opened ${r.name} from the working folder`);
  } catch (e) { say(e.message, "error"); }
}

async function save() {
  try {
    const r = await api("/api/save", {name: $("save-name").value.trim(), calib: S.doc});
    fillFolder(r.files);
    say(`saved ${r.saved}` + (r.backup ? ` (previous version kept as ${r.backup})` : ""), "ok");
  } catch (e) { say(e.message, "error"); }
}

async function downloadYaml() {
  try {
    const blob = await api("/api/yaml", {calib: S.doc}, {raw: "blob"});
    download(blob, $("save-name").value.trim().split("/").pop() || "calibration.yaml");
  } catch (e) { say(e.message, "error"); }
}

async function exportMap() {
  const f = $("export-format").value;
  const name = ($("save-name").value.trim().replace(/\.ya?ml$/, "") || "map") + "." + f;
  say("computing the map …");
  try {
    const res = await api("/api/export", {calib: S.doc, format: f, image: S.image.id, mask: $("export-mask").checked,
                                          save_as: $("export-save").checked ? name : null}, {raw: "blob", timeout_ms: 300000});
    download(res, name.split("/").pop());
    say(`map exported as ${name}` + ($("export-save").checked ? " (also saved in the working folder)" : ""), "ok");
  } catch (e) { say(e.message, "error"); }
}

async function runJob(kind) {
  const btn = $(kind);
  btn.disabled = true;
  const bar = $("progress");
  bar.hidden = false; bar.value = 0;
  try {
    let job = await api("/api/job", {kind, calib: S.doc, image: S.image.id, field: $("field-name").value});
    while (job.state === "running") {
      bar.value = job.progress;
      $("job-message").textContent = `${kind}: ${job.message}`;
      await new Promise((r) => setTimeout(r, 150));
      job = await api(`/api/job?id=${job.id}`);
    }
    bar.value = job.progress;
    if (job.state === "failed") throw new Error(`${kind}: ${job.error}`);
    S.lastJob = job;
    const pose = job.result.report && job.result.report.pose;
    if (pose) {  // the field fit found the robot on the field: show the model's lines there
      $("field-name").value = pose.field;
      $("pose-x").value = pose.x_mm.toFixed(0); $("pose-y").value = pose.y_mm.toFixed(0); $("pose-h").value = pose.heading_deg.toFixed(1);
      const f = document.querySelector('input[data-overlay="field"]');
      if (!f.disabled) f.checked = true;
    }
    await replaceDoc(job.result.calibration, `${kind === "autocal" ? "automatic mode" : "field fit"} done in ${job.elapsed_s.toFixed(1)} s (undo to go back)`);
    $("job-message").textContent = `${kind}: done`;
  } catch (e) {
    say(e.message, "error");
    $("job-message").textContent = `${kind}: failed`;
  }
  btn.disabled = false;
}

// ---------------------------------------------------------------------------
// start
// ---------------------------------------------------------------------------
async function start() {
  const st = await api("/api/state");
  S.doc = st.calib;
  S.specs = st.params;
  S.maxUpload = st.max_upload_bytes;
  S.token = st.token;  // sent with every POST: a page of another site cannot read it
  buildParams();
  fillFolder(st.files);
  const fsel = $("field-name");
  for (const f of st.fields) { const o = document.createElement("option"); o.value = o.textContent = f; fsel.appendChild(o); }
  if (st.scene_pose) {
    fsel.value = st.scene_pose.field;
    $("pose-x").value = st.scene_pose.x_mm; $("pose-y").value = st.scene_pose.y_mm; $("pose-h").value = st.scene_pose.heading_deg;
  }
  $("image-file").addEventListener("change", (e) => { if (e.target.files[0]) uploadImage(e.target.files[0]); e.target.value = ""; });
  $("calib-file").addEventListener("change", (e) => { if (e.target.files[0]) openCalibFile(e.target.files[0]); e.target.value = ""; });
  $("open-folder").addEventListener("click", openFromFolder);
  $("save").addEventListener("click", save);
  $("download").addEventListener("click", downloadYaml);
  $("export").addEventListener("click", exportMap);
  $("undo").addEventListener("click", undo);
  $("redo").addEventListener("click", redo);
  $("autocal").addEventListener("click", () => runJob("autocal"));
  $("selfcal").addEventListener("click", () => runJob("selfcal"));
  $("clear-pins").addEventListener("click", () => { S.pins = []; refreshPins(); });
  for (const el of document.querySelectorAll("input[data-overlay]")) {
    el.addEventListener("change", () => (el.dataset.overlay === "field" ? changed() : S.view && drawAll()));
  }
  for (const id of ["field-name", "pose-x", "pose-y", "pose-h", "be-scale"]) $(id).addEventListener("change", () => changed());
  const cam = $("camera"), be = $("birdseye");
  cam.addEventListener("mousemove", onCameraMove);
  be.addEventListener("mousemove", onBirdseyeMove);
  cam.addEventListener("click", (ev) => {
    if (!S.view) return;
    const [u, v] = pointerPixel(cam, ev);
    addPin({view: "camera", u: Math.round(u), v: Math.round(v)});
  });
  be.addEventListener("click", (ev) => {
    if (!S.view) return;
    const [c, r] = pointerPixel(be, ev);
    const [x, y] = groundFromBe(c, r);
    addPin({view: "birdseye", x_mm: x, y_mm: y, status: 0});
  });
  document.addEventListener("keydown", (ev) => {
    if (!(ev.ctrlKey || ev.metaKey) || ev.target.tagName === "INPUT" && ev.target.type !== "range") return;
    if (ev.key === "z") { ev.preventDefault(); undo(); }
    if (ev.key === "y") { ev.preventDefault(); redo(); }
  });
  updateUndo();
  if (st.notes.length) say(st.notes.join(" "), "error");
  await setImage(st.image);
  // ready once the first views are drawn
  const wait = () => (S.updates > 0 ? (S.ready = true) : setTimeout(wait, 20));
  wait();
}

start().catch((e) => say(`could not start: ${e.message}`, "error"));
