// pstrack annotate: the page. Plain JS, one canvas; every change is one POST the server
// writes to disk before it answers (see pstrack/annotate/app.py for the API).
"use strict";

const A = {
  seqs: [], seq: null, frame: 1, step: 1,
  state: null, boxes: [], previewMs: null, sel: null, localIds: new Set(),
  view: { scale: 1, ox: 0, oy: 0 }, mouse: null, drag: null, pan: null, box: null,
  client: Math.random().toString(36).slice(2, 10),
  img: new Image(), imgFrame: null, imgLoading: false,
  queue: Promise.resolve(), pending: 0, previewBusy: 0, previewSeq: 0, rev: 0,
  trail: 5,
};
const $ = (id) => document.getElementById(id);
const canvas = $("view");
const ctx = canvas.getContext("2d");

// ------------------------------------------------------------------ helpers
const COLORS = ["#e6194b", "#3cb44b", "#ffe119", "#4363d8", "#f58231", "#911eb4", "#46f0f0",
  "#f032e6", "#bcf60c", "#fabebe", "#008080", "#e6beff", "#9a6324", "#fffac8", "#aaffc3"];
const color = (id) => COLORS[(id - 1) % COLORS.length];

function status(msg) { $("status").textContent = msg || ""; }

async function api(path, body) {
  const url = `/api/seqs/${encodeURIComponent(A.seq.name)}/${path}`;
  const opts = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ ...body, client: A.client }),
  };
  const r = await fetch(url, opts);
  const data = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(data.detail || `${r.status} ${r.statusText}`);
  return data;
}

// Changes go out one after another, in the order they were made.
function change(path, body) {
  A.pending++;
  A.queue = A.queue.then(async () => {
    try {
      const r = await api(path, body);
      if (r.rev !== undefined) A.rev = Math.max(A.rev, r.rev);
      status(path === "undo" && r.undone === false ? "nothing to undo" : "");
      await loadFrame();
      requestPreview();
    } catch (e) {
      status(e.message);
      await loadFrame().catch(() => {});
    } finally {
      A.pending--;
    }
  });
  return A.queue;
}

// ------------------------------------------------------------------ view transform
function fit() {
  if (!A.seq) return;
  const r = canvas.getBoundingClientRect();
  const s = Math.min(r.width / A.seq.width, r.height / A.seq.height);
  A.view = { scale: s, ox: (r.width - s * A.seq.width) / 2, oy: (r.height - s * A.seq.height) / 2 };
  draw();
}
function toImage(cx, cy) {  // canvas css pixels -> image pixels
  return { x: (cx - A.view.ox) / A.view.scale, y: (cy - A.view.oy) / A.view.scale };
}
function toCanvas(x, y) {
  return { x: A.view.ox + x * A.view.scale, y: A.view.oy + y * A.view.scale };
}
function eventPos(ev) {
  const r = canvas.getBoundingClientRect();
  return { cx: ev.clientX - r.left, cy: ev.clientY - r.top };
}

// ------------------------------------------------------------------ loading
async function init() {
  const r = await fetch("/api/sequences").then((x) => x.json());
  A.seqs = r.sequences;
  const sel = $("seq");
  for (const s of A.seqs) {
    const o = document.createElement("option");
    o.value = s.name; o.textContent = `${s.name} (${s.frames} frames)`;
    sel.appendChild(o);
  }
  sel.onchange = () => openSeq(sel.value);
  const want = new URLSearchParams(location.search).get("seq");
  await openSeq(want && A.seqs.some((s) => s.name === want) ? want : A.seqs[0].name);
  setInterval(poll, 2000);
}

async function openSeq(name) {
  A.seq = A.seqs.find((s) => s.name === name);
  A.step = A.seq.every || 1;
  A.localIds = new Set();
  A.sel = null;
  $("step").textContent = A.step > 1 ? `(keyframes every ${A.step})` : "";
  const k = Number(new URLSearchParams(location.search).get("frame")) || A.seq.first;
  await go(k, false);
  fit();
}

async function go(k, preplace) {
  k = Math.max(A.seq.first, Math.min(A.seq.last, k));
  const moved = k !== A.frame;
  A.frame = k;
  A.boxes = [];
  loadImage(k);
  if (preplace && moved) {
    await change("preplace", { frame: k });
  } else {
    await loadFrame();
    requestPreview();
  }
}

function loadImage(k) {
  A.imgLoading = true;
  const img = new Image();
  img.onload = () => { if (A.frame === k) { A.img = img; A.imgFrame = k; } A.imgLoading = false; draw(); };
  img.onerror = () => { A.imgLoading = false; status(`frame ${k}: image failed to load`); };
  img.src = `/api/seqs/${encodeURIComponent(A.seq.name)}/image/${k}`;
}

async function loadFrame() {
  const k = A.frame;
  const s = await api(`frame/${k}?trail=${A.trail}`);
  if (k !== A.frame) return;
  A.state = s;
  A.rev = Math.max(A.rev, s.rev);
  if (A.sel === null && s.ids.length) A.sel = s.ids[0];
  renderSide();
  draw();
}

async function requestPreview() {
  if (!A.seq.preview) return;
  const my = ++A.previewSeq;
  const k = A.frame;
  A.previewBusy++;
  try {
    const p = await api(`preview/${k}`);
    if (my === A.previewSeq && k === A.frame) {
      A.boxes = p.boxes; A.previewMs = p.ms;
      renderSide(); draw();
    }
  } catch (e) {
    status(e.message);
  } finally {
    A.previewBusy--;
  }
}

async function poll() {  // other tabs' changes
  if (!A.seq || A.pending) return;
  try {
    const r = await api(`changes?since=${A.rev}`);
    const mine = r.frames.includes(A.frame);
    A.rev = Math.max(A.rev, r.rev);
    if (mine) { await loadFrame(); requestPreview(); }
  } catch (e) { /* server gone: keep the page */ }
}

// ------------------------------------------------------------------ drawing
function draw() {
  const dpr = window.devicePixelRatio || 1;
  const r = canvas.getBoundingClientRect();
  if (canvas.width !== Math.round(r.width * dpr) || canvas.height !== Math.round(r.height * dpr)) {
    canvas.width = Math.round(r.width * dpr); canvas.height = Math.round(r.height * dpr);
  }
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.fillStyle = "#111"; ctx.fillRect(0, 0, r.width, r.height);
  if (!A.seq) return;
  const v = A.view;
  if (A.img.complete && A.img.naturalWidth) {
    ctx.imageSmoothingEnabled = v.scale < 2;
    ctx.drawImage(A.img, v.ox, v.oy, A.seq.width * v.scale, A.seq.height * v.scale);
  }
  if (!A.state) return;
  const pts = new Map(A.state.points.map((p) => [p.id, p]));
  // trails of the last frames
  for (const [id, tr] of Object.entries(A.state.trails)) {
    const c = color(Number(id));
    ctx.strokeStyle = c; ctx.lineWidth = 1.5; ctx.globalAlpha = 0.6;
    ctx.beginPath();
    tr.forEach(([f, x, y], n) => { const q = toCanvas(x, y); n ? ctx.lineTo(q.x, q.y) : ctx.moveTo(q.x, q.y); });
    const cur = pts.get(Number(id));
    if (cur) { const q = toCanvas(cur.x, cur.y); ctx.lineTo(q.x, q.y); }
    ctx.stroke();
    for (const [f, x, y] of tr) { const q = toCanvas(x, y); ctx.fillStyle = c; ctx.fillRect(q.x - 1.5, q.y - 1.5, 3, 3); }
    ctx.globalAlpha = 1;
  }
  // pseudo boxes
  ctx.font = "12px system-ui, sans-serif";
  for (const b of A.boxes) {
    const p = toCanvas(b.x, b.y);
    const c = b.flagged ? "#ff3b3b" : color(b.id);
    ctx.strokeStyle = c; ctx.lineWidth = b.flagged ? 2.5 : 1.5;
    ctx.setLineDash(b.flagged ? [6, 4] : []);
    ctx.strokeRect(p.x, p.y, b.w * v.scale, b.h * v.scale);
    ctx.setLineDash([]);
    const label = `${b.id}  S=${b.score.toFixed(2)}${b.flagged ? "  flagged" : ""}`;
    const w = ctx.measureText(label).width + 6;
    ctx.fillStyle = "rgba(0,0,0,0.6)"; ctx.fillRect(p.x, p.y - 15, w, 15);
    ctx.fillStyle = c; ctx.fillText(label, p.x + 3, p.y - 3);
  }
  // drawn boxes (and the one being drawn)
  const drawnBoxes = [...(A.state.boxes || [])];
  if (A.box && A.box.moved) {
    const s0 = A.box.start, s1 = A.box.end;
    drawnBoxes.push({ id: A.sel === null ? 0 : A.sel, x: Math.min(s0.x, s1.x), y: Math.min(s0.y, s1.y),
                      w: Math.abs(s1.x - s0.x), h: Math.abs(s1.y - s0.y) });
  }
  for (const b of drawnBoxes) {
    const p = toCanvas(b.x, b.y);
    ctx.strokeStyle = color(b.id); ctx.lineWidth = 3;
    ctx.strokeRect(p.x, p.y, b.w * v.scale, b.h * v.scale);
  }
  // points
  for (const p of A.state.points) {
    let { x, y } = p;
    if (A.drag && A.drag.id === p.id && A.drag.moved) ({ x, y } = A.drag.pos);
    const q = toCanvas(x, y);
    const c = color(p.id);
    ctx.lineWidth = 2; ctx.strokeStyle = c; ctx.fillStyle = c;
    ctx.beginPath();
    if (p.kind === "fill") {
      ctx.setLineDash([2, 2]); ctx.rect(q.x - 5, q.y - 5, 10, 10); ctx.stroke(); ctx.setLineDash([]);
    } else if (p.kind === "motion") {
      ctx.setLineDash([3, 2]); ctx.arc(q.x, q.y, 6, 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]);
    } else {
      ctx.arc(q.x, q.y, 5, 0, 2 * Math.PI); ctx.fill();
      ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.stroke();
    }
    if (p.id === A.sel) {
      ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5; ctx.beginPath(); ctx.arc(q.x, q.y, 10, 0, 2 * Math.PI); ctx.stroke();
    }
    ctx.fillStyle = "#fff"; ctx.fillText(String(p.id), q.x + 8, q.y + 12);
  }
}

function renderSide() {
  $("frame").textContent = `frame ${A.frame} / ${A.seq.last}`;
  const st = A.state;
  if (!st) return;
  const here = new Map(st.points.map((p) => [p.id, p]));
  const ids = [...new Set([...st.ids, ...A.localIds])].sort((a, b) => a - b);
  const ul = $("ids"); ul.innerHTML = "";
  for (const id of ids) {
    const li = document.createElement("li");
    if (id === A.sel) li.className = "sel";
    const p = here.get(id);
    const what = p ? { click: "click", motion: `pre-placed (conf ${p.conf.toFixed(2)})`, fill: `filled (conf ${p.conf.toFixed(2)})` }[p.kind]
      : st.hidden.includes(id) ? "not visible" : "-";
    li.innerHTML = `<span class="sw" style="background:${color(id)}"></span><b>${id}</b> <span>${what}</span>`;
    li.dataset.id = id;
    li.onclick = () => { A.sel = id; renderSide(); draw(); canvas.focus(); };
    ul.appendChild(li);
  }
  const bl = $("boxes"); bl.innerHTML = "";
  for (const b of A.boxes) {
    const li = document.createElement("li");
    if (b.flagged) li.className = "flagged";
    li.textContent = `${b.id}: ${Math.round(b.w)}x${Math.round(b.h)} px, S_joint ${b.score.toFixed(2)}${b.flagged ? " (flagged)" : ""}`;
    bl.appendChild(li);
  }
  $("pms").textContent = A.previewMs === null ? "" : `(${A.previewMs.toFixed(0)} ms)`;
  const s = st.stats, c = s.cost;
  const min = (h) => (h * 60).toFixed(1);
  $("stats").innerHTML = [
    ["clicks", s.clicks], ["objects", s.objects], ["frames done", `${s.frames_done} / ${s.frames}`],
    ["seconds spent", s.seconds.toFixed(0)], ["points in file", s.points],
    ["your clicks at 0.7-0.9 s", `${min(c.point_hours_low)}-${min(c.point_hours_high)} min`],
    [`${c.boxes} boxes at 7-10 s`, `${min(c.box_hours_low)}-${min(c.box_hours_high)} min`],
  ].map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("");
}

// ------------------------------------------------------------------ actions
function nearestPoint(cx, cy, radius = 10) {
  if (!A.state) return null;
  let best = null, bd = radius;
  for (const p of A.state.points) {
    const q = toCanvas(p.x, p.y);
    const d = Math.hypot(q.x - cx, q.y - cy);
    if (d <= bd) { bd = d; best = p; }
  }
  return best;
}

function newId() {
  const ids = [...(A.state ? A.state.ids : []), ...A.localIds];
  const id = (ids.length ? Math.max(...ids) : 0) + 1;
  A.localIds.add(id);
  A.sel = id;
  renderSide(); draw();
  return id;
}

function place(x, y, id) {
  x = Math.max(0, Math.min(A.seq.width, x)); y = Math.max(0, Math.min(A.seq.height, y));
  return change("point", { frame: A.frame, id, x, y });
}

function onKey(ev) {
  if (ev.target.tagName === "SELECT" || ev.ctrlKey || ev.metaKey || ev.altKey) return;
  const k = ev.key;
  if (k === "ArrowRight") { go(A.frame + (ev.shiftKey ? 1 : A.step), true); }
  else if (k === "ArrowLeft") { go(A.frame - (ev.shiftKey ? 1 : A.step), false); }
  else if (k === "n") { newId(); }
  else if (/^[1-9]$/.test(k)) { A.sel = Number(k); A.localIds.add(A.sel); renderSide(); draw(); }
  else if (k === "d") {
    const p = A.mouse && nearestPoint(A.mouse.cx, A.mouse.cy, 14);
    if (p) change("delete", { frame: A.frame, id: p.id }); else status("no point under the cursor");
  }
  else if (k === "u") { change("undo", {}); }
  else if (k === "o") {
    if (A.sel === null) { status("select an identity first"); return; }
    const hidden = A.state && A.state.hidden.includes(A.sel);
    change("hidden", { frame: A.frame, id: A.sel, hidden: !hidden });
  }
  else if (k === "a") { change("accept", { frame: A.frame }); }
  else if (k === "f") { flagUnderCursor(); }
  else if (k === "z") { fit(); }
  else return;
  ev.preventDefault();
}

function flagUnderCursor() {
  let b = null;
  if (A.mouse) {
    const m = toImage(A.mouse.cx, A.mouse.cy);
    const inside = A.boxes.filter((q) => m.x >= q.x && m.x <= q.x + q.w && m.y >= q.y && m.y <= q.y + q.h);
    inside.sort((p, q) => p.w * p.h - q.w * q.h);
    b = inside[0] || null;
  }
  if (!b && A.sel !== null) b = A.boxes.find((q) => q.id === A.sel) || null;
  if (!b) { status("no pseudo box under the cursor"); return; }
  change("flag", { frame: A.frame, id: b.id, flagged: !b.flagged, box: [b.x, b.y, b.w, b.h], score: b.score });
}

canvas.addEventListener("mousedown", (ev) => {
  canvas.focus();
  const { cx, cy } = eventPos(ev);
  if (ev.button !== 0 || ev.shiftKey) { A.pan = { cx, cy, ox: A.view.ox, oy: A.view.oy }; return; }
  const hit = nearestPoint(cx, cy, 8);
  if (hit) { A.drag = { id: hit.id, cx, cy, moved: false, pos: toImage(cx, cy) }; return; }
  const p = toImage(cx, cy);
  if (p.x < 0 || p.y < 0 || p.x > A.seq.width || p.y > A.seq.height) return;
  // a click places the point (on mouseup); a drag draws a box for the selected identity
  A.box = { cx, cy, start: p, end: p, moved: false };
});
canvas.addEventListener("mousemove", (ev) => {
  const { cx, cy } = eventPos(ev);
  A.mouse = { cx, cy };
  if (A.pan) { A.view.ox = A.pan.ox + cx - A.pan.cx; A.view.oy = A.pan.oy + cy - A.pan.cy; draw(); }
  else if (A.drag) {
    if (Math.hypot(cx - A.drag.cx, cy - A.drag.cy) > 3) A.drag.moved = true;
    A.drag.pos = toImage(cx, cy); draw();
  }
  else if (A.box) {
    if (Math.hypot(cx - A.box.cx, cy - A.box.cy) > 5) A.box.moved = true;
    A.box.end = toImage(cx, cy); draw();
  }
});
window.addEventListener("mouseup", () => {
  if (A.drag) {
    const d = A.drag; A.drag = null;
    if (d.moved) { A.sel = d.id; place(d.pos.x, d.pos.y, d.id); }   // a dragged point moves
    else { const p = toImage(d.cx, d.cy); place(p.x, p.y, A.sel === null ? newId() : A.sel); }  // a click
  }
  if (A.box) {
    const b = A.box; A.box = null;
    const id = A.sel === null ? newId() : A.sel;
    if (!b.moved) place(b.start.x, b.start.y, id);
    else {
      const x0 = Math.max(0, Math.min(b.start.x, b.end.x)), y0 = Math.max(0, Math.min(b.start.y, b.end.y));
      const x1 = Math.min(A.seq.width, Math.max(b.start.x, b.end.x)), y1 = Math.min(A.seq.height, Math.max(b.start.y, b.end.y));
      if (x1 - x0 >= 2 && y1 - y0 >= 2) change("box", { frame: A.frame, id, box: [x0, y0, x1 - x0, y1 - y0] });
      draw();
    }
  }
  A.pan = null;
});
canvas.addEventListener("contextmenu", (ev) => ev.preventDefault());
canvas.addEventListener("wheel", (ev) => {
  ev.preventDefault();
  const { cx, cy } = eventPos(ev);
  const f = Math.exp(-ev.deltaY * 0.0015);
  A.view.ox = cx - (cx - A.view.ox) * f; A.view.oy = cy - (cy - A.view.oy) * f; A.view.scale *= f;
  draw();
}, { passive: false });
document.addEventListener("keydown", onKey);
window.addEventListener("resize", fit);
$("new").onclick = () => { newId(); canvas.focus(); };

// For scripts and tests: image pixels -> page coordinates, and "nothing in flight".
window.annotator = {
  toPage(x, y) { const r = canvas.getBoundingClientRect(); const q = toCanvas(x, y); return { x: r.left + q.x, y: r.top + q.y }; },
  idle() { return A.pending === 0 && A.previewBusy === 0 && !A.imgLoading && A.imgFrame === A.frame && A.state !== null && A.state.frame === A.frame; },
  get frame() { return A.frame; },
  get selected() { return A.sel; },
  get boxes() { return A.boxes; },
  get state() { return A.state; },
};

init().catch((e) => status(`cannot start: ${e.message}`));
