// gallop terminal: one page, three views (sources, setup, run), all state from the API.
// A source is a capture folder (measured whole, as `gallop measure`) or one of the box's live
// sources (monitored, as `gallop monitor`, with rolling estimates and alarms).
"use strict";

const COLOURS = ["#0a58ca", "#d63384", "#e07000", "#198754", "#6f42c1", "#0dcaf0", "#795548", "#333"];
const LONG_PRESS_MS = 600;
const $ = (id) => document.getElementById(id);

const S = {
  capture: null, kind: "capture", info: null, frame0: null, frameSeq: 0,
  monitor: { every_s: null, window_s: null, seconds: null },
  taps: [], negatives: [], ground: null, laser: 0, scheme: "",
  settings: { analysis_fps: null, alarm_amplitude_m: null, alarm_spacing_m: null, mapping: null },
  preview: null, previewSeq: 0, history: [],
  run: null, ws: null, liveImage: null, overlay: null, fetchingPreview: false, shownPreview: 0,
};

// ---------- helpers ----------
function toast(msg, ms = 6000) {
  const t = $("toast");
  t.textContent = msg; t.hidden = false;
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => { t.hidden = true; }, ms);
}
async function api(path, opts = {}) {
  const r = await fetch(path, { credentials: "same-origin", ...opts });
  const ct = r.headers.get("content-type") || "";
  const body = ct.includes("json") ? await r.json() : await r.text();
  if (!r.ok) throw new Error((body && body.error) || String(body) || r.statusText);
  return body;
}
function post(path, obj) {
  return api(path, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(obj) });
}
function el(tag, attrs = {}, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    // Through the CSSOM: the page's CSP refuses inline style attributes.
    else if (k === "css") Object.assign(e.style, v);
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== null && v !== undefined) e.setAttribute(k, v);
  }
  for (const k of kids) e.append(k instanceof Node ? k : document.createTextNode(String(k)));
  return e;
}
function fmt(v, digits) { return v === null || v === undefined ? "not measurable" : v.toFixed(digits); }
function loadImage(src) {
  return new Promise((ok, bad) => { const i = new Image(); i.onload = () => ok(i); i.onerror = () => bad(new Error("cannot load " + src)); i.src = src; });
}
function show(view) {
  for (const v of ["captures", "setup", "run"]) $("view-" + v).hidden = v !== view;
  $("home").hidden = view === "captures";
}
function srcBase(kind = S.kind, name = S.capture) {
  return (kind === "live" ? "/api/live/" : "/api/captures/") + encodeURIComponent(name);
}
function frameUrl(kind = S.kind, name = S.capture) {
  return kind === "live" ? `${srcBase(kind, name)}/frame.jpg?n=${++S.frameSeq}` : `${srcBase(kind, name)}/frames/0.jpg`;
}
function setStatus(text, cls) { const s = $("status"); s.textContent = text || ""; s.className = "pill " + (cls || ""); }

// ---------- routing: #/ , #/capture/NAME , #/run/ID ----------
async function route() {
  if (S.ws) { S.ws.close(); S.ws = null; }
  $("toast").hidden = true;
  const h = location.hash.replace(/^#\/?/, "").split("/");
  try {
    if (h[0] === "capture" && h[1]) await openCapture(decodeURIComponent(h[1]), "capture");
    else if (h[0] === "live" && h[1]) await openCapture(decodeURIComponent(h[1]), "live");
    else if (h[0] === "run" && h[1]) await openRun(decodeURIComponent(h[1]));
    else await openHome();
  } catch (e) { toast(e.message); }
}

// ---------- captures ----------
async function openHome() {
  show("captures"); $("where").textContent = ""; setStatus(""); $("note").hidden = true; $("alarm").hidden = true;
  const { sources } = await api("/api/live");
  $("live-title").hidden = !sources.length;
  const ll = $("live-list"); ll.replaceChildren();
  for (const src of sources) {
    ll.append(el("button", { class: "tile", "data-live": src.name,
      onclick: () => { location.hash = "#/live/" + encodeURIComponent(src.name); } }, src.name, el("small", {}, src.label)));
  }
  const { captures } = await api("/api/captures");
  const list = $("capture-list"); list.replaceChildren();
  for (const c of captures) {
    const sub = c.error ? "cannot be opened: " + c.error
      : `${c.width_px}×${c.height_px}, ${c.fps} fps` + (c.duration_s ? `, ${c.duration_s.toFixed(1)} s` : "");
    list.append(el("button", { class: "tile", "data-capture": c.name, disabled: c.error ? "" : null,
      onclick: () => { location.hash = "#/capture/" + encodeURIComponent(c.name); } }, c.name, el("small", {}, sub)));
  }
  if (!captures.length) list.append(el("p", {}, "No capture folders in the data folder yet: upload a recording."));
  const { runs } = await api("/api/runs");
  $("runs-title").hidden = !runs.length;
  const rl = $("run-list"); rl.replaceChildren();
  for (const r of runs.slice().reverse()) {
    rl.append(el("button", { class: "tile", onclick: () => { location.hash = "#/run/" + r.id; } },
      `${r.capture}: ${r.status}`, el("small", {}, r.id)));
  }
}

$("upload-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const form = new FormData(ev.target);
  for (const [k, v] of [...form.entries()]) if ((v instanceof File && !v.size) || v === "") form.delete(k);
  const xhr = new XMLHttpRequest();
  const bar = $("upload-progress"); bar.hidden = false; bar.value = 0;
  xhr.upload.onprogress = (e) => { if (e.lengthComputable) bar.value = e.loaded / e.total; };
  xhr.onload = () => {
    bar.hidden = true;
    let body = {}; try { body = JSON.parse(xhr.responseText); } catch (_) { /* not JSON */ }
    if (xhr.status === 201) { toast("imported " + body.capture); location.hash = "#/capture/" + encodeURIComponent(body.capture); }
    else toast("upload refused: " + (body.error || xhr.status));
  };
  xhr.onerror = () => { bar.hidden = true; toast("upload failed: the link dropped"); };
  xhr.open("POST", "/api/uploads"); xhr.send(form);
});

// ---------- setup: taps on frame 0 ----------
async function openCapture(name, kind) {
  show("setup");
  if (S.capture !== name || S.kind !== kind) {
    Object.assign(S, { capture: name, kind, taps: [], negatives: [], ground: null, laser: 0, preview: null, history: [] });
  }
  $("where").textContent = kind === "live" ? "live: " + name : name; setStatus("choose conductors");
  $("fresh").hidden = kind !== "live";
  S.info = await api(srcBase());
  S.frame0 = await loadImage(frameUrl());
  const c = $("setup-canvas"); c.width = S.frame0.naturalWidth; c.height = S.frame0.naturalHeight;
  renderSettings(); drawSetup(); renderConductors();
  if (S.taps.length) refreshPreview();
}
// A live source's taps go on a snapshot; a new one when the view changed.
$("fresh").addEventListener("click", async () => {
  try {
    S.info = await api(srcBase() + "?fresh=1");
    S.frame0 = await loadImage(frameUrl());
    drawSetup(); if (S.taps.length) await refreshPreview();
  } catch (e) { toast("No new frame: " + e.message); }
});

function job() {
  const n = S.taps.length;
  let names = [];
  if (S.scheme && S.preview && S.preview.conductors.length === n) {
    const list = S.scheme.split(",");
    const order = S.preview.conductors.map((c, i) => [c.prompt_px[1], i]).sort((a, b) => a[0] - b[0]);
    names = new Array(n);
    let k = 0;
    for (const [, i] of order) names[i] = i === S.ground ? "G" : (list[k++] || `C${k}`);
  }
  const settings = {};
  for (const [k, v] of Object.entries(S.settings)) if (v !== null) settings[k] = v;
  if (n) settings.laser_conductor = Math.min(S.laser, n - 1);
  return { taps: S.taps, negatives: S.negatives, names, ground_wire: S.ground, settings };
}

function pointOf(ev, canvas) {
  const r = canvas.getBoundingClientRect();
  return [ (ev.clientX - r.left) * canvas.width / r.width, (ev.clientY - r.top) * canvas.height / r.height ];
}

(function setupPointer() {
  const c = $("setup-canvas");
  let timer = null, longDone = false, at = null;
  c.addEventListener("pointerdown", (ev) => {
    ev.preventDefault(); at = pointOf(ev, c); longDone = false;
    timer = setTimeout(() => { longDone = true; addPoint(at, "neg"); }, LONG_PRESS_MS);
  });
  const cancel = () => { clearTimeout(timer); timer = null; };
  c.addEventListener("pointerleave", cancel);
  c.addEventListener("pointerup", (ev) => {
    ev.preventDefault(); cancel();
    if (!longDone && at) addPoint(at, currentMode());
    at = null;
  });
})();

function currentMode() { return document.querySelector("#mode .on").dataset.mode; }
for (const b of document.querySelectorAll("#mode button")) {
  b.addEventListener("click", () => { for (const x of document.querySelectorAll("#mode button")) x.classList.toggle("on", x === b); });
}
for (const b of document.querySelectorAll("#names button")) {
  b.addEventListener("click", () => {
    for (const x of document.querySelectorAll("#names button")) x.classList.toggle("on", x === b);
    S.scheme = b.dataset.names; refreshPreview();
  });
}

function snapshot() { return JSON.stringify({ t: S.taps, n: S.negatives, g: S.ground, l: S.laser }); }
function restore(s) { const o = JSON.parse(s); S.taps = o.t; S.negatives = o.n; S.ground = o.g; S.laser = o.l; }

function addPoint(p, mode) {
  S.history.push(snapshot());
  const pt = [Math.round(p[0] * 10) / 10, Math.round(p[1] * 10) / 10];
  if (mode === "neg") S.negatives.push(pt); else S.taps.push(pt);
  refreshPreview(true);
}
$("undo").addEventListener("click", () => { if (S.history.length) { restore(S.history.pop()); refreshPreview(); } });
$("clear").addEventListener("click", () => { S.history.push(snapshot()); Object.assign(S, { taps: [], negatives: [], ground: null, laser: 0 }); refreshPreview(); });

// Suggestions: every phase `gallop detect` finds becomes a tap (Remove rejects one).
$("find").addEventListener("click", async () => {
  const b = $("find"); b.disabled = true;
  try {
    const { conductors } = await api(`${srcBase()}/detect`);
    // A live source's suggestions are on a new snapshot: the frame they were found on.
    if (S.kind === "live") { S.frame0 = await loadImage(frameUrl()); drawSetup(); }
    const phases = conductors.filter((c) => c.label === "phase");
    if (!phases.length) { toast("No conductor found by itself here: tap them."); return; }
    S.history.push(snapshot());
    const near = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]) < 20;
    for (const c of phases) if (!S.taps.some((t) => near(t, c.tap_px))) S.taps.push([Math.round(c.tap_px[0] * 10) / 10, Math.round(c.tap_px[1] * 10) / 10]);
    toast(`${phases.length} conductor(s) found: check each line, Remove any that is wrong.`);
    await refreshPreview(true);
  } catch (e) { toast("Finding conductors failed: " + e.message); } finally { b.disabled = false; }
});

async function refreshPreview(revertOnError = false) {
  const seq = ++S.previewSeq;
  if (!S.taps.length) { S.preview = null; drawSetup(); renderConductors(); return; }
  drawSetup();
  try {
    const p = await post(`${srcBase()}/preview`, job());
    if (seq !== S.previewSeq) return;
    S.preview = p;
    $("toast").hidden = true;
  } catch (e) {
    if (seq !== S.previewSeq) return;
    if (revertOnError && S.history.length) restore(S.history.pop());
    toast("Tap refused: " + e.message, 9000);
    if (revertOnError) return refreshPreview();
    S.preview = null;
  }
  drawSetup(); renderConductors();
}

function drawLine(ctx, pts, colour, width) {
  if (!pts || pts.length < 2) return;
  ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.beginPath();
  ctx.moveTo(pts[0][0], pts[0][1]);
  for (const p of pts.slice(1)) ctx.lineTo(p[0], p[1]);
  ctx.stroke();
}
function scaleOf(canvas) { return canvas.width / Math.max(1, canvas.getBoundingClientRect().width); }

function drawSetup() {
  const c = $("setup-canvas"), ctx = c.getContext("2d"), k = scaleOf(c);
  if (!S.frame0) return;
  ctx.drawImage(S.frame0, 0, 0, c.width, c.height);
  const pv = S.preview ? S.preview.conductors : [];
  pv.forEach((p, i) => {
    const col = COLOURS[i % COLOURS.length];
    drawLine(ctx, p.line_px, "#fff", 6 * k); drawLine(ctx, p.line_px, col, 3 * k);
    ctx.strokeStyle = col; ctx.lineWidth = 3 * k; ctx.beginPath();
    ctx.arc(p.prompt_px[0], p.prompt_px[1], 12 * k, 0, 2 * Math.PI); ctx.stroke();
    ctx.font = `800 ${22 * k}px system-ui`; ctx.fillStyle = "#fff"; ctx.strokeStyle = "#000"; ctx.lineWidth = 4 * k;
    ctx.strokeText(p.name, p.prompt_px[0] + 16 * k, p.prompt_px[1] - 14 * k);
    ctx.fillText(p.name, p.prompt_px[0] + 16 * k, p.prompt_px[1] - 14 * k);
  });
  for (const t of S.taps) cross(ctx, t, "#ffeb3b", 7 * k, 2 * k);
  for (const t of S.negatives) cross(ctx, t, "#ff1744", 12 * k, 4 * k);
  $("start").disabled = !(S.preview && S.preview.conductors.length === S.taps.length && S.taps.length);
}
function cross(ctx, t, colour, r, w) {
  ctx.strokeStyle = colour; ctx.lineWidth = w; ctx.beginPath();
  ctx.moveTo(t[0] - r, t[1] - r); ctx.lineTo(t[0] + r, t[1] + r);
  ctx.moveTo(t[0] + r, t[1] - r); ctx.lineTo(t[0] - r, t[1] + r); ctx.stroke();
}

function renderConductors() {
  const ol = $("conductors"); ol.replaceChildren();
  S.taps.forEach((t, i) => {
    const p = S.preview && S.preview.conductors[i];
    const info = p ? `width ${p.width_px.toFixed(1)} px${p.sub_conductors > 1 ? `, bundle of ${p.sub_conductors}` : ""}, snapped ${p.moved_px.toFixed(1)} px`
      : "checking…";
    const toggle = (label, on, f) => el("button", { class: on ? "on-btn primary" : "", onclick: f }, label);
    ol.append(el("li", { "data-tap": i },
      el("span", { class: "swatch", css: { background: COLOURS[i % COLOURS.length] } }),
      el("span", { class: "name" }, p ? p.name : "…"),
      el("span", { class: "info" }, info),
      toggle("Laser", S.laser === i, () => { S.laser = i; refreshPreview(); }),
      toggle("Ground", S.ground === i, () => { S.ground = S.ground === i ? null : i; refreshPreview(); }),
      el("button", { onclick: () => { S.history.push(snapshot()); S.taps.splice(i, 1);
        if (S.ground === i) S.ground = null; else if (S.ground > i) S.ground--;
        if (S.laser >= S.taps.length) S.laser = 0; refreshPreview(); } }, "Remove")));
  });
  if (!S.taps.length) ol.append(el("li", {}, "No conductor yet: tap one on the image."));
}

// Unset means the command's default: `base` (that default) is where the first step starts;
// without one (the alarms, off by default) the first "+" gives `min`.
const STEPS = [
  { key: "analysis_fps", label: "Analysis rate", unit: "fps", step: 2.5, min: 2.5, max: 30, def: "default 12.5", base: 12.5 },
  { key: "alarm_amplitude_m", label: "Amplitude alarm", unit: "m", step: 0.5, min: 0.5, max: 20, def: "off" },
  { key: "alarm_spacing_m", label: "Clearance alarm", unit: "m", step: 0.5, min: 0.5, max: 30, def: "off" },
  { key: "every_s", group: "monitor", live: true, label: "Estimate every", unit: "s", step: 1, min: 1, max: 60, def: "default 2 s", base: 2 },
  { key: "window_s", group: "monitor", live: true, label: "Window", unit: "s", step: 10, min: 10, max: 600, def: "default 40 s", base: 40 },
  { key: "seconds", group: "monitor", sim: true, label: "Simulated length", unit: "s", step: 30, min: 30, max: 3600, def: "default 60 s", base: 60 },
];
function renderSettings() {
  const box = $("settings"); box.replaceChildren();
  const sim = S.kind === "live" && S.info && S.info.kind === "simulator";
  for (const s of STEPS) {
    if ((s.live && S.kind !== "live") || (s.sim && !sim)) continue;
    const group = s.group === "monitor" ? S.monitor : S.settings;
    const out = el("output", { id: "set-" + s.key }, group[s.key] === null ? s.def : `${group[s.key]} ${s.unit}`);
    const change = (d) => {
      let v = group[s.key];
      if (v === null) v = s.base !== undefined ? s.base + d : (d > 0 ? s.min : null);
      else v += d;
      // Below the least: an alarm goes off; a setting stays at its least.
      if (v !== null && v < s.min) v = s.base !== undefined ? s.min : null;
      if (v !== null) v = Math.min(s.max, Math.round(v * 100) / 100);
      group[s.key] = v; renderSettings();
    };
    box.append(el("div", { class: "row", "data-setting": s.key }, el("span", { class: "label" }, s.label),
      el("span", { class: "stepper" }, el("button", { class: "minus", onclick: () => change(-s.step) }, "−"), out,
        el("button", { class: "plus", onclick: () => change(s.step) }, "+"))));
  }
  const maps = [["span-plane", "Span plane"], ["ipm-elt", "IPM-ELT"], ["pixel", "Pixels"]];
  const seg = el("div", { class: "seg" });
  for (const [k, label] of maps) {
    const on = (S.settings.mapping || "span-plane") === k;
    seg.append(el("button", { class: on ? "on" : "", onclick: () => { S.settings.mapping = k === "span-plane" ? null : k; renderSettings(); } }, label));
  }
  box.append(el("div", { class: "row" }, el("span", { class: "label" }, "Mapping"), seg));
}

$("start").addEventListener("click", async () => {
  try {
    let body = { capture: S.capture, job: job() };
    if (S.kind === "live") {
      const monitor = {};
      for (const [k, v] of Object.entries(S.monitor)) if (v !== null) monitor[k] = v;
      body = { live: S.capture, job: job(), monitor };
    }
    const st = await post("/api/runs", body);
    location.hash = "#/run/" + st.id;
  } catch (e) { toast("Cannot start: " + e.message); }
});
$("home").addEventListener("click", () => { location.hash = "#/"; });

// ---------- run: live view and result ----------
async function openRun(id) {
  show("run"); $("result").hidden = true; $("alarm").hidden = true; $("note").hidden = true;
  S.overlay = null; S.liveImage = null; S.shownPreview = 0;
  const st = await api("/api/runs/" + encodeURIComponent(id));
  S.run = st;
  const kind = st.live ? "live" : "capture";
  $("where").textContent = st.live ? "live: " + st.capture : st.capture;
  $("dash").hidden = !st.live;
  $("stop").textContent = st.live ? "Stop monitoring" : "Stop";
  const info = await api(srcBase(kind, st.capture));
  const c = $("live-canvas"); c.width = info.width_px; c.height = info.height_px;
  S.liveImage = await loadImage(frameUrl(kind, st.capture)).catch(() => null);
  applyState(st);
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/api/runs/${encodeURIComponent(id)}/live`);
  S.ws = ws;
  ws.onmessage = (m) => {
    const ev = JSON.parse(m.data);
    if (ev.type === "state") applyState(ev);
    else if (ev.type === "overlay") {
      S.overlay = ev; S.run.analysed = (S.run.analysed || 0) + 1; drawLive();
      const c = $("live-canvas"); c.dataset.overlays = String(Number(c.dataset.overlays || 0) + 1);
    }
    else if (ev.type === "progress") { S.run.frames_read = ev.frames_read; S.run.frames_total = ev.frames_total; showProgress(); }
    else if (ev.type === "preview") fetchPreview(ev.seq);
    else if (S.run.monitor) liveEvent(S.run.monitor, ev);
  };
  ws.onclose = () => { if (S.ws === ws && S.run && S.run.status === "running") toast("live view disconnected; reopen the run to reconnect"); };
}

function applyState(st) {
  const wasDone = S.run && S.run.status === "done" && S.run.id === st.id && !$("result").hidden;
  S.run = st;
  setStatus(st.status, st.status);
  if (st.overlay) S.overlay = st.overlay;
  if (st.preview_seq) fetchPreview(st.preview_seq);
  showProgress(); drawLive();
  if (st.monitor) renderDash();
  $("stop").hidden = st.status !== "running";
  if (st.status === "failed" || st.status === "stopped") $("run-text").textContent = st.status + ": " + (st.error || "");
  if (st.status === "done" && !wasDone) showResult(st);
}

function showProgress() {
  const r = S.run; if (!r) return;
  const bar = $("run-progress");
  if (r.frames_total) { bar.max = r.frames_total; bar.value = r.frames_read; } else bar.removeAttribute("value");
  if (r.status === "running") $("run-text").textContent = `frame ${r.frames_read}${r.frames_total ? " of " + r.frames_total : ""}`;
}

async function fetchPreview(seq) {
  if (S.fetchingPreview || seq <= S.shownPreview || !S.run) return;
  S.fetchingPreview = true;
  try {
    S.liveImage = await loadImage(`/api/runs/${encodeURIComponent(S.run.id)}/frame.jpg?seq=${seq}`);
    S.shownPreview = seq; drawLive();
  } catch (_) { /* the next preview will do */ } finally { S.fetchingPreview = false; }
}

function drawLive() {
  const c = $("live-canvas"), ctx = c.getContext("2d"), k = scaleOf(c);
  if (S.liveImage) ctx.drawImage(S.liveImage, 0, 0, c.width, c.height);
  else { ctx.fillStyle = "#222"; ctx.fillRect(0, 0, c.width, c.height); }
  const o = S.overlay; if (!o) return;
  o.conductors.forEach((cd, i) => {
    const col = COLOURS[i % COLOURS.length];
    if (cd.line_px) { drawLine(ctx, cd.line_px, "#fff", 6 * k); drawLine(ctx, cd.line_px, col, 3 * k); }
  });
  const lost = o.conductors.map((cd, i) => (cd.line_px ? null : i)).filter((i) => i !== null);
  ctx.font = `800 ${20 * k}px system-ui`; ctx.fillStyle = "#fff"; ctx.strokeStyle = "#000"; ctx.lineWidth = 4 * k;
  const text = `t = ${o.t_s.toFixed(2)} s` + (lost.length ? `   lost: tap ${lost.join(", ")}` : "");
  ctx.strokeText(text, 12 * k, 30 * k); ctx.fillText(text, 12 * k, 30 * k);
}

$("stop").addEventListener("click", async () => {
  if (!S.run) return;
  try { applyState(await post(`/api/runs/${encodeURIComponent(S.run.id)}/stop`, {})); } catch (e) { toast(e.message); }
});
$("new-run").addEventListener("click", () => { if (S.run) location.hash = (S.run.live ? "#/live/" : "#/capture/") + encodeURIComponent(S.run.capture); });

// ---------- live runs: rolling estimates, alarms, displacement ----------
function liveEvent(m, ev) {
  if (ev.type === "estimate") {
    m.latest = ev.estimate; m.latency_s = ev.latency_s; m.estimates += 1; m.history.push(ev.point);
    m.spectrum = ev.spectrum; m.dropped = ev.dropped;
    if (m.history.length > 1800) m.history.shift();
  } else if (ev.type === "alarm") {
    const same = (a) => a.alarm === ev.alarm && a.conductors.join() === ev.conductors.join();
    m.active_alarms = m.active_alarms.filter((a) => !same(a));
    if (ev.event === "raised") m.active_alarms.push(ev);
    m.alarm_log.push(ev); if (m.alarm_log.length > 100) m.alarm_log.shift();
  } else if (ev.type === "displacement") {
    let d = m.displacement.find((x) => x.conductor === ev.conductor);
    if (!d) { d = { conductor: ev.conductor, t_s: [], d_m: [] }; m.displacement.push(d); }
    ev.d_m.forEach((v, k) => { d.t_s.push(ev.t0_s + ev.dt_s * k); d.d_m.push(v); });
    const from = d.t_s[d.t_s.length - 1] - (m.settings.window_s || 40);
    while (d.t_s.length && d.t_s[0] < from) { d.t_s.shift(); d.d_m.shift(); }
  } else if (ev.type === "note") m.degraded = ev.degraded;
  else return;
  // Charts at most twice a second: displacement arrives with every estimate, per conductor.
  if (!liveEvent.pending) { liveEvent.pending = true; setTimeout(() => { liveEvent.pending = false; renderDash(); }, 300); }
}

function ciText(v, d) { return v ? ` [${v[0].toFixed(d)}, ${v[1].toFixed(d)}]` : ""; }

function renderDash() {
  const m = S.run && S.run.monitor; if (!m) return;
  const note = $("note"); note.hidden = !m.degraded; note.textContent = m.degraded ? "Degraded: " + m.degraded : "";
  if (S.run.status === "running") {
    const al = $("alarm"); al.hidden = !m.active_alarms.length;
    al.textContent = m.active_alarms.map((a) => a.message).join("  ·  ");
  }
  const e = m.latest, t = $("live-summary"); t.replaceChildren();
  $("dash-window").textContent = e ? `${e.window.from_s.toFixed(1)}–${e.window.to_s.toFixed(1)} s, ${m.estimates} estimate(s), latency ${m.latency_s.toFixed(2)} s, ${m.dropped} frame(s) dropped, overall ${e.status}` : "waiting for the first estimate…";
  if (e) {
    t.append(el("tr", {}, ...["Conductor", "Status", "Amplitude m [95 %]", "Frequency Hz [95 %]", "Tracked"].map((h) => el("th", {}, h))));
    for (const c of e.conductors) {
      const q = c.quality, cls = (f) => (q.values && q.values[f]) || "";
      t.append(el("tr", { "data-conductor": c.name },
        el("td", {}, c.name + (c.ground_wire ? " (ground)" : "")),
        el("td", { "data-field": "status" }, q.status),
        el("td", { class: cls("amplitude_m"), "data-field": "amplitude_m" }, fmt(c.amplitude_m, 3), el("span", { class: "small" }, ciText(c.amplitude_ci95_m, 3))),
        el("td", { class: cls("frequency_hz"), "data-field": "frequency_hz" }, fmt(c.frequency_hz, 5), el("span", { class: "small" }, ciText(c.frequency_ci95_hz, 5))),
        el("td", {}, `${c.tracked_frames}/${c.frames}`)));
      if (q.reasons && q.reasons.length) t.append(el("tr", {}, el("td", { colspan: 5, class: "reasons" }, q.reasons.map((x) => x.message).join("; "))));
    }
  }
  const ms = e && e.min_spacing;
  $("live-spacing").textContent = ms ? `Smallest spacing ${ms.conductors.join("–")}: ${ms.min_spacing_m.toFixed(3)} m${ciText(ms.min_spacing_ci95_m, 3)}` : "";
  const names = e ? e.conductors.map((c) => c.name) : [];
  const colour = (n) => { const i = S.run.job.names.indexOf(n); return COLOURS[(i >= 0 ? i : names.indexOf(n)) % COLOURS.length]; };
  const xs = m.history.map((p) => p.t_s);
  const amp = names.map((n) => ({ name: n, colour: colour(n), xs,
    ys: m.history.map((p) => { const c = p.conductors.find((x) => x.name === n); return c ? c.amplitude_m : null; }) }));
  const st = S.run.job.settings || {};
  lineChart($("chart-live-amplitude"), amp, { xlabel: "t, s", hline: st.alarm_amplitude_m || null });
  lineChart($("chart-live-displacement"), m.displacement.map((d) => ({ name: d.conductor, colour: colour(d.conductor), xs: d.t_s, ys: d.d_m })), { xlabel: "t, s" });
  lineChart($("chart-live-spectrum"), m.spectrum.map((d) => ({ name: d.conductor, colour: colour(d.conductor), xs: d.frequency_hz, ys: d.amplitude_m })), { xlabel: "f, Hz" });
  lineChart($("chart-live-spacing"), [{ name: "min", colour: "#000", xs, ys: m.history.map((p) => p.min_spacing_m) }], { xlabel: "t, s", hline: st.alarm_spacing_m || null });
  $("alarm-log").replaceChildren(...m.alarm_log.slice(-12).reverse().map((a) => el("li", {}, `${a.t_s.toFixed(1)} s ${a.event}: ${a.message}`)));
}

async function showResult(st) {
  const base = `/api/runs/${encodeURIComponent(st.id)}/files/`;
  let r;
  try { r = await api(base + "report.json"); } catch (e) { toast("no report: " + e.message); return; }
  $("run-text").textContent = `done in ${st.elapsed_s.toFixed(1)} s, ${st.analysed} frames analysed; overall ${r.status}`;
  const t = $("summary"); t.replaceChildren();
  t.append(el("tr", {}, ...["Conductor", "Status", "Amplitude m [95 %]", "Frequency Hz [95 %]", "Tracked"].map((h) => el("th", {}, h))));
  for (const c of r.conductors) {
    const q = c.quality, cls = (f) => (q.values && q.values[f]) || "";
    const ci = (v, d) => (v ? ` [${v[0].toFixed(d)}, ${v[1].toFixed(d)}]` : "");
    t.append(el("tr", { "data-conductor": c.name },
      el("td", {}, c.name + (c.ground_wire ? " (ground)" : "")),
      el("td", { "data-field": "status" }, q.status),
      el("td", { class: cls("amplitude_m"), "data-field": "amplitude_m" }, fmt(c.amplitude_m, 3), el("span", { class: "small" }, ci(c.amplitude_ci95_m, 3))),
      el("td", { class: cls("frequency_hz"), "data-field": "frequency_hz" }, fmt(c.frequency_hz, 5), el("span", { class: "small" }, ci(c.frequency_ci95_hz, 5))),
      el("td", {}, `${c.track.tracked}/${c.track.frames}`)));
    if (q.reasons && q.reasons.length) {
      t.append(el("tr", {}, el("td", { colspan: 5, class: "reasons" }, q.reasons.map((x) => x.message || JSON.stringify(x)).join("; "))));
    }
  }
  const pb = $("pairs-box"); pb.replaceChildren();
  if (r.pairs.length) {
    const pt = el("table", { class: "summary" }, el("tr", {}, ...["Pair", "Status", "Minimum spacing m [95 %]", "When"].map((h) => el("th", {}, h))));
    for (const p of r.pairs) {
      const cls = (p.quality.values && p.quality.values.min_spacing_m) || "";
      pt.append(el("tr", { "data-pair": p.conductors.join("-") },
        el("td", {}, p.conductors.join("–") + (p.adjacent ? "" : " (not adjacent)")),
        el("td", {}, p.quality.status),
        el("td", { class: cls, "data-field": "min_spacing_m" }, fmt(p.min_spacing_m, 3),
          el("span", { class: "small" }, p.min_spacing_ci95_m ? ` [${p.min_spacing_ci95_m[0].toFixed(3)}, ${p.min_spacing_ci95_m[1].toFixed(3)}]` : "")),
        el("td", {}, p.min_spacing_time_s === null ? "" : `t = ${p.min_spacing_time_s.toFixed(2)} s`)));
    }
    pb.append(el("h2", {}, "Spacing"), pt);
  }
  const alarms = r.alarms || [];
  $("alarm").hidden = !alarms.length;
  $("alarm").textContent = alarms.map((a) => "ALARM: " + a.message).join("  ·  ");
  const w = $("warnings"); w.replaceChildren();
  if (r.warnings.length) w.append(el("h2", {}, "Warnings"), el("ul", {}, ...r.warnings.map((x) => el("li", { class: "reasons" }, x))));
  drawCharts(r);
  const dl = $("downloads"); dl.replaceChildren();
  for (const f of st.files) dl.append(el("a", { href: base + f, target: "_blank", download: f === "report.html" ? null : f },
    el("button", { class: "tile" }, f === "report.html" ? "Open the report page" : "Download " + f)));
  $("command-line").textContent = (st.command_line || []).join(" ");
  $("result").hidden = false;
}

function drawCharts(r) {
  const byTap = (i) => r.conductors.find((c) => c.tap === i);
  const colourOf = (i) => COLOURS[i % COLOURS.length];
  const disp = [], spec = [];
  for (const d of r.details.conductors) {
    const c = byTap(d.conductor); const name = c ? c.name : "tap " + d.conductor;
    if (d.displacement) disp.push({ name, colour: colourOf(d.conductor), xs: d.displacement.t_s, ys: d.displacement.displacement_m });
    const f = d.frequency && d.frequency.status === "measured" ? d.frequency : null;
    if (f && f.spectrum) spec.push({ name, colour: colourOf(d.conductor), xs: f.spectrum.frequency_hz, ys: f.spectrum.amplitude_m });
  }
  const sp = [];
  for (const p of r.details.pairs) {
    const v = p.spacing && p.spacing.status === "measured" ? p.spacing : null;
    if (!p.adjacent || !v || !v.series) continue;
    const a = byTap(p.a), b = byTap(p.b);
    sp.push({ name: `${a ? a.name : p.a}–${b ? b.name : p.b}`, colour: colourOf(p.b), xs: v.series.t_s, ys: v.series.spacing_m });
  }
  const clearance = r.settings && r.settings.alarm_spacing_m;
  lineChart($("chart-amplitude"), disp, { xlabel: "t, s" });
  lineChart($("chart-spectrum"), spec, { xlabel: "f, Hz", xmax: 3 });
  lineChart($("chart-spacing"), sp, { xlabel: "t, s", hline: clearance || null });
}

// A small line chart: axes, ticks, one line per series (null values break the line).
function lineChart(canvas, series, opt) {
  const ctx = canvas.getContext("2d"), W = canvas.width, H = canvas.height, L = 56, R = 10, T = 10, B = 36;
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
  const pts = series.flatMap((s) => s.xs.map((x, i) => [x, s.ys[i]])).filter((p) => p[1] !== null && (!opt.xmax || p[0] <= opt.xmax));
  if (!pts.length) { ctx.fillStyle = "#000"; ctx.font = "600 16px system-ui"; ctx.fillText("nothing measured", L, H / 2); return; }
  let [x0, x1] = [Math.min(...pts.map((p) => p[0])), Math.max(...pts.map((p) => p[0]))];
  let [y0, y1] = [Math.min(...pts.map((p) => p[1])), Math.max(...pts.map((p) => p[1]))];
  if (opt.hline !== null && opt.hline !== undefined) { y0 = Math.min(y0, opt.hline); y1 = Math.max(y1, opt.hline); }
  if (x1 === x0) x1 = x0 + 1; if (y1 === y0) { y1 += 0.5; y0 -= 0.5; }
  const pad = (y1 - y0) * 0.08; y0 -= pad; y1 += pad;
  const X = (x) => L + (x - x0) / (x1 - x0) * (W - L - R), Y = (y) => T + (y1 - y) / (y1 - y0) * (H - T - B);
  ctx.strokeStyle = "#000"; ctx.lineWidth = 1.5; ctx.strokeRect(L, T, W - L - R, H - T - B);
  // Enough decimals that the five tick labels differ (a spacing varies by centimetres).
  const ydig = Math.max(1, Math.min(4, Math.ceil(-Math.log10((y1 - y0) / 4)) + 1));
  ctx.fillStyle = "#000"; ctx.font = "500 13px system-ui";
  for (let k = 0; k <= 4; k++) {
    const yv = y0 + (y1 - y0) * k / 4, xv = x0 + (x1 - x0) * k / 4;
    ctx.fillText(yv.toFixed(ydig), 4, Y(yv) + 4); ctx.fillText(xv.toFixed(1), X(xv) - (k === 4 ? 30 : 10), H - B + 16);
  }
  ctx.fillText(opt.xlabel, W - R - 40, H - 4);
  if (opt.hline !== null && opt.hline !== undefined) {
    ctx.strokeStyle = "#d00"; ctx.lineWidth = 2; ctx.setLineDash([8, 5]); ctx.beginPath();
    ctx.moveTo(L, Y(opt.hline)); ctx.lineTo(W - R, Y(opt.hline)); ctx.stroke(); ctx.setLineDash([]);
  }
  series.forEach((s, si) => {
    ctx.strokeStyle = s.colour; ctx.lineWidth = 2; ctx.beginPath(); let pen = false;
    s.xs.forEach((x, i) => {
      const y = s.ys[i];
      if (y === null || (opt.xmax && x > opt.xmax)) { pen = false; return; }
      if (pen) ctx.lineTo(X(x), Y(y)); else { ctx.moveTo(X(x), Y(y)); pen = true; }
    });
    ctx.stroke();
    ctx.fillStyle = s.colour; ctx.font = "700 14px system-ui"; ctx.fillText(s.name, W - R - 60, T + 18 + 16 * si);
  });
}

window.addEventListener("hashchange", route);
window.addEventListener("resize", () => { drawSetup(); drawLive(); });
route();
