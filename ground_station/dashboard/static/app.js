// floodswarm dashboard: the live mission, drawn on a canvas from the ground's stream.
// No framework and no network beyond the ground station: a snapshot at load, then
// server-sent events (`update`) with the live state and the events since a cursor.
"use strict";

const S = {
  snap: null, cursor: 0, live: null, map: null,
  trails: {}, plans: {}, drops: [], drifts: [], estimates: [], commands: [],
  layers: {}, layerTag: {}, layerTop: {}, colours: {}, es: null, dirty: true,
  stats: { updates: 0, lagMs: [], drawMs: [], lastUpdate: 0, maxGapMs: 0 },
};
const SHOW = { terrain: true, watercourses: true, depth: true, flooded: false, uncertainty: false,
  trails: true, routes: true, drops: true, drifters: true, labels: true };
const LAYER_NAMES = ["terrain", "watercourses", "depth", "flooded", "uncertainty"];
const ESTIMATE_LAYERS = ["depth", "flooded", "uncertainty"];
const $ = (id) => document.getElementById(id);
window.__dash = S;  // for tests and benchmarks: S.stats

function colour(id) {
  if (!S.colours[id]) {
    const n = Object.keys(S.colours).length;
    S.colours[id] = `hsl(${(n * 137.508 + 20) % 360} 85% 60%)`;
  }
  return S.colours[id];
}

function fmtTime(s) {
  if (s === null || s === undefined) return "-";
  const neg = s < 0; s = Math.abs(s);
  const m = Math.floor(s / 60), sec = Math.floor(s % 60);
  return `${neg ? "-" : ""}${m}:${String(sec).padStart(2, "0")}`;
}

// ----------------------------------------------------------------------------- data in
async function loadSnapshot() {
  const r = await fetch("/api/snapshot", { cache: "no-store" });
  if (!r.ok) throw new Error(`snapshot: HTTP ${r.status}`);
  const snap = await r.json();
  S.snap = snap; S.map = snap.map; S.cursor = snap.cursor;
  S.trails = snap.trails; S.plans = snap.plans; S.drops = snap.drops; S.drifts = snap.drifts;
  S.estimates = snap.estimates; S.commands = snap.commands;
  $("mission").textContent = snap.mission ? `mission ${snap.mission}` : "";
  $("ctlstate").textContent = snap.controls ? "(on: needs the operator token)" : "(off: read-only ground)";
  for (const b of document.querySelectorAll("#operator button")) b.disabled = !snap.controls;
  applyLive(snap.live);
  for (const c of S.commands) logCommand(c);
  drawParams();
  for (const name of ["terrain", "watercourses"]) fetchLayer(name, null);
  refreshEstimateLayers(true);
  connect();
}

function connect() {
  if (S.es) S.es.close();
  const es = new EventSource(`/api/events?cursor=${S.cursor}`);
  S.es = es;
  es.addEventListener("open", () => setConn("live", "ok"));
  es.addEventListener("error", () => setConn("reconnecting", "warn"));
  es.addEventListener("update", (ev) => {
    const u = JSON.parse(ev.data);
    if (u.resync) { es.close(); loadSnapshot().catch(showError); return; }
    const t = performance.now();
    if (S.stats.lastUpdate) S.stats.maxGapMs = Math.max(S.stats.maxGapMs, t - S.stats.lastUpdate);
    S.stats.lastUpdate = t;
    S.stats.updates++;
    S.cursor = u.cursor;
    let params = false;
    for (const e of u.events) {
      if (e.kind === "plan") S.plans[e.agent] = e;
      else if (e.kind === "drop") S.drops.push(e);
      else if (e.kind === "drift") S.drifts.push(e);
      else if (e.kind === "estimate") { S.estimates.push(e); params = true; }
      else if (e.kind === "command") { S.commands.push(e); logCommand(e); }
    }
    applyLive(u.live);
    if (params) drawParams();
  });
}

function setConn(text, cls) { const c = $("conn"); c.textContent = text; c.className = `pill ${cls}`; }
function showError(err) { setConn(String(err.message || err), "bad"); }

function applyLive(live) {
  const prev = S.live;
  S.live = live;
  const nowMs = Date.now();
  for (const a of live.agents) {
    if (a.x === undefined || a.mode === "idle") continue;
    const tr = S.trails[a.id] || (S.trails[a.id] = []);
    const last = tr[tr.length - 1];
    const gap = 0.15 * Math.min(S.map.dx_m, S.map.dy_m);
    if (!last || Math.hypot(last[0] - a.x, last[1] - a.y) >= gap) tr.push([a.x, a.y]);
    if (tr.length > 2000) tr.splice(0, tr.length - 2000);
    if (a.sent) S.stats.lagMs.push(nowMs - a.sent * 1000);
  }
  if (S.stats.lagMs.length > 4000) S.stats.lagMs.splice(0, 2000);
  $("mtime").textContent = fmtTime(live.mission_s);
  $("mstep").textContent = live.step === null ? "-" : String(live.step);
  $("ever").textContent = live.estimate_version ? `v${live.estimate_version}` : "-";
  $("nmeas").textContent = String((live.counts && live.counts.measurements) || 0);
  const bad = live.bad_messages || {};
  $("nbad").textContent = String(bad.total || 0);
  $("nbad").parentElement.classList.toggle("link-lost", (bad.total || 0) > 0);
  const why = Object.entries(bad.by_reason || {}).map(([k, n]) => `${k}: ${n}`).join(", ");
  $("nbad").parentElement.title = `payloads the ground dropped${why ? ` (${why})` : ""}: unsigned, forged, replayed or malformed`;
  drawTable(live.agents);
  if (!prev || prev.estimate_version !== live.estimate_version || prev.step !== live.step) {
    refreshEstimateLayers(false);
  }
  S.dirty = true;
}

function layerStep() {
  const live = S.live;
  if (!live || live.step === null || live.step === undefined || !S.snap.clock) return null;
  return S.snap.clock[3] + Math.max(0, live.step);  // database step = first step + mission step
}

function refreshEstimateLayers(force) {
  const step = layerStep();
  for (const name of ESTIMATE_LAYERS) {
    const tag = `${S.live ? S.live.estimate_version : 0}-${step}`;
    if (!force && S.layerTag[name] === tag) continue;
    S.layerTag[name] = tag;
    fetchLayer(name, step);
  }
}

async function fetchLayer(name, step) {
  const url = `/api/layer/${name}.png` + (step === null ? "" : `?step=${step}`);
  try {
    const r = await fetch(url, { cache: "no-store" });
    if (!r.ok) return;
    const top = r.headers.get("X-Layer-Top");
    S.layerTop[name] = top === null ? null : Number(top);
    S.layers[name] = await createImageBitmap(await r.blob());
    S.dirty = true;
    drawLegend();
  } catch (e) { /* the next update asks again */ }
}

// ----------------------------------------------------------------------------- map
const canvas = $("map");
const ctx = canvas.getContext("2d");
let view = { s: 1, ox: 0, oy: 0, w: 0, h: 0 };

function fit() {
  const dpr = window.devicePixelRatio || 1;
  const r = canvas.getBoundingClientRect();
  canvas.width = Math.max(1, Math.round(r.width * dpr));
  canvas.height = Math.max(1, Math.round(r.height * dpr));
  if (!S.map) return;
  const pad = 16 * dpr;
  const s = Math.min((canvas.width - 2 * pad) / S.map.width_m, (canvas.height - 2 * pad) / S.map.height_m);
  view = { s, ox: (canvas.width - s * S.map.width_m) / 2, oy: (canvas.height - s * S.map.height_m) / 2,
    w: s * S.map.width_m, h: s * S.map.height_m, dpr };
  S.dirty = true;
}
const X = (x) => view.ox + x * view.s;
const Y = (y) => view.oy + y * view.s;

function draw() {
  const t0 = performance.now();
  const d = view.dpr || 1;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = "#0b1218"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (!S.map) return;
  for (const name of LAYER_NAMES) {
    const img = S.layers[name];
    if (!SHOW[name] || !img) continue;
    ctx.imageSmoothingEnabled = name === "terrain";
    ctx.drawImage(img, view.ox, view.oy, view.w, view.h);
  }
  ctx.strokeStyle = "#2a3a4a"; ctx.lineWidth = d; ctx.strokeRect(view.ox, view.oy, view.w, view.h);
  const live = S.live || { agents: [] };
  const cell = Math.max(3 * d, Math.min(S.map.dx_m, S.map.dy_m) * view.s);
  if (SHOW.drifters) {
    for (const m of S.drifts) {
      ctx.strokeStyle = "rgba(255,255,255,.75)"; ctx.lineWidth = 1.2 * d;
      if (m.from) { ctx.beginPath(); ctx.moveTo(X(m.from[0]), Y(m.from[1])); ctx.lineTo(X(m.x), Y(m.y)); ctx.stroke(); }
      ctx.fillStyle = colour(m.agent);
      ctx.beginPath(); ctx.arc(X(m.x), Y(m.y), 3.2 * d, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    }
  }
  if (SHOW.drops) {
    for (const p of S.drops) {
      ctx.fillStyle = colour(p.agent);
      ctx.fillRect(X(p.x) - 3 * d, Y(p.y) - 3 * d, 6 * d, 6 * d);
    }
  }
  if (SHOW.trails) {
    for (const [id, tr] of Object.entries(S.trails)) {
      if (tr.length < 2) continue;
      ctx.strokeStyle = colour(id); ctx.globalAlpha = 0.85; ctx.lineWidth = 2 * d;
      ctx.beginPath(); ctx.moveTo(X(tr[0][0]), Y(tr[0][1]));
      for (let i = 1; i < tr.length; i++) ctx.lineTo(X(tr[i][0]), Y(tr[i][1]));
      ctx.stroke(); ctx.globalAlpha = 1;
    }
  }
  const here = {};
  for (const a of live.agents) if (a.x !== undefined) here[a.id] = a;
  if (SHOW.routes) {
    for (const [id, p] of Object.entries(S.plans)) {
      const a = here[id];
      ctx.strokeStyle = colour(id); ctx.lineWidth = 1.5 * d; ctx.setLineDash([6 * d, 4 * d]);
      if (p.route && p.route.length && a && (a.mode === "transit" || a.mode === "rtl")) {
        ctx.beginPath(); ctx.moveTo(X(a.x), Y(a.y));
        for (const [x, y] of p.route) ctx.lineTo(X(x), Y(y));
        ctx.stroke();
      }
      ctx.setLineDash([]);
      p.cells.forEach(([r, c], i) => {  // next drop cells: outlined squares, the first bold
        const x = (c + 0.5) * S.map.dx_m, y = (r + 0.5) * S.map.dy_m;
        ctx.lineWidth = (i === 0 ? 2.2 : 1) * d; ctx.globalAlpha = i === 0 ? 1 : 0.55;
        ctx.strokeRect(X(x) - cell / 2, Y(y) - cell / 2, cell, cell);
      });
      ctx.globalAlpha = 1;
    }
  }
  for (const a of Object.values(here)) {
    const ang = Math.hypot(a.vx, a.vy) > 0.2 ? Math.atan2(a.vy, a.vx) : -Math.PI / 2;
    const stale = a.age_s !== null && a.age_s > 3;
    ctx.save(); ctx.translate(X(a.x), Y(a.y)); ctx.rotate(ang);
    ctx.fillStyle = stale ? "#777" : colour(a.id); ctx.strokeStyle = "#000"; ctx.lineWidth = 1.2 * d;
    ctx.beginPath(); ctx.moveTo(11 * d, 0); ctx.lineTo(-7 * d, 6.5 * d); ctx.lineTo(-4 * d, 0); ctx.lineTo(-7 * d, -6.5 * d); ctx.closePath();
    ctx.fill(); ctx.stroke(); ctx.restore();
    if (SHOW.labels) {
      ctx.font = `${11 * d}px system-ui, sans-serif`; ctx.fillStyle = "#fff"; ctx.strokeStyle = "#000"; ctx.lineWidth = 3 * d;
      const label = a.link === "relayed" ? `${a.id} ⇢ ${a.relay || "?"}` : a.id;
      ctx.strokeText(label, X(a.x) + 9 * d, Y(a.y) - 8 * d); ctx.fillText(label, X(a.x) + 9 * d, Y(a.y) - 8 * d);
    }
  }
  drawScale(d);
  S.stats.drawMs.push(performance.now() - t0);
  if (S.stats.drawMs.length > 4000) S.stats.drawMs.splice(0, 2000);
}

function drawScale(d) {
  const target = view.w / 5 / view.s;  // metres
  const p = Math.pow(10, Math.floor(Math.log10(target)));
  const len = [1, 2, 5, 10].map((k) => k * p).filter((v) => v <= target * 1.5).pop() || p;
  const x0 = view.ox + 10 * d, y0 = view.oy + view.h - 12 * d, w = len * view.s;
  ctx.fillStyle = "rgba(0,0,0,.55)"; ctx.fillRect(x0 - 5 * d, y0 - 16 * d, w + 10 * d, 24 * d);
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 2 * d;
  ctx.beginPath(); ctx.moveTo(x0, y0 - 5 * d); ctx.lineTo(x0, y0); ctx.lineTo(x0 + w, y0); ctx.lineTo(x0 + w, y0 - 5 * d); ctx.stroke();
  ctx.fillStyle = "#fff"; ctx.font = `${11 * d}px system-ui, sans-serif`;
  ctx.fillText(len >= 1000 ? `${len / 1000} km` : `${len} m`, x0 + 4 * d, y0 - 5 * d);
}

function frame() {
  if (S.dirty) { S.dirty = false; draw(); }
  requestAnimationFrame(frame);
}

function lonlat(x, y) {
  const c = S.map.corners_lonlat;
  if (!c || c.length !== 4) return null;
  const u = x / S.map.width_m, v = y / S.map.height_m;
  const f = (k) => (1 - u) * (1 - v) * c[0][k] + u * (1 - v) * c[1][k] + (1 - u) * v * c[2][k] + u * v * c[3][k];
  return [f(0), f(1)];
}

canvas.addEventListener("mousemove", (ev) => {
  if (!S.map) return;
  const r = canvas.getBoundingClientRect(), d = view.dpr || 1;
  const x = ((ev.clientX - r.left) * d - view.ox) / view.s, y = ((ev.clientY - r.top) * d - view.oy) / view.s;
  if (x < 0 || y < 0 || x > S.map.width_m || y > S.map.height_m) { $("readout").textContent = "lon/lat -"; return; }
  const ll = lonlat(x, y);
  const cellTxt = `cell (${Math.floor(y / S.map.dy_m)}, ${Math.floor(x / S.map.dx_m)})`;
  $("readout").textContent = ll ? `${ll[1].toFixed(5)}°, ${ll[0].toFixed(5)}°  ·  ${cellTxt}` : cellTxt;
});

function buildToggles() {
  const box = $("toggles");
  for (const k of Object.keys(SHOW)) {
    const l = document.createElement("label");
    const i = document.createElement("input");
    i.type = "checkbox"; i.checked = SHOW[k]; i.id = `show-${k}`;
    i.addEventListener("change", () => { SHOW[k] = i.checked; S.dirty = true; drawLegend(); });
    l.append(i, ` ${k}`); box.append(l);
  }
}

function drawLegend() {
  const parts = [];
  const top = (n, unit) => (S.layerTop[n] === null || S.layerTop[n] === undefined ? "" : `${S.layerTop[n].toFixed(2)} ${unit}`);
  if (SHOW.depth) parts.push(`depth <span class="bar" style="background:linear-gradient(90deg,#abd0e6,#08306b)"></span>0 – ${top("depth", "m")}`);
  if (SHOW.uncertainty) parts.push(`±1σ depth (PCE) <span class="bar" style="background:linear-gradient(90deg,#fcfdbf,#b73779,#000004)"></span>0 – ${top("uncertainty", "m")}`);
  if (SHOW.flooded) parts.push(`flooded (estimate) <span class="bar" style="background:#00c8ff;width:20px"></span>`);
  if (SHOW.watercourses) parts.push(`watercourses <span class="bar" style="background:#145ac8;width:20px"></span>`);
  parts.push("▲ UAV (heading) · ■ drop · ● drifter (line: its drift) · ▢ next drop cells · - - planned route");
  $("legend").innerHTML = parts.join("<br>");
}

// ----------------------------------------------------------------------------- panels
function linkText(a) {
  if (a.age_s !== null && a.age_s > 5) return ["lost", `lost (silent ${a.age_s.toFixed(0)} s)`];
  if (a.link === "relayed") return ["relayed", `relayed via ${a.relay || "a peer"}`];
  return [a.link || "lost", a.link || "?"];
}

function drawTable(agents) {
  const body = document.querySelector("#uavs tbody");
  const rows = [];
  for (const a of agents) {
    const [cls, txt] = linkText(a);
    const b = a.battery === undefined ? null : a.battery;
    const bc = b === null ? "#555" : b > 0.5 ? "#2ea043" : b > 0.25 ? "#d29922" : "#f85149";
    const dis = S.snap && S.snap.controls ? "" : " disabled";
    rows.push(`<tr data-id="${a.id}"><td><span class="sw" style="background:${colour(a.id)}"></span>${a.id}</td>` +
      `<td>${a.mode || "-"}${a.command ? ` <small>(${a.command})</small>` : ""}</td>` +
      `<td><span class="batt"><i style="width:${b === null ? 0 : Math.round(b * 100)}%;background:${bc}"></i></span> ${b === null ? "-" : Math.round(b * 100) + "%"}</td>` +
      `<td class="link-${cls}" title="the ground sees it: ${a.ground_link || "?"}">${txt}</td>` +
      `<td class="num">${a.age_s === null ? "-" : a.age_s.toFixed(1) + " s"}</td>` +
      `<td class="num">${a.queue === undefined ? "-" : a.queue}</td><td class="num">${a.step === undefined ? "-" : a.step}</td>` +
      `<td class="ctl"><button data-act="hold" data-id="${a.id}" title="hold ${a.id} where it is"${dis}>hold</button><button data-act="resume" data-id="${a.id}" title="resume ${a.id}"${dis}>go</button><button data-act="recall" data-id="${a.id}" title="recall ${a.id}: fly home, end its mission"${dis}>home</button></td></tr>`);
  }
  const html = rows.join("");
  if (body.dataset.html !== html) { body.innerHTML = html; body.dataset.html = html; }
}

function logCommand(c) {
  const el = document.createElement("div");
  const who = c.agents && c.agents.length ? c.agents.join(", ") : "all";
  el.textContent = `${new Date(c.time * 1000).toLocaleTimeString()} ${c.operator}: ${c.action} ${who} (${c.command_id})`;
  $("cmdlog").prepend(el);
}

async function command(action, agents) {
  const token = $("optoken").value;
  const operator = $("opname").value || "operator";
  if (!token) { $("operator").open = true; $("optoken").focus(); return; }
  const r = await fetch("/api/command", { method: "POST", headers: { "Content-Type": "application/json", Authorization: `Bearer ${token}` },
    body: JSON.stringify({ action, agents, operator }) });
  const body = await r.json().catch(() => ({}));
  if (!r.ok) { const el = document.createElement("div"); el.className = "link-lost"; el.textContent = `refused: ${body.error || r.status}`; $("cmdlog").prepend(el); }
}

document.addEventListener("click", (ev) => {
  const b = ev.target.closest("button[data-act]");
  if (!b || b.disabled) return;
  command(b.dataset.act, b.dataset.all ? [] : [b.dataset.id]).catch(showError);
});

function svgEl(tag, attrs) {
  const e = document.createElementNS("http://www.w3.org/2000/svg", tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
}

function chart(box, pts, opts) {
  // pts: [{t, v, lo, hi, blo, bhi}] in display units; opts: {prior:[lo, mid, hi], truth, log}
  const W = 480, H = 92, L = 44, R = 6, T = 6, B = 16;
  const svg = svgEl("svg", { viewBox: `0 0 ${W} ${H}`, class: "chart", preserveAspectRatio: "none" });
  const tv = pts.map((p) => p.t);
  const t0 = Math.min(0, ...tv), t1 = Math.max(1, ...tv);
  let ys = [];
  for (const p of pts) ys.push(p.v, p.lo, p.hi, p.blo, p.bhi);
  if (opts.prior) ys.push(...opts.prior);
  if (opts.truth !== undefined && opts.truth !== null) ys.push(opts.truth);
  ys = ys.filter((v) => v !== null && v !== undefined && isFinite(v) && (!opts.log || v > 0));
  if (!ys.length) ys = [0, 1];
  const tr = (v) => (opts.log ? Math.log10(v) : v);
  let y0 = Math.min(...ys.map(tr)), y1 = Math.max(...ys.map(tr));
  if (y1 - y0 < 1e-9) { y0 -= 1; y1 += 1; }
  const px = (t) => L + ((t - t0) / (t1 - t0)) * (W - L - R);
  const py = (v) => T + (1 - (tr(v) - y0) / (y1 - y0)) * (H - T - B);
  svg.append(svgEl("rect", { x: L, y: T, width: W - L - R, height: H - T - B, fill: "#0b1218", stroke: "#2a3a4a" }));
  if (opts.prior) {
    svg.append(svgEl("rect", { x: L, y: py(opts.prior[2]), width: W - L - R, height: Math.max(0, py(opts.prior[0]) - py(opts.prior[2])), fill: "rgba(140,160,180,.16)" }));
    svg.append(svgEl("line", { x1: L, x2: W - R, y1: py(opts.prior[1]), y2: py(opts.prior[1]), stroke: "#8aa0b4", "stroke-dasharray": "2 3" }));
  }
  const band = (k1, k2, fill) => {
    const ok = pts.filter((p) => p[k1] !== null && p[k2] !== null && isFinite(p[k1]) && isFinite(p[k2]));
    if (ok.length < 1) return;
    const d = ok.map((p, i) => `${i ? "L" : "M"}${px(p.t)},${py(p[k2])}`).join("") +
      ok.slice().reverse().map((p) => `L${px(p.t)},${py(p[k1])}`).join("") + "Z";
    svg.append(svgEl("path", { d, fill, stroke: "none" }));
  };
  band("blo", "bhi", "rgba(210,153,34,.18)");
  band("lo", "hi", "rgba(63,169,245,.35)");
  if (opts.truth !== undefined && opts.truth !== null) {
    svg.append(svgEl("line", { x1: L, x2: W - R, y1: py(opts.truth), y2: py(opts.truth), stroke: "#f85149", "stroke-dasharray": "5 3", "stroke-width": 1.5 }));
  }
  if (pts.length) {
    const d = pts.map((p, i) => `${i ? "L" : "M"}${px(p.t)},${py(p.v)}`).join("");
    svg.append(svgEl("path", { d, fill: "none", stroke: "#3fa9f5", "stroke-width": 1.8 }));
  }
  const lab = (txt, x, y, anchor) => { const e = svgEl("text", { x, y, "text-anchor": anchor }); e.textContent = txt; svg.append(e); };
  const fmt = (v) => (Math.abs(v) >= 100 ? v.toFixed(0) : Math.abs(v) >= 1 ? v.toFixed(2) : v.toPrecision(2));
  const inv = (u) => (opts.log ? Math.pow(10, u) : u);
  lab(fmt(inv(y1)), L - 3, T + 8, "end"); lab(fmt(inv(y0)), L - 3, H - B, "end");
  lab(`${(t0 / 60).toFixed(0)} min`, L, H - 3, "start"); lab(`${(t1 / 60).toFixed(0)} min`, W - R, H - 3, "end");
  box.append(svg);
}

function drawParams() {
  const box = $("params");
  box.replaceChildren();
  const pri = S.snap.params;
  const est = S.estimates;
  const tOf = (e, i) => (e.mission_s !== null && e.mission_s !== undefined ? e.mission_s : i * 90);
  pri.forEach((p, k) => {
    const conv = (xi) => (xi === null || xi === undefined ? null : p.mean + p.std * xi);
    const pts = est.map((e, i) => ({ t: tOf(e, i), v: conv(e.xi[k]), lo: conv(e.ci_lo[k]), hi: conv(e.ci_hi[k]),
      blo: conv(e.lower[k]), bhi: conv(e.upper[k]) }));
    const last = pts[pts.length - 1];
    const title = document.createElement("div");
    title.className = "ptitle";
    const truth = S.snap.truth ? conv(S.snap.truth[k]) : null;
    title.innerHTML = `${p.name} <small>${p.unit || ""}</small>: <b>${last ? last.v.toPrecision(4) : "-"}</b>` +
      (last ? ` <small>90 % interval ${last.lo.toPrecision(4)} – ${last.hi.toPrecision(4)}, SD ${(p.std * est[est.length - 1].sd[k]).toPrecision(2)}; prior ${p.mean.toPrecision(4)} ± ${p.std.toPrecision(2)} (SD)</small>` : "") +
      (truth !== null ? ` <small style="color:#f85149">truth ${truth.toPrecision(4)}</small>` : "");
    box.append(title);
    chart(box, pts, { prior: [p.mean - 2 * p.std, p.mean, p.mean + 2 * p.std], truth });
  });
  const note = document.createElement("small");
  note.textContent = "blue: estimate and its 90 % credible interval · amber: set-membership bounds · grey: prior ± 2σ" + (S.snap.truth ? " · red: truth (simulation)" : "");
  box.append(note);
  const c = $("crit");
  c.replaceChildren();
  const cp = est.map((e, i) => ({ t: tOf(e, i), v: e.criterion, lo: null, hi: null, blo: null, bhi: null })).filter((p) => p.v !== null && p.v > 0);
  chart(c, cp, { log: true });
}

window.addEventListener("resize", fit);
buildToggles();
drawLegend();
loadSnapshot().then(() => { fit(); requestAnimationFrame(frame); }).catch(showError);
